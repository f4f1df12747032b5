"""Binned profiles across y, time-averaged over windows (analysis/profiles.py defines them)."""
from __future__ import annotations

import numpy as np

from ..analysis.profiles import DEFINITIONS, QUANTITIES, UNITS, ProfileAccumulator
from .base import Windowed


class Profiles(Windowed):
    """Recorder of the binned profiles (built only when a scene sets output.profiles): a
    sample every output.profile_every seconds, a profile written every output.profile_window
    seconds (a sample at that step belongs to the window) and at the end (a shorter window,
    marked complete = 0). Written to `output` (io/h5md.py) if given, and kept in `written` on
    rank 0."""
    name = "profiles"

    def __init__(self, sim, output=None):
        super().__init__(sim, output, "profiles")
        s = sim.scene
        le = sim.box.le_velocity if s["domain.y_boundary"] == "lees_edwards" else None
        self.acc = ProfileAccumulator(self.edges, s["domain.length_x"], le)
        self.written = []  # (step, time, result) on rank 0, for callers that want them in memory

    def _sample(self, sim):
        rows = sim.global_rows(("gid", "pos", "vel", "spin", "mass", "radius"))  # collective
        self.samples += 1
        if rows is not None:
            free = np.isfinite(rows["mass"])  # not the wall grains (infinite mass, part of the walls)
            self.acc.add(rows["pos"][free, 1], rows["vel"][free, 0], rows["vel"][free, 1], rows["spin"][free],
                         rows["mass"][free], rows["radius"][free])

    def _write_series(self, sim, values):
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
