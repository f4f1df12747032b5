"""The walls' own operation: a pressure-controlled top wall and rough walls (docs/model.md,
"Walls"). Built only for a walled cell whose top wall is driven at a pressure or whose walls
are rough; fixed flat walls need nothing beyond the wall kernels (physics/walls.py).

Pressure-controlled top wall (domain.top_wall = "pressure"). The wall slides in x at
domain.wall_velocity_top and moves in y under the grains' force F_y and the load P L_x
(P = domain.wall_pressure, a normal stress in 2D: force per unit length of wall):

    M dv/dt = F_y - P L_x - c (v - v_slow),    M = m_w L_x,    c = 2 zeta M omega_w,
    dv_slow/dt = (v - v_slow) / tau,           tau = SLOW_PERIODS T_w

with m_w = domain.wall_mass per unit length and zeta = domain.wall_damping. In 2D the
stiffness number is kappa = k_n / P (k_n per unit thickness, P per unit length): the rigid
limit of dense-flow rheology needs kappa of 1e3 or more (da Cruz et al. 2005), a mean
overlap P d / k_n = d / kappa. F_y is summed
exactly (the wall kernels' and the wall grains' exact sums, reduced over the ranks as
integers), so every rank applies the same update to the same bits and 1 and N ranks give the
same trajectory. The wall is advanced by symplectic Euler, in step with the grains: its y
drifts by dt v with the grains' drift (so the wall grains glued to it, which the integrator
drifts by dt v too, stay on its line to the bit), then, once the forces are known, v gains
dt (F_y - P L_x - c v) / M.

The defaults, and why they neither ring nor lag. On a bed of height H the wall rests on
about L_x / d columns of H / d contacts in series (d = 2 R), a spring of stiffness
K = k_n L_x / H, so its natural angular frequency is omega_w = sqrt(K / M) = sqrt(k_n /
(m_w H)) and its period T_w = 2 pi / omega_w. The default m_w is the mass of one layer of
grains along the wall, m / d per unit length (what a row of glued grains weighs): then
T_w = 2 pi sqrt(m H / (d k_n)), about sqrt(H / d) / 2 contact times t_c (T_w ~ 9 t_c for
H = 0.4 m of d = 0.04 m grains), far above dt (t_c / 15: the wall is resolved by ~100 steps a
period) and far below the shear time 1 / gamma_dot (~1 s at I = 0.01: the wall follows the
bed's dilation within a few per cent of a strain unit, no lag). The default zeta = 1
damps the wall-on-bed mode critically, so after a change of load it settles in about one
T_w without ringing (the contacts' own damping, e_n = 0.8, gives the mode only zeta ~ 0.07).
The dashpot acts on the wall's velocity relative to its slow mean v_slow (an exponential
mean over tau = T_w; at omega_w the difference keeps 0.99 of the motion): it damps the
wall's oscillation at T_w but not its slow motions, so
the wall follows the bed's dilation and compaction (time scales of 1 / gamma_dot and
longer) without resistance, and the time-averaged F_y balances the load P L_x even while
the bed creeps (a dashpot on v itself biased the mean force by c dy / T: 2.4% for a bed
compacting by 2 cm over 2.5 s in the tests' cell; what remains is c tau dv_slow / T). For the same reason it does not slow
the wall's fall onto a loose pack; its speed is capped at v_cap = (guards.max_overlap_fraction
/ 4) R_min sqrt(k_n / m_min), the speed at which a grain meeting a rigid wall overlaps it by
a quarter of the guard's limit (0.63 m/s for the default contact law), which a steady
flow's wall never reaches.

Rough walls (domain.wall_roughness_radius r_w, domain.wall_roughness_spacing s): a row of
grains glued to each wall, centred on its line at x = (i + 1/2) s (s rounded so that a whole
number fits L_x; by default 0.9 of the widest allowed spacing, deep pockets the grains next
to the wall sink into). They are grains of infinite mass and moment of inertia: the contact law
takes an infinite partner's reduced mass as the other grain's (contact/law.py), and the
integrator's kicks (h/m = 0) leave their velocity, set to the wall's, unchanged, so they
move with the wall and are migrated, haloed and listed like any grain (they stay in the
strip at their wall). They have global ids after the free grains (bottom row, then top).
The flat wall kernels skip them (a grain on the line would overlap the line by r_w); the
force on them is part of the wall's force and their power -F . v goes to the wall's
ledger row. s lies in (2 r_w, 2 sqrt(r_w (r_w + 2 R_min))]: wall grains must not touch one
another (two infinite masses have no contact law), and a gap wider than the upper bound
would let a grain of radius R_min reach the flat wall between them and slip.
They are left out of the kinetic energy, the momentum and the profiles.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics import wall_motion as wm
from ..physics.ledger import BINS, read_back
from ..scene import SceneError

# default wall-grain spacing, as a fraction of the widest allowed, 2 sqrt(r_w (r_w + 2 R_min)):
# deep pockets the grains next to the wall sink into (3.1 R for wall grains of the grains'
# size). Narrow spacings (2.2 r_w) make a nearly flat corrugation the first layer slides
# over: in the tests' cell its grains lagged the wall by 40-50%, against 10-20% at 0.9.
ROUGH_SPACING = 0.9
BOTTOM, TOP = 0, 1
# the largest contact force of a sheared dense pack in units of the mean (the tail of the
# force distribution, a few times the mean in 2D), for the refusal of a load the contact
# stiffness cannot carry
CHAIN_FORCE = 5.0
# the span of the wall's slow mean velocity, which its dashpot leaves alone, in natural periods
SLOW_PERIODS = 1.0


def check_keys(s):
    """Refuse boundary keys that do not fit the scene's boundary, by name."""
    pressure = s["domain.top_wall"] == "pressure"
    rough = s["domain.wall_roughness_radius"] is not None or s["domain.wall_roughness_spacing"] is not None
    if s["domain.y_boundary"] != "walls":
        if pressure:
            raise SceneError(f"{s.source}: domain.top_wall = 'pressure' needs domain.y_boundary = 'walls' "
                             f"(it is {s['domain.y_boundary']!r}: a Lees-Edwards cell has no wall to load); set "
                             "domain.top_wall = 'fixed' or use walls")
        if rough:
            raise SceneError(f"{s.source}: domain.wall_roughness_radius/spacing need domain.y_boundary = 'walls' "
                             f"(it is {s['domain.y_boundary']!r}); remove them")
        for key in ("domain.wall_pressure", "domain.wall_mass"):
            if s[key] is not None:
                raise SceneError(f"{s.source}: {key} is set but domain.y_boundary = {s['domain.y_boundary']!r} has "
                                 "no wall; remove it")
        return False
    from ..scene import KEYS
    if s["domain.shear_rate"] != KEYS["domain.shear_rate"].default:
        raise SceneError(f"{s.source}: domain.shear_rate = {s['domain.shear_rate']} is a Lees-Edwards key, but "
                         "domain.y_boundary = 'walls': the walls' speeds (domain.wall_velocity_bottom/top) set the "
                         "shear; remove it or use domain.y_boundary = 'lees_edwards'")
    if pressure and s["domain.wall_pressure"] is None:
        raise SceneError(f"{s.source}: domain.top_wall = 'pressure' needs domain.wall_pressure (N/m, the normal "
                         "stress on the top wall)")
    if not pressure:
        for key in ("domain.wall_pressure", "domain.wall_mass"):
            if s[key] is not None:
                raise SceneError(f"{s.source}: {key} is set but domain.top_wall = 'fixed'; set domain.top_wall = "
                                 "'pressure' or remove it")
    if rough and s["domain.wall_roughness_radius"] is None:
        raise SceneError(f"{s.source}: domain.wall_roughness_spacing needs domain.wall_roughness_radius")
    return pressure or rough


def _motion_field(index: int) -> property:
    """A float attribute of the Boundary that is entry `index` of its motion array."""
    return property(lambda self: float(self.motion[index]), lambda self, x: self.motion.__setitem__(index, x))


class Boundary:
    """The walls' operation of a Simulation (see the module docstring). `force`: the total
    force of the grains on each wall [N] (n_walls, 2) at the last step, the same bits on
    every rank; `y`, `v`: the top wall's height and y velocity; `moved`: how far the top
    wall moved since the last list build (the neighbour schedule rebuilds before it passes
    half the skin)."""

    @classmethod
    def of(cls, scene):
        """The walls' operation, or a Lees-Edwards cell's barostat (operations/barostat.py)
        in its place, or None."""
        from . import barostat
        if barostat.check_keys(scene):
            check_keys(scene)
            return barostat.Barostat(scene)
        return cls(scene) if check_keys(scene) else None

    def __init__(self, scene):
        s = scene
        self.scene = s
        self.pressure = s["domain.top_wall"] == "pressure"
        self.load = s["domain.wall_pressure"] * s["domain.length_x"] if self.pressure else 0.0
        self.r_w = s["domain.wall_roughness_radius"]
        self.rough = self.r_w is not None
        self.n_row = 0
        self.spacing = None
        if self.rough:
            self.spacing_key = s["domain.wall_roughness_spacing"]
        # the top wall's state (y, v, v_slow, y_build, moved) in one array, which the step path
        # and the compiled loop both update in place (physics/wall_motion.py)
        self.motion = np.zeros(wm.STATE_SIZE)
        self.const = np.zeros(wm.CONST_SIZE)
        self.y = s["domain.length_y"]
        self.y_build = self.y
        self.force = np.zeros((2, 2))
        self.n_free = None

    y = _motion_field(wm.Y)
    v = _motion_field(wm.V)
    v_slow = _motion_field(wm.V_SLOW)
    y_build = _motion_field(wm.Y_BUILD)
    moved = _motion_field(wm.MOVED)

    # ---- assembly
    def initial(self, scene, from_scene):
        """The free grains of the scene's initial.kind; with rough walls placed in the cell
        between the wall grains' rows (y in [r_w, L_y - r_w]), so none overlaps them."""
        if not self.rough or scene["initial.kind"] == "file":
            # a file's grains are where its run left them, in this cell's coordinates (its own
            # wall grains are left out by initial.from_file; the check of wall_grains refuses a
            # grain that overlaps the new rows)
            return from_scene(scene)
        ly = scene["domain.length_y"]
        if ly <= 4.0 * self.r_w:
            raise SceneError(f"{scene.source}: domain.wall_roughness_radius = {self.r_w} m leaves no room between "
                             f"the rough rows in domain.length_y = {ly} m; lower it or raise the cell")
        start = from_scene(scene.with_values(domain__length_y=ly - 2.0 * self.r_w))
        start.pos[:, 1] += self.r_w
        return start

    def wall_grains(self, pos, vel, radius, mass, inertia, angle, spin):
        """The free grains' arrays with the wall grains appended (bottom row, then top): radius
        r_w, infinite mass and inertia, the wall's velocity. Checks the spacing against the
        smallest free radius and that no free grain overlaps a wall grain."""
        s = self.scene
        self.n_free = len(pos)
        r_min = float(radius.min())
        # of all free grains (every rank holds them all here): the same bits on any rank count
        self.free_stats = dict(m_mean=float(np.mean(mass)), r_mean=float(np.mean(radius)), r_min=r_min,
                               r_max=float(radius.max()), m_min=float(mass.min()))
        if self.rough:
            lo, hi = 2.0 * self.r_w, 2.0 * math.sqrt(self.r_w * (self.r_w + 2.0 * r_min))
            lx = s["domain.length_x"]
            spacing = self.spacing_key or ROUGH_SPACING * hi
            self.n_row = max(1, int(round(lx / spacing)))
            self.spacing = lx / self.n_row
            if not lo < self.spacing <= hi:
                raise SceneError(
                    f"{s.source}: domain.wall_roughness_spacing = {self.spacing:.4g} m (rounded to fit "
                    f"domain.length_x) must lie in ({lo:.4g}, {hi:.4g}] m for wall grains of radius {self.r_w} m: "
                    "above 2 r_w so wall grains do not touch (two infinite masses), at most "
                    "2 sqrt(r_w (r_w + 2 R_min)) so no grain reaches the flat wall between them; change the spacing "
                    "or domain.wall_roughness_radius")
            if self.r_w > 4.0 * float(radius.max()) or self.r_w < 0.1 * r_min:
                raise SceneError(f"{s.source}: domain.wall_roughness_radius = {self.r_w} m must lie in "
                                 f"[0.1 R_min, 4 R_max] = [{0.1 * r_min:.4g}, {4 * float(radius.max()):.4g}] m: "
                                 "much smaller grains make no roughness, much larger ones no wall")
        n = self.n_row
        x = (np.arange(n) + 0.5) * (self.spacing or 0.0)
        rows = np.zeros((2 * n, 2))
        rows[:n, 0] = rows[n:, 0] = x
        rows[n:, 1] = self.y
        wv = np.zeros((2 * n, 2))
        wv[:n, 0], wv[n:, 0] = s["domain.wall_velocity_bottom"], s["domain.wall_velocity_top"]
        if n:
            self._check_clear(s, pos, radius, rows)
        inf = np.full(2 * n, math.inf)
        zero = np.zeros(len(pos))
        return (np.vstack([pos, rows]), np.vstack([vel, wv]), np.concatenate([radius, np.full(2 * n, self.r_w or 0.0)]),
                np.concatenate([mass, inf]), np.concatenate([inertia, inf]),
                np.concatenate([zero if angle is None else angle, np.zeros(2 * n)]),
                np.concatenate([zero if spin is None else spin, np.zeros(2 * n)]))

    def _check_clear(self, s, pos, radius, rows):
        lx = s["domain.length_x"]
        for y_row in (0.0, self.y):
            near = np.flatnonzero(np.abs(pos[:, 1] - y_row) < radius + self.r_w)
            for a in near:
                dx = (pos[a, 0] - rows[:self.n_row, 0] + 0.5 * lx) % lx - 0.5 * lx
                if np.any(dx * dx + (pos[a, 1] - y_row) ** 2 < (radius[a] + self.r_w) ** 2):
                    raise SceneError(f"{s.source}: initial grain {a} at y = {pos[a, 1]:.4g} m overlaps the rough "
                                     f"wall at y = {y_row:.4g} m (wall grains of radius {self.r_w} m centred on "
                                     "the wall line); start the grains at least R + r_w from the walls")

    def attach(self, sim):
        """Bind to the Simulation (after its walls, dt and grains exist) and check that the
        wall's own motion is stable at dt and its load within the small-deformation limit."""
        self.sim = sim
        s = self.scene
        st = self.free_stats
        m_mean, r_mean, r_min, r_max, m_min = st["m_mean"], st["r_mean"], st["r_min"], st["r_max"], st["m_min"]
        if self.pressure:
            lx, ly, k_n = s["domain.length_x"], s["domain.length_y"], sim.law.k_n
            m_w = s["domain.wall_mass"] if s["domain.wall_mass"] is not None else m_mean / (2.0 * r_mean)
            self.mass = m_w * lx
            self.omega = math.sqrt(k_n / (m_w * ly))
            self.damping = 2.0 * s["domain.wall_damping"] * self.mass * self.omega
            self.slow_rate = sim.dt / (SLOW_PERIODS * 2.0 * math.pi / self.omega)  # dt / tau
            # the speed at which a grain meeting a rigid wall overlaps it by a quarter of the
            # overlap guard's limit: the wall's speed is capped there, which only acts while
            # it falls onto a loose pack (its terminal speed P / (2 zeta m_w omega_w) is ~1 m/s)
            self.v_cap = 0.25 * s["guards.max_overlap_fraction"] * r_min * math.sqrt(k_n / m_min)
            # the wall's fastest mode: on its own contacts, one per grain of the layer under it
            # (a flat wall) or two per wall grain (rough)
            per_length = 2.0 / self.spacing if self.rough else 1.0 / (2.0 * r_min)
            omega_c = math.sqrt(k_n * per_length / m_w)
            zeta_c = self.damping / (2.0 * self.mass * omega_c)
            # symplectic Euler of a damped oscillator: stable for omega dt < 2 (sqrt(1 + z^2) - z)
            limit = 2.0 * (math.sqrt(1.0 + zeta_c ** 2) - zeta_c) / omega_c
            if sim.dt > timestep_safety() * limit:
                need = m_w * (sim.dt / (timestep_safety() * 2.0 / math.sqrt(k_n * per_length / m_w))) ** 2 * 1.05
                raise SceneError(f"{s.source}: domain.wall_mass = {m_w:.4g} kg/m makes the pressure wall ring on its "
                                 f"contacts with period {2 * math.pi / omega_c:.3g} s, which needs dt <= "
                                 f"{timestep_safety() * limit:.3g} s, below the grains' dt = {sim.dt:.3g} s; raise "
                                 f"domain.wall_mass (to about {need:.3g} kg/m or more) or lower dt")
            # a contact under the load carries about P d; the strong force chains of a sheared
            # pack carry up to CHAIN_FORCE times the mean: their overlap must stay within the guard
            p = s["domain.wall_pressure"]
            limit_p = s["guards.max_overlap_fraction"] * r_min * k_n / (CHAIN_FORCE * 2.0 * r_max)
            if p > limit_p:
                raise SceneError(f"{s.source}: domain.wall_pressure = {p:.4g} N/m (stiffness number k_n / P = "
                                 f"{k_n / p:.3g}) presses a contact of k_n = {k_n:.3g} N/m by P d / k_n = "
                                 f"{p * 2 * r_max / k_n / r_min:.3g} of the smallest radius, and the strong force chains by "
                                 f"{CHAIN_FORCE}x that, beyond guards.max_overlap_fraction = "
                                 f"{s['guards.max_overlap_fraction']}: the load needs a stiffer contact (and so a smaller "
                                 f"dt than the grains' stability limit gives now); lower domain.wall_pressure to at most "
                                 f"{limit_p:.4g} N/m or raise contact.k_n")
            self.const[:] = (sim.dt, self.load, self.mass, self.damping, self.slow_rate, self.v_cap)
        self.y_build = self.y
        self._book_rough()
        self._reduce()

    # ---- the step (called by the integrator)
    def drift(self):
        """With the grains' drift: the top wall's y by dt v, and its line and rough row with it."""
        if not self.pressure:
            return
        sim = self.sim
        g = sim.grains
        wm.top_wall_drift(self.motion, self.const, sim.walls, g.pos, self.top_rows(g))
        sim.strips.y_top = self.y

    def after_forces(self):
        """Once the forces are known: the wall grains' forces and power into the wall's sums,
        the exact total force on each wall (reduced over the ranks, here or with the guard's
        collective: reduced_by_guard), then the top wall's y velocity (and its wall grains')."""
        sim = self.sim
        if sim.neighbours.build_step == sim.step_count:
            self.y_build, self.moved = self.y, 0.0
        self._book_rough()
        if self.reduced_by_guard:
            return
        self._reduce()
        if not self.pressure:
            return
        g = sim.grains
        wm.top_wall_kick(self.motion, self.const, self.force[TOP, 1], sim.walls, g.vel, self.top_rows(g))

    _NONE = np.zeros(0, np.int64)

    def top_rows(self, g):
        """The rows of this rank's grains glued to the top wall (gid >= n_free + n_row)."""
        return np.flatnonzero(g.gid >= self.n_free + self.n_row) if self.rough else self._NONE

    def rough_rows(self, g):
        """The rows of this rank's wall grains, and the wall (0 bottom, 1 top) of each."""
        if not self.rough:
            return self._NONE, self._NONE
        rows = np.flatnonzero(g.gid >= self.n_free)
        return rows, (g.gid[rows] >= self.n_free + self.n_row).astype(np.int64)

    def _book_rough(self):
        sim = self.sim
        if self.rough:
            g = sim.grains
            rows, wall = self.rough_rows(g)
            if len(rows):
                wm.rough_sums(rows, wall, g.force, g.vel, sim.wall_sum, sim.energy_terms)

    @property
    def reduced_by_guard(self) -> bool:
        """Whether the guard's collective at the step's end reduces the walls' sums (Guard.check):
        fixed walls on several ranks. Only the top wall's kick needs the total within the step;
        for fixed walls this saves one synchronisation of the ranks a step."""
        return not self.pressure and self.sim.strips.size > 1

    def take_total(self, total):
        """The walls' sums reduced over the ranks (exact integer bins) into `force`."""
        out = np.zeros(len(total))
        read_back(total, out)
        self.force[:] = out.reshape(-1, 2)  # in place: the compiled loop holds this array

    def _reduce(self):
        self.take_total(self.sim.strips.exact_sum(self.sim.wall_sum))

    def is_free(self, rows, mass):
        """The rows of `rows` that are free grains (not wall grains)."""
        return rows[np.isfinite(mass[rows])] if self.rough else rows

    # ---- checkpoints
    def state(self) -> dict:
        return {"y": self.y, "v": self.v, "v_slow": self.v_slow, "y_build": self.y_build}

    def restore(self, state: dict):
        if self.pressure:
            if "y" not in state:
                raise SceneError(f"{self.scene.source}: the checkpoint has no pressure-wall state (written by a "
                                 "scene with a fixed top wall?)")
            self.y, self.v, self.y_build = float(state["y"]), float(state["v"]), float(state["y_build"])
            self.v_slow = float(state["v_slow"])
            self.moved = abs(self.y - self.y_build)
            self.sim.walls[TOP, 0], self.sim.walls[TOP, 3] = self.y, self.v
            self.sim.strips.y_top = self.y


def timestep_safety():
    from ..timestep import DT_SAFETY
    return DT_SAFETY


def wall_sum_buffer(n_walls: int) -> np.ndarray:
    return np.zeros((2 * n_walls, BINS), np.int64)
