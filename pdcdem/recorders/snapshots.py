"""Snapshots of every grain in the run's H5MD file (io/h5md.py writes them)."""
from __future__ import annotations

from ..io.h5md import SNAPSHOT_FIELDS
from .base import AtEnd, AtStart, EveryTime, Recorder, Trigger


class Snapshots(Recorder):
    """A snapshot at the start, every `every` seconds of simulated time (none if 0 or None),
    and at the end. After a restart the file's last frame is the checkpoint's, so nothing is
    written at the start."""

    def __init__(self, output, every: float | None):
        self.output, self.every = output, every
        self.periodic = EveryTime(every) if every else Trigger()  # the checkpoints' trigger too
        super().__init__(self.periodic | AtStart() | AtEnd())

    def attach(self, sim):
        frames = self.output.frames
        if frames and frames[-1][0] == sim.step_count:  # restarted: the frame is there
            self.trigger.attach(sim)
            self.next_step = self.trigger.next_due(sim.step_count)
            self.last_step = sim.step_count
        else:
            super().attach(sim)

    def record(self, sim):
        g = sim.grains
        fields = {src: getattr(g, src) for src, *_ in SNAPSHOT_FIELDS.values()}
        # grains fold back into the cell only at neighbour-list builds: written folded
        fields["pos"], fields["vel"] = sim.strips.folded(g.pos, g.vel, sim.t)
        self.output.snapshot(sim.step_count, sim.t, fields)
