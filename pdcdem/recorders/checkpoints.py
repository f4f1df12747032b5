"""Checkpoints: the full state, enough to continue bit for bit (io/checkpoint.py writes them)."""
from __future__ import annotations

import time

from ..io.checkpoint import checkpoint_path, write_checkpoint
from .base import AtEnd, Recorder


class Checkpoints(Recorder):
    """A checkpoint at every periodic snapshot of `snapshots` and at the end (or a stop).
    Attach it after all other recorders: it saves their state after theirs of the step.
    A fresh run starts from its scene, a restart from the checkpoint itself, so nothing is
    written at the start."""

    def __init__(self, output, snapshots):
        super().__init__(snapshots.periodic | AtEnd())
        self.output, self.snapshots = output, snapshots
        self.path = checkpoint_path(output.path)
        self.seconds = 0.0

    def record(self, sim):
        t0 = time.perf_counter()
        self.output.flush()  # the file holds every frame up to the checkpoint's step (a restart keeps them)
        states = {r.name: r.state_for_checkpoint() for r in sim.recorders if r.name}
        write_checkpoint(self.path, sim, self.output.kind, states, self.output.path.name, self.output.disk)
        self.seconds += time.perf_counter() - t0

