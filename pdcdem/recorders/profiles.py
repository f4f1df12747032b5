"""Binned profiles across y, time-averaged over windows (analysis/profiles.py defines them)."""
from __future__ import annotations

import numpy as np

from ..analysis.profiles import DEFINITIONS, QUANTITIES, UNITS, ProfileAccumulator
from .base import AtEnd, EveryTime, Recorder


class Profiles(Recorder):
    """Recorder of the binned profiles (built only when a scene sets output.profiles): a
    sample every output.profile_every seconds, a profile written every output.profile_window
    seconds (a sample at that step belongs to the window) and at the end (a shorter window,
    marked complete = 0). Written to `output` (io/h5md.py) if given, and kept in `written` on
    rank 0."""
    name = "profiles"

    def __init__(self, sim, output=None):
        from ..scene import SceneError
        s = sim.scene
        if s["domain.y_boundary"] == "none":
            raise SceneError(f"{s.source}: output.profiles needs a cell (domain.y_boundary = 'walls' or "
                             "'lees_edwards'): open boundaries have no height to bin")
        self.output = output
        self.every, self.window = s["output.profile_every"], s["output.profile_window"]
        if self.window < self.every:
            raise SceneError(f"{s.source}: output.profile_window = {self.window} s is shorter than "
                             f"output.profile_every = {self.every} s: a window would hold no sample")
        self.sampling, self.windows = EveryTime(self.every), EveryTime(self.window)
        super().__init__(self.sampling | self.windows | AtEnd())
        self.edges = np.linspace(0.0, s["domain.length_y"], s["output.profile_bins"] + 1)
        le = sim.box.le_velocity if s["domain.y_boundary"] == "lees_edwards" else None
        self.acc = ProfileAccumulator(self.edges, s["domain.length_x"], le)
        self.samples = 0  # in the current window, counted on every rank (acc holds sums on rank 0)
        self.last_written = None
        self.written = []  # (step, time, result) on rank 0, for callers that want them in memory

    def attach(self, sim):
        super().attach(sim)
        # a recorder that joins mid-run (profiles switched on at a restart) starts at the next multiples
        self.next_sample = self.sampling.next_due(sim.step_count)
        self.next_window = self.windows.next_due(sim.step_count)

    def record(self, sim):
        step = sim.step_count
        if step >= self.next_sample:
            self._sample(sim)
            self.next_sample = self.sampling.next_due(step)
        if step >= self.next_window:
            self._write(sim, complete=True)
            self.acc.reset()
            self.samples = 0
            self.next_window = self.windows.next_due(step)

    def finish(self, sim):
        if self.samples and self.last_written != sim.step_count:
            self._write(sim, complete=False)

    def _sample(self, sim):
        rows = sim.global_rows(("gid", "pos", "vel", "spin", "mass", "radius"))  # collective
        self.samples += 1
        if rows is not None:
            free = np.isfinite(rows["mass"])  # not the wall grains (infinite mass, part of the walls)
            self.acc.add(rows["pos"][free, 1], rows["vel"][free, 0], rows["vel"][free, 1], rows["spin"][free],
                         rows["mass"][free], rows["radius"][free])

    def _write(self, sim, complete: bool):
        self.last_written = sim.step_count
        values = None
        if sim.strips.rank == 0:
            values = dict(self.acc.result(), samples=self.acc.samples, complete=int(complete))
            self.written.append((sim.step_count, sim.t, values))
        if self.output is None:
            return
        n = self.acc.n_bins
        shapes = {q: (n,) for q in QUANTITIES} | {"samples": (), "complete": ()}
        attrs = {"bins": n, "sample_every": self.every, "window": self.window, "length_x": self.acc.length_x,
                 "definitions": DEFINITIONS}
        self.output.series("observables/profiles", sim.step_count, sim.t, values, shapes,
                           static={"y_edges": self.edges}, attrs=attrs, units=UNITS,
                           dtypes={"samples": np.int64, "complete": np.int64})

    # ---- restart: the window so far (the next sample and window follow from the step)
    def state_for_checkpoint(self) -> dict:
        # scalars must agree on every rank (they become attributes); the sums are rank 0's
        return dict(self.acc.state(), samples=self.samples,
                    last_written=-1 if self.last_written is None else self.last_written)

    def restore(self, state: dict):
        self.acc.restore(state)
        self.samples = int(state["samples"])
        self.last_written = None if int(state["last_written"]) < 0 else int(state["last_written"])
