"""A Lees-Edwards cell at controlled pressure: the cell height L_y follows a target normal
stress (domain.barostat_pressure), so dense sheared flows at a given inertial number and
pressure run without walls (docs/model.md, "Lees-Edwards at controlled pressure").

The measured stress. P_yy = (C_yy + K_yy) / (L_x L_y), the normal stress across the seam
(compressive positive, N/m in 2D): C_yy = -sum over the contact log's rows of r_y f_y (the
lever from the grain's centre to where the row's force f acts, every contact seen from both
grains, DEM and DCDEM alike: the stress recorder's contact stress of the whole cell) and
K_yy = sum m v_y^2 (the streaming flow is along x). Both sums are exact (the ledger's integer
accumulators, reduced over the ranks as integers), so every rank applies the same update to
the same bits and 1 and N ranks give the same trajectory. The contact log is kept at every
step for it (`wants_contacts`). P_yy is what the cell height is conjugate to, the normal
stress of plane shear (the pressure-controlled wall's P); the mean pressure (P_xx + P_yy)/2
is reported beside it (`pressure`).

The height's equation, the pressure wall's (operations/walls.py) with the seam for the wall:

    M dV/dt = (P_yy - P) L_x - c (V - V_slow),   dL_y/dt = V,   M = m_b L_x,   c = 2 zeta M omega_b,
    dV_slow/dt = (V - V_slow) / tau,             tau = SLOW_PERIODS T_b

with m_b = domain.barostat_mass per unit length (default: one layer of grains, mean grain mass
/ mean diameter) and zeta = domain.barostat_damping (default 1). The grains' y positions
follow the height affinely: when L_y changes by the factor s in a step's drift, every y is
multiplied by s (about the seam at y = 0), so the whole pack is strained at once and no grain
is pushed by the seam alone. Velocities are not changed ("remap x", not "remap v"): a grain's
y velocity is its motion relative to the dilating cell, the seam copies keep their grain's
y velocity (no y jump at the seam) and the rescale changes no kinetic energy; what this
leaves out is the dilation's own contribution to the contacts' relative velocity, eps_dot d
for a pair at distance d, beside the shear's gamma_dot d (in dense_lees_edwards the rms
eps_dot = V / L_y is 0.1 gamma_dot). The rescale does work on the contacts' springs, -C_yy dL_y / L_y (the
trapezoid of the step's two virials), which the energy ledger books in the seam's row
(EN_SEAM_FOLD: the Lees-Edwards boundary's work). The Lees-Edwards shift grows at
gamma_dot L_y(t) (Box.with_height keeps it continuous), the seam's velocity jump is
gamma_dot L_y(t), and the strips scale with the height at each list build.

Defaults that neither ring nor lag. With the affine rescale the cell's height is a spring of
stiffness L_x B / L_y on the mass M, B the pack's modulus dP_yy / d(eps_yy) (affine, about
(3/4) Z phi k_n / pi ~ k_n for Z ~ 4 and phi ~ 0.84, less once grains relax non-affinely), so
omega_b ~ sqrt(k_n / (m_b L_y)), the wall's on a bed of height L_y: for the default m_b, T_b
= 2 pi / omega_b is about sqrt(L_y / d) / 2 contact times (19 ms, ~200 steps, in the
dense_lees_edwards scene), far above dt and far below the shear time 1 / gamma_dot (1 s), and
zeta = 1 damps the mode critically about its slow mean. Measured there (docs/model.md §14): the
loose pack stays within 10% of the target from t = 0.08 s on, the 0.7 s mean is the target
within 0.1%; a 4x or 16x heavier cell lets P_yy wander twice as far and lags (16x: 5% low).
|V| is capped
at the pressure wall's v_cap (a quarter of the overlap guard's limit at the grains' contact
frequency, 0.63 m/s for the default law), which acts only while a loose start collapses.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics import barostat as bk
from ..physics.ledger import BINS
from ..scene import SceneError
from .walls import CHAIN_FORCE, SLOW_PERIODS, timestep_safety

# the stiffest the pack's modulus B = dP_yy/d(eps_yy) can be under an affine strain, in units
# of k_n: (3/4) Z phi / pi for Z = 6 contacts per grain at phi = 0.9 (the stability check's mode)
STIFFEST_MODULUS = 0.75 * 6 * 0.9 / math.pi


def _field(i):
    """A float attribute kept in the state array (physics/barostat.py), which the step path
    and the compiled loop update in place."""
    return property(lambda self: float(self.motion[i]), lambda self, x: self.motion.__setitem__(i, x))


def check_keys(s) -> bool:
    """Refuse barostat keys that do not fit the scene, by name; True if the scene has one."""
    keys = ("domain.barostat_pressure", "domain.barostat_mass")
    from ..scene import KEYS
    damping_set = s["domain.barostat_damping"] != KEYS["domain.barostat_damping"].default
    on = s["domain.barostat_pressure"] is not None
    if s["domain.y_boundary"] != "lees_edwards":
        for key in keys + (("domain.barostat_damping",) if damping_set else ()):
            if s[key] is not None:
                raise SceneError(f"{s.source}: {key} is a Lees-Edwards barostat key, but domain.y_boundary = "
                                 f"{s['domain.y_boundary']!r}"
                                 + (": a walled cell is driven at a pressure by its top wall (domain.top_wall = "
                                    "'pressure', domain.wall_pressure)" if s["domain.y_boundary"] == "walls" else "")
                                 + "; remove it or use domain.y_boundary = 'lees_edwards'")
        return False
    if not on:
        for key in ("domain.barostat_mass",) + (("domain.barostat_damping",) if damping_set else ()):
            if s[key] is not None:
                raise SceneError(f"{s.source}: {key} is set but domain.barostat_pressure is not (the cell height is "
                                 "fixed); set domain.barostat_pressure or remove it")
    return on


class Barostat:
    """The barostat of a Lees-Edwards Simulation (see the module docstring), in the place of
    the walls' operation (`sim.boundary`): `length_y`, `v` its height and rate, `p_yy` and
    `pressure` the last step's normal stress and mean pressure [N/m], the same bits on every
    rank; `build_box` the box of the last list build (a restore rebuilds its halo in it)."""
    wants_contacts = True  # the force kernels keep the contact log at every step
    moved = 0.0            # no wall grains
    rough = False

    def __init__(self, scene):
        self.scene = s = scene
        self.target = float(s["domain.barostat_pressure"])
        self.length_x = float(s["domain.length_x"])
        self.motion = np.zeros(bk.STATE_SIZE)  # (length_y, v, v_slow, c_yy, p_yy, pressure, ...)
        self.const = np.zeros(bk.CONST_SIZE)
        self.length_y = float(s["domain.length_y"])
        self.c_yy = 0.0              # the contact virial C_yy of the last forces
        self.p_yy = self.pressure = math.nan
        self.build_box = None        # set by a restore only
        self.sim = None

    length_y, v, v_slow = _field(bk.LENGTH_Y), _field(bk.V), _field(bk.V_SLOW)
    c_yy, p_yy, pressure = _field(bk.C_YY), _field(bk.P_YY), _field(bk.PRESSURE)
    step_change, rescale_margin = _field(bk.CHANGE), _field(bk.MARGIN)

    # ---- assembly (the walls' operation's interface)
    def initial(self, scene, from_scene):
        return from_scene(scene)

    def wall_grains(self, pos, vel, radius, mass, inertia, angle, spin):
        """No wall grains: the arrays as they are; the free grains' statistics for the defaults."""
        self.free_stats = dict(m_mean=float(np.mean(mass)), r_mean=float(np.mean(radius)), r_min=float(radius.min()),
                               r_max=float(radius.max()), m_min=float(mass.min()))
        n = len(pos)
        return (pos, vel, radius, mass, inertia, np.zeros(n) if angle is None else angle,
                np.zeros(n) if spin is None else spin)

    def is_free(self, rows, mass):
        return rows

    def attach(self, sim):
        """Bind to the Simulation (after its forces of step 0): the defaults, the refusals of a
        mass the time step cannot resolve and of a pressure the contact stiffness cannot carry,
        and the stress of the initial state."""
        self.sim = sim
        s = self.scene
        st = self.free_stats
        k_n = sim.law.k_n
        m_b = s["domain.barostat_mass"] if s["domain.barostat_mass"] is not None else st["m_mean"] / (2.0 * st["r_mean"])
        self.mass = m_b * self.length_x
        self.omega = math.sqrt(k_n / (m_b * self.length_y))
        self.damping = 2.0 * s["domain.barostat_damping"] * self.mass * self.omega
        self.slow_rate = sim.dt / (SLOW_PERIODS * 2.0 * math.pi / self.omega)
        self.v_cap = 0.25 * s["guards.max_overlap_fraction"] * st["r_min"] * math.sqrt(k_n / st["m_min"])
        omega_c = math.sqrt(STIFFEST_MODULUS * k_n / (m_b * self.length_y))
        zeta_c = self.damping / (2.0 * self.mass * omega_c)
        limit = 2.0 * (math.sqrt(1.0 + zeta_c ** 2) - zeta_c) / omega_c  # symplectic Euler, damped
        if sim.dt > timestep_safety() * limit:
            need = m_b * (sim.dt / (timestep_safety() * limit)) ** 2 * 1.05
            raise SceneError(f"{s.source}: domain.barostat_mass = {m_b:.4g} kg/m makes the cell height ring on the "
                             f"pack with period {2 * math.pi / omega_c:.3g} s, which needs dt <= "
                             f"{timestep_safety() * limit:.3g} s, below the grains' dt = {sim.dt:.3g} s; raise "
                             f"domain.barostat_mass (to about {need:.3g} kg/m or more) or lower dt")
        p, r_min, r_max = self.target, st["r_min"], st["r_max"]
        limit_p = s["guards.max_overlap_fraction"] * r_min * k_n / (CHAIN_FORCE * 2.0 * r_max)
        if p > limit_p:
            raise SceneError(f"{s.source}: domain.barostat_pressure = {p:.4g} N/m (stiffness number k_n / P = "
                             f"{k_n / p:.3g}) presses a contact of k_n = {k_n:.3g} N/m by P d / k_n = "
                             f"{p * 2 * r_max / k_n / r_min:.3g} of the smallest radius, and the strong force chains by "
                             f"{CHAIN_FORCE}x that, beyond guards.max_overlap_fraction = "
                             f"{s['guards.max_overlap_fraction']}: the pressure needs a stiffer contact (and so a "
                             f"smaller dt than the grains' stability limit gives now); lower domain.barostat_pressure "
                             f"to at most {limit_p:.4g} N/m or raise contact.k_n")
        self.const[:] = (sim.dt, self.target, self.length_x, self.mass, self.damping, self.slow_rate, self.v_cap,
                         sim.neighbours.skin, sim.box.shear_rate, 0.0)
        if self.build_box is None:
            self._measure()

    # ---- the step (called by the integrator)
    def drift(self):
        """With the grains' drift: L_y by dt V, the grains' y by the same factor, the box (and
        its Lees-Edwards shift) from the new height on."""
        sim = self.sim
        # a new box every step, even at rest (V = 0 at the start): the halo's dX then grows by
        # the unwrapped shift from the step after each build on, in the run and in its restart
        g, box, st = sim.grains, sim.box, self.motion
        st[bk.SHIFT_AT], st[bk.T_AT] = box.shift_at, box.t_at
        self.const[bk.BUILT_LENGTH_Y] = sim.plan.box.length_y  # (a seam copy's y moved since the build)
        # t: the time of the positions after this drift
        bk.barostat_drift(st, self.const, g.pos, len(g), (sim.step_count + 1) * sim.dt)
        self.follow_box()

    def follow_box(self):
        """The Simulation's box from the state's: the new height and the shift continuous at
        the last drift's time (Box.with_height)."""
        sim, st = self.sim, self.motion
        sim.box = sim.strips.box = _box(sim.box, st[bk.LENGTH_Y], st[bk.SHIFT_AT], st[bk.T_AT])

    def after_forces(self):
        """Once the forces are known: the stress (exact, reduced), the rescale's work into
        the ledger, then the height's rate."""
        sim = self.sim
        c_before = self._measure()
        # the work once: the books sum over the ranks
        bk.barostat_kick(self.motion, self.const, c_before, sim.energy_terms, sim.strips.rank == 0)

    def _measure(self):
        """The stress of the current forces (exact, reduced); returns C_yy before."""
        sim = self.sim
        got = sim.forces.contact_log(sim)
        if got is None:
            raise RuntimeError(f"step {sim.step_count}: the barostat's contact log was not kept")
        log, overflow = got
        acc = np.zeros((4, BINS), np.int64)
        if overflow:
            raise RuntimeError(f"step {sim.step_count}: the contact log overflowed (more contacts than spring slots: "
                               "raise contact.history_slots)")
        g = sim.grains
        bk.stress_sums(log, len(g), g.pos, g.vel, g.mass, sim.box.shear_rate, self.length_y, acc)
        return bk.take_stress(self.motion, self.const, sim.strips.exact_sum(acc))

    # ---- checkpoints: the height, its rate, the box now and at the last build
    def state(self) -> dict:
        sim = self.sim
        box, built = sim.box, sim.plan.box
        return {"length_y": self.length_y, "v": self.v, "v_slow": self.v_slow, "c_yy": self.c_yy,
                "p_yy": self.p_yy, "pressure": self.pressure,
                "shift_at": box.shift_at, "t_at": box.t_at,
                "build_length_y": built.length_y, "build_shift_at": built.shift_at, "build_t_at": built.t_at}

    def restore(self, state: dict):
        """Before the lists of the checkpoint's build (Simulation.restore): the height, rate and
        stress, the current box and the box of the build, the strips over the build's height."""
        if "length_y" not in state or "build_length_y" not in state:
            raise SceneError(f"{self.scene.source}: the checkpoint has no barostat state (written by a scene with a "
                             "fixed cell height?)")
        for key in ("length_y", "v", "v_slow", "c_yy", "p_yy", "pressure"):
            setattr(self, key, float(state[key]))
        sim = self.sim
        box = sim.box
        sim.box = sim.strips.box = _box(box, self.length_y, state["shift_at"], state["t_at"])
        self.build_box = _box(box, state["build_length_y"], state["build_shift_at"], state["build_t_at"])
        sim.strips.set_edges(np.linspace(0.0, self.build_box.length_y, sim.strips.size + 1))
        self.step_change = 0.0


def _box(box, length_y, shift_at, t_at):
    import dataclasses
    return dataclasses.replace(box, length_y=float(length_y), shift_at=float(shift_at), t_at=float(t_at))
