"""The stress tensor and contact network per y bin and for the cell, time-averaged over the
profiles' windows, and the walls' stresses at every sample (analysis/stress.py defines them)."""
from __future__ import annotations

import numpy as np

from ..analysis.stress import (BIN_SCALARS, BIN_TENSORS, DEFINITIONS, UNITS, WALL_QUANTITIES, WALL_UNITS,
                               StressAccumulator, wall_stresses)
from .base import Windowed

STRESS = "observables/stress"
WALL_STRESS = "observables/wall_stress"


def gathered_log(sim, extra=None):
    """Collective: every rank's contact-log rows of this step on rank 0, ordered by grain id
    (stable: each grain's rows stay in the kernel's order, which does not depend on the
    ranks), with the columns `extra` (rows of this rank's log) after them; else None.
    Refused on every rank if a rank's log overflowed or was not kept."""
    got = sim.forces.contact_log(sim)
    bad = sim.strips.sum([got is None, got is not None and got[1]])
    if bad[0]:
        raise RuntimeError(f"step {sim.step_count}: the contact log was not kept at this step (a recorder that "
                           "reads it must set wants_contacts and be due at the step)")
    if bad[1]:
        raise RuntimeError(f"step {sim.step_count}: the contact log overflowed (more contacts than spring slots: "
                           "raise contact.history_slots)")
    rows = got[0] if extra is None else np.hstack([got[0], extra])
    rows = sim.strips.gather_rows(rows)
    if rows is None:
        return None
    return rows[np.argsort(rows[:, 0], kind="stable")]


class Stress(Windowed):
    """Recorder of the binned stress (built when a scene sets output.stress): on the bins,
    sampling times and windows of the profiles (output.profile_bins, profile_every,
    profile_window), written to `observables/stress` at the end of each window (and a
    shorter one at the end, complete = 0), and the walls' stresses at every sample to
    `observables/wall_stress`. Kept in `written` and `wall_rows` on rank 0."""
    name = "stress"
    wants_contacts = True  # the force kernels keep the contact log at the steps it is due

    def __init__(self, sim, output=None):
        super().__init__(sim, output, "stress")
        s = sim.scene
        le = sim.box.le_velocity if s["domain.y_boundary"] == "lees_edwards" else None
        # mean diameter and material areal density m / (pi R^2) over all grains, summed on rank 0
        # in global-id order and passed on by a max (the same bits on any number of ranks)
        rows = sim.global_rows(("gid", "radius", "mass"))  # collective
        mine = [-np.inf, -np.inf]
        if rows is not None:
            free = np.isfinite(rows["mass"])  # not the grains of a rough wall
            r, m = rows["radius"][free], rows["mass"][free]
            mine = [2.0 * r.mean(), (m / (np.pi * r ** 2)).mean()]
        self.diameter, self.rho = (float(v) for v in sim.strips.max(mine))
        self.acc = StressAccumulator(self.edges, s["domain.length_x"], le, self.rho, self.diameter)
        self.length_x = float(s["domain.length_x"])
        # rough walls are glued grains (global ids after the free ones): their contacts are the
        # walls' reaction, not the wall lines' (which no grain reaches between them)
        b = sim.boundary
        self.rough = (b.n_free, b.n_row) if b is not None and getattr(b, "rough", False) else None
        self.written = []    # (step, time, result) on rank 0
        self.wall_rows = []  # (step, time, wall stresses) on rank 0

    def _sample(self, sim):
        log = gathered_log(sim)  # collective
        grains = sim.global_rows(("gid", "pos", "vel", "mass", "radius"))  # collective
        self.samples += 1
        walls = None
        if log is not None:
            # under the barostat the bins follow the cell's height (analysis/stress.py)
            self.acc.add(grains, log, sim.box.length_y, sim.box.le_velocity)
            if len(sim.walls):
                walls = wall_stresses(log, sim.walls, self.length_x, self.rough)
                self.wall_rows.append((sim.step_count, sim.t, walls))
        if len(sim.walls) and self.output is not None:
            n = len(sim.walls)
            shapes = {q: (n, 2) if q.startswith("force") else (n,) for q in WALL_QUANTITIES}
            self.output.series(WALL_STRESS, sim.step_count, sim.t, walls, shapes, units=WALL_UNITS,
                               attrs={"walls": n, "definitions": "per wall (0 bottom, 1 top): normal_stress = "
                                      "-side F_y / L_x, shear_stress = side F_x / L_x, F the grains' force on the "
                                      "wall from the contact log (compressive positive, the bins' sign); rough walls: "
                                      "F the force on the wall's glued grains; force_free_side: minus the force on "
                                      "the free grains from the wall (equal to F when each contact's two sides are "
                                      "equal and opposite, as for DEM)"})

    def _write_series(self, sim, values):
        n = self.acc.n_bins
        shapes = {q: (n, 2, 2) for q in BIN_TENSORS} | {q: (n,) for q in BIN_SCALARS}
        shapes |= {f"cell_{q}": (2, 2) for q in BIN_TENSORS} | {f"cell_{q}": () for q in BIN_SCALARS}
        shapes |= {"samples": (), "complete": (), "cell_height": ()}
        units = UNITS | {f"cell_{q}": u for q, u in UNITS.items()} | {"cell_height": "m"}
        attrs = {"bins": n, "sample_every": self.every, "window": self.window, "length_x": self.length_x,
                 "mean_diameter": self.diameter, "areal_density": self.rho, "definitions": DEFINITIONS}
        self.output.series(STRESS, sim.step_count, sim.t, values, shapes, static={"y_edges": self.edges},
                           attrs=attrs, units=units, dtypes={"samples": np.int64, "complete": np.int64})

    # ---- restart: the window so far (the next sample and window follow from the step)
    def state_for_checkpoint(self) -> dict:
        return dict(self.acc.state(), samples=self.samples,
                    last_written=-1 if self.last_written is None else self.last_written)

    def restore(self, state: dict):
        self.acc.restore(state)
        self.samples = int(state["samples"])
        self.last_written = None if int(state["last_written"]) < 0 else int(state["last_written"])
