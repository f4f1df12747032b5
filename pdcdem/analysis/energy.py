"""Energy ledger of a run: where the energy went, and how well the books balance.

    E(t) = kinetic (translation + spin) + spring energy (normal and tangential springs)
    E(t) - E(0) = W_walls - D_dashpots - D_friction + balance error

- W_walls: work of the walls on the grains, integral of -F_wall . u_wall (trapezoid rule).
- D_dashpots: integral of the normal dashpot power (F_n - k_n dx) v_n (= C_n v_n^2 unless the
  tensile force is clipped; trapezoid rule), plus what the tangential force of sticking
  contacts took from the relative motion and the spring did not keep (about C_t v_t^2 dt).
- D_friction: the same tangential loss for sliding contacts, -F_t v_t dt - k_t d(xi^2)/2:
  the slip work mu|F_n||v_t| dt. A reset to the Coulomb limit (SPEC 2: xi = +-mu|F_n|/k_t)
  can also *load* a spring beyond its stick displacement, when the tangential dashpot pushes
  the trial force over the cap: that energy comes from nowhere. It stays in D_friction as a
  negative term and is reported on its own (`friction_gain`), not hidden.
  D_friction also holds the energy of the tangential springs that a contact still held when
  it ended (DEM; `springs_dropped`): with e_n < 1 the cap mu|F_n| is not zero at separation.
  (physics/law.py: normal_dashpot_power, tangential_loss; the kernels fill physics/ledger.py's rows.)

For DEM the contact force is a spring-dashpot, so the balance error is the time-integration
error alone (O(dt^2) for velocity Verlet): it goes to zero with dt. For DCDEM the pair force
is an alpha-weighted mean of point-pair forces, and not the gradient of any energy. Its
"spring energy" is defined as the same alpha-weighted mean of the point pairs' spring
energies (physics/dcdem.py); the balance error is then the integration error plus the work
of the DCDEM force that this energy does not account for, which does not go to zero with dt
(the accuracy study shows both against dt).
The relative error divides by E(0) plus the energy the walls have put in (integral |P_wall|).
"""
from __future__ import annotations

import math

import numpy as np

from ..physics.ledger import (EN_DASHPOT_POWER, EN_FRICTION_GAIN, EN_FRICTION_WORK, EN_KINETIC, EN_SPRING,
                              EN_SPRINGS_DROPPED, EN_STICK_LOSS, EN_WALL_POWER)

COLUMNS = ("time", "kinetic", "spring", "wall_work", "dashpot", "friction", "friction_gain",
           "balance_error", "relative_error")


class EnergyLedger:
    """Recorder kept by every Simulation. Integrates the ledger each step from the terms
    the step's guard reduced (no extra communication; the same bits on any number of ranks)
    and keeps a row every `stride` steps, at most about `max_rows` rows over the planned run,
    plus the first and last; the balance error is taken at the rows."""

    def __init__(self, max_rows: int = 10000):
        self.max_rows = max_rows
        self.rows: list[tuple] = []
        self.last_step = None
        self.max_relative_error = 0.0

    # ---- recorder protocol
    def start(self, sim):
        self._base(sim)
        remaining = max(1, sim.n_steps - sim.step_count)
        self.stride = max(1, math.ceil(remaining / self.max_rows))
        self.last_planned = sim.n_steps
        self._keep(sim)

    def wants_kinetic(self, step: int) -> bool:
        """The guard sums the kinetic energy (exactly, ~3 ns a grain) only on the steps the
        books read it: their rows, the planned last step, and a restart of the books."""
        return (self.last_step is None or step != self.last_step + 1 or step % self.stride == 0
                or step >= self.last_planned)

    def after_step(self, sim):
        if self.last_step is None or sim.step_count != self.last_step + 1:
            self._base(sim)  # restored from a checkpoint: the books start again here
        else:
            self._advance(sim)
        if sim.step_count % self.stride == 0:
            self._keep(sim)

    def finish(self, sim):
        """Collective (every rank finishes at the same step): a last row, with the kinetic
        energy taken now if this step's guard did not (a run stopped early)."""
        if self.rows and self.rows[-1][0] != sim.t:
            if not sim.kinetic_known:
                self.current = (sim.kinetic_energy(), self.current[1])
            self._keep(sim)

    # ---- bookkeeping
    def _now(self, sim):
        e = sim.energy  # this step's terms, summed over all ranks (exactly: physics/ledger.py)
        return (e[EN_KINETIC], e[EN_SPRING], e[EN_WALL_POWER], e[EN_DASHPOT_POWER])

    def _base(self, sim):
        ke, spring, p_wall, p_dash = self._now(sim)
        self.t0 = sim.t
        self.kinetic0, self.energy0 = ke, ke + spring
        self.wall_work = self.wall_in = self.dashpot = self.friction = self.friction_gain = self.dropped = 0.0
        self.prev = (p_wall, p_dash)
        self.current = (ke, spring)
        self.last_step = sim.step_count

    def _advance(self, sim):
        ke, spring, p_wall, p_dash = self._now(sim)
        h = 0.5 * sim.dt
        p_wall0, p_dash0 = self.prev
        s = sim.energy
        self.wall_work += h * (p_wall0 + p_wall)
        self.wall_in += h * (abs(p_wall0) + abs(p_wall))
        self.dashpot += h * (p_dash0 + p_dash) + s[EN_STICK_LOSS]
        self.friction += s[EN_FRICTION_WORK] + s[EN_SPRINGS_DROPPED]
        self.dropped += s[EN_SPRINGS_DROPPED]
        self.friction_gain += s[EN_FRICTION_GAIN]
        self.prev = (p_wall, p_dash)
        # between rows the guard does not sum the kinetic energy: the balance (and its largest
        # value) is taken at the rows, every `stride` steps
        self.current = (ke if sim.kinetic_known else self.current[0], spring)
        self.last_step = sim.step_count
        if sim.kinetic_known:
            self.max_relative_error = max(self.max_relative_error, abs(self.relative_error))

    @property
    def balance_error(self) -> float:
        ke, spring = self.current
        return ke + spring - self.energy0 - self.wall_work + self.dashpot + self.friction

    @property
    def scale(self) -> float:
        """E(0) plus the energy the walls put in: what the error is relative to."""
        s = abs(self.energy0) + self.wall_in
        return s if s > 0.0 else 1.0

    @property
    def relative_error(self) -> float:
        return self.balance_error / self.scale

    def _keep(self, sim):
        ke, spring = self.current
        err = self.balance_error
        self.rows.append((sim.t, ke, spring, self.wall_work, self.dashpot, self.friction, self.friction_gain,
                          err, err / self.scale))

    # ---- restart (io/checkpoint.py saves every recorder that has a checkpoint_name)
    checkpoint_name = "energy"
    _SCALARS = ("t0", "kinetic0", "energy0", "wall_work", "wall_in", "dashpot", "friction", "friction_gain",
                "dropped", "last_step", "max_relative_error", "stride")

    def checkpoint_state(self) -> dict:
        """The books so far; the same on every rank (they come from reduced sums)."""
        state = {k: getattr(self, k) for k in self._SCALARS}
        state.update(prev_wall=self.prev[0], prev_dash=self.prev[1], kinetic=self.current[0],
                     spring=self.current[1], rows=np.array(self.rows, float).reshape(-1, len(COLUMNS)))
        return state

    def restore(self, state: dict):
        """Continue the books of a checkpointed run: the restarted run's ledger is the one the
        uninterrupted run would have kept."""
        for k in self._SCALARS:
            setattr(self, k, int(state[k]) if k in ("last_step", "stride") else float(state[k]))
        self.prev = (float(state["prev_wall"]), float(state["prev_dash"]))
        self.current = (float(state["kinetic"]), float(state["spring"]))
        self.rows = [tuple(r) for r in np.asarray(state["rows"], float).reshape(-1, len(COLUMNS))]

    # ---- results
    def series(self) -> dict:
        a = np.array(self.rows, float).reshape(-1, len(COLUMNS))
        return {name: a[:, k] for k, name in enumerate(COLUMNS)}

    def summary(self) -> dict:
        ke, spring = self.current
        return {"initial_energy": float(self.energy0), "final_energy": float(ke + spring),
                "wall_work": float(self.wall_work), "dashpot_dissipation": float(self.dashpot),
                "friction_dissipation": float(self.friction), "friction_gain": float(self.friction_gain),
                "springs_dropped": float(self.dropped),
                "balance_error": float(self.balance_error), "relative_error": float(self.relative_error),
                "max_relative_error": float(self.max_relative_error),
                "scale": float(self.scale), "since_time": float(self.t0)}
