"""A simulation assembled from what its scene declares, after HOOMD-blue: a small owner of
the state (the grains, time, step count) and of the operations that advance it.

    integrator   operations/integrator.py  one step: kick and drift, then the neighbour
                                           schedule and the forces, then the last kick
    loop         operations/steploop.py    on one rank, the steps between those that need
                                           Python (list builds, recorders), compiled in one call
    neighbours   operations/neighbours.py  Verlet lists and halos, migration, balancing
    forces       compute_forces            the pair (and wall) kernel of the scene
    guard        operations/guard.py       the collective check at the end of each step
    recorders    pdcdem/recorders          energy ledger (always), snapshots, profiles,
                                           impacts, checkpoints: each with a trigger

The scene's method picks the DEM or DCDEM kernel, its boundary adds walls or Lees-Edwards,
its outputs add recorders; nothing else is built or compiled. The step is the same on every
rank count: forces on each owned grain are summed over neighbours in global-id order, so
1 and 2 ranks give the same bits. The compiled loop runs the step path's operations in the
same order, so a run gives the same bits with it or without it; it runs on one rank only (on
several, the halo exchange and the guard's reduction are every step), and there takes every
boundary: fixed, rough and pressure-controlled walls, Lees-Edwards and its barostat.
"""
from __future__ import annotations

import dataclasses
import gc
import math
import time

import numpy as np

from . import timestep
from .initial import InitialState, from_scene, grain_mass
from .operations.guard import Guard, SimulationError
from .operations.integrator import Integrator
from .operations.neighbours import NeighbourSchedule
from .operations.steploop import StepLoop
from .operations.walls import Boundary, wall_sum_buffer
from .forces import ContactForces
from .parallel.strips import Box, Strips
from .physics.bundles import ST_CONTACTS, STATS_SIZE
from .physics.ledger import EN_KINETIC, ENERGY_TERMS, accumulator, read_back
from .physics.ledger import kinetic_energy as add_kinetic
from .recorders.energy import EnergyLedger
from .scene import Scene, SceneError, step_count
from .state import Grains
from .timestep import contact_time  # noqa: F401  (re-exported: a scene's t_c)

__all__ = ["Simulation", "SimulationError", "InitialState", "TestFault", "contact_time"]

# Fewest surface points: below 7 the point spacing ds = 2 pi R / Np exceeds the radius, the
# surface is not resolved (Np = 3 and 5 give pair forces that are 60% and 17% out of balance
# and do not end at separation, docs/stability), so such a scene is refused.
MIN_POINTS = 7
# with output.progress = false (job scripts), rank 0 prints a plain progress line at every
# tenth of a run and at least every PROGRESS_SECONDS of wall time, none in the first
# PROGRESS_QUIET seconds (short runs, tests) and none closer together than that
PROGRESS_SECONDS = 60.0
PROGRESS_QUIET = 5.0
# default tangential springs per grain (contact.history_slots): a DEM grain rarely touches
# more than 6 partners (a dense 2D pack), a DCDEM grain about 4-9 points per partner at
# Np = 90; at larger Np a contact holds a fixed share of the points (0.14 Np at an overlap of
# 0.2 R), so the DCDEM default follows Np from 96 up to 300 (a dense sheared pack at Np = 300
# overflowed 96); beyond, a dense flow sets it (as scene.memory_estimate counts it)
HISTORY_SLOTS = {"dem": 16, "dcdem": 96}
HISTORY_SLOTS_MAX = 300


def dem_partner_bound(overlap_limit: float) -> int | None:
    """Most grains an equal-sized DEM grain can touch at once while every pair overlaps by at
    most `overlap_limit` r (guards.max_overlap_fraction), or None if that bound is not below
    HISTORY_SLOTS["dem"]. Two partners j, k of grain i are at d_ij, d_ik in [(2 - f) r, 2 r]
    and d_jk >= (2 - f) r; cos of the angle jik, (a^2 + b^2 - c^2) / (2ab), is largest at
    c = (2 - f) r and (convex or increasing in a and in b) at a corner of the (a, b) box, so
    consecutive partners around i are at least acos(max corner) apart (60 degrees at f = 0: 6,
    the hexagonal pack; 53.5 at the default f = 0.2: still 6, up to f = 0.26).
    A step whose overlaps pass f stops at the guard's overlap check, which comes before its
    overflow check, so a default of this many slots (plus the wall springs) never overflows
    where 16 did not. The used slots are then packed closer: at 57120 grains of the dense
    bench pack the DEM pair kernel alone took 12.5 ms with 8 slots, 14.6 ms with 16 (CPU time,
    interleaved in one process, load ~1.5-2; 13.4 vs 16.3 beside a memory-bound process)."""
    if not 0.0 < overlap_limit < 1.0:
        return None
    x = 2.0 - overlap_limit  # the closest centres, in units of r
    cos_max = max(1.0 - x * x / 8.0, 1.0 / x, 0.5)  # corners (2, 2), (2, x), (x, x)
    n = math.floor(2.0 * math.pi / math.acos(cos_max) + 1e-9)  # (+1e-9: never below the bound)
    return n if n < HISTORY_SLOTS["dem"] else None


@dataclasses.dataclass(frozen=True)
class TestFault:
    """Test hook: rank `rank` goes bad after the drift of step `step`: kind "nan" makes a
    grain's velocity NaN (the guards must stop every rank), "raise" raises RuntimeError (the
    CLI must end every rank). No scene input fails on a single rank, so the failure tests
    inject one."""
    __test__ = False  # not a pytest class
    rank: int
    step: int
    kind: str

    def __post_init__(self):
        if self.kind not in ("nan", "raise"):
            raise ValueError(f"TestFault: kind = {self.kind!r}, expected 'nan' or 'raise'")

    @classmethod
    def parse(cls, text: str) -> "TestFault":
        """From "RANK:STEP:KIND"."""
        try:
            rank, step, kind = text.split(":")
            return cls(int(rank), int(step), kind)
        except ValueError:
            raise ValueError(f"test fault {text!r}: expected RANK:STEP:nan or RANK:STEP:raise") from None

    def apply(self, sim):
        if sim.step_count == self.step:
            if self.kind == "raise":
                raise RuntimeError(f"test fault: fault injected at step {self.step}")
            sim.grains.vel[:1] = np.nan


class Simulation:
    """A run of one scene on the ranks of `comm` (default MPI.COMM_WORLD).

    Simulation(scene, comm=None, *, initial=None, dt_safety=timestep.DT_SAFETY, fault=None,
               compiled_loop=True)

    scene      a Scene (pdcdem.load_scene): method, grains, contact law, time, domain, outputs
    initial    an InitialState (positions, velocities, radii, optional angles and spins) to
               start from instead of the scene's initial.kind; global ids follow its rows
    dt_safety  dt may be at most this fraction of the linear stability limit (timestep.py):
               above it the scene is refused, or warned of for dense packs; math.inf checks
               nothing (studies that look for the real blow-up)
    fault      a TestFault (tests of the failure handling only)
    compiled_loop  False: every step through the step path, never the compiled loop
               (operations/steploop.py; the same bits either way, so only for comparisons)

    On construction the grains are placed, the neighbour lists built and the forces of the
    initial state computed; the energy ledger (`ledger`) is attached as the first recorder.
    `run(n)` advances n steps (default: to time.t_end) and finishes the recorders.

    State: `grains` (this rank's, state.Grains), `step_count`, `t`, `dt`, `n_steps` (to
    time.t_end), `stats` (the last step's contact statistics, reduced over the ranks),
    `wall_force`, `strips` (the decomposition), `box`. Operations: `integrator`,
    `neighbours`, `guard`, `recorders`, `loop` (the compiled step loop: `loop.why_not`, why
    this run never uses it, None on one rank without a test fault; `loop.steps`, the steps
    it took), and `boundary` (operations/walls.py: a pressure-
    controlled top wall or rough walls; operations/barostat.py: a Lees-Edwards barostat; None
    otherwise). Methods marked collective must be called on every
    rank together.
    """

    def __init__(self, scene: Scene, comm=None, *, initial: InitialState | None = None,
                 dt_safety: float = timestep.DT_SAFETY, fault: TestFault | None = None,
                 compiled_loop: bool = True):
        from mpi4py import MPI
        self.scene = scene
        self.comm = comm or MPI.COMM_WORLD
        self.dcdem = scene.is_dcdem
        self.n_points = scene["dcdem.points"] if self.dcdem else 0
        if self.dcdem and self.n_points < MIN_POINTS:
            raise SceneError(f"{scene.source}: dcdem.points = {self.n_points} puts the surface points "
                             f"{2 * math.pi / self.n_points:.2f} R apart, more than the grain radius: the surface is "
                             f"not resolved and the pair forces are meaningless; use dcdem.points >= {MIN_POINTS} "
                             "(the paper uses 30 to 900)")
        slots = scene["contact.history_slots"]
        self.slots = slots if slots is not None else (max(HISTORY_SLOTS["dcdem"], min(self.n_points, HISTORY_SLOTS_MAX)) if self.dcdem
                                                      else HISTORY_SLOTS["dem"])
        self.forces = ContactForces(scene, self.n_points, self.slots)
        self.law = self.forces.law

        # the walls' operation (pressure-controlled top wall, rough walls), or None; refuses
        # boundary keys that do not fit the boundary
        self.boundary = Boundary.of(scene)
        start = initial if initial is not None else (self.boundary.initial(scene, lambda s: from_scene(s, self.comm))
                                                     if self.boundary else from_scene(scene, self.comm))
        self.preparation = start.info  # what made the initial state (compressed_pack, file), or None
        pos, vel, radius = start.pos, start.vel, start.radius
        angle, spin = start.angle, start.spin
        mass, inertia = grain_mass(scene, radius)
        self.dt, self.t_contact, self.dt_warning = timestep.choose(scene, self.law.k_t, self.law.ct_ratio, mass,
                                                                   inertia, radius, dt_safety)
        if self.boundary is not None:  # wall grains (rough walls) after the free grains
            pos, vel, radius, mass, inertia, angle, spin = self.boundary.wall_grains(pos, vel, radius, mass, inertia,
                                                                                     angle, spin)
        if slots is None and not self.dcdem and len(radius) and radius.min() == radius.max():
            # equal grains: at most dem_partner_bound partners and one spring per wall line
            bound = dem_partner_bound(float(scene["guards.max_overlap_fraction"]))
            if bound is not None:
                self.slots = self.forces.slots = min(HISTORY_SLOTS["dem"], bound + len(self._walls()))
        self.step_count = 0
        self.t = 0.0
        self.n_steps = step_count(scene, self.dt)  # (SceneError if too many to count)

        self.box = self._box(pos)
        r_max = float(radius.max())
        # largest centre distance at which two grains interact, plus the candidate search
        self.margin = self.forces.margin(r_max)
        self.reach = 2.0 * r_max + self.margin + 1e-12
        self.neighbours = NeighbourSchedule(self, scene["neighbours.skin"], float(radius.min()))
        y_range = (float(pos[:, 1].min()) - r_max, float(pos[:, 1].max()) + r_max)
        self.strips = Strips(self.comm, self.box, self.reach + self.skin, y_range)
        if self.dt_warning:
            self.log(self.dt_warning)
        self.walls = self._walls()
        mine = np.flatnonzero(self.strips.owner(pos[:, 1]) == self.strips.rank)
        self.grains = Grains.create(pos[mine], vel[mine], radius[mine], mass[mine], inertia[mine], gid=mine,
                                    angle=None if angle is None else angle[mine],
                                    spin=None if spin is None else spin[mine],
                                    n_points=self.n_points, slots=self.slots)
        self.wall_force = np.zeros((len(self.walls), 2))
        self.wall_sum = wall_sum_buffer(len(self.walls))  # the same, exactly (physics/walls.py)
        self.stats = np.zeros(STATS_SIZE)
        # "loop": the steps the compiled loop took (all their parts)
        self.timers = dict.fromkeys(("neighbours", "contacts", "integrate", "halo", "guard", "loop"), 0.0)
        self.recorders = []
        # stop_signal: set on this rank (SIGTERM); stop_requested: the collective verdict of
        # the per-step guard, the same on every rank at the same step
        self.stop_signal = self.stop_requested = False
        self.fault = fault if fault is not None and fault.rank == self.strips.rank else None
        self.integrator = Integrator(self, scene["time.integrator"])
        self.guard = Guard(self)
        self.loop = StepLoop(self)
        if not compiled_loop:
            self.loop.why_not = "switched off (Simulation(compiled_loop=False))"
        self.contact_points = np.zeros(len(self.grains), np.int64)
        self.neighbours.start(0)
        self.compute_forces(dt_hist=0.0)
        if self.boundary is not None:
            self.boundary.attach(self)
        self.guard.check()
        # every run keeps the energy ledger (its sums ride on the guard's reduction)
        self.ledger = EnergyLedger()
        self.add_recorder(self.ledger)

    # ---- assembly from the scene
    def _box(self, pos) -> Box:
        s = self.scene
        if s["domain.y_boundary"] == "none":
            return Box(math.inf, math.inf, False, "none")
        return Box(s["domain.length_x"], s["domain.length_y"], True, s["domain.y_boundary"],
                   s["domain.shear_rate"] if s["domain.y_boundary"] == "lees_edwards" else 0.0)

    def _walls(self) -> np.ndarray:
        s = self.scene
        if s["domain.y_boundary"] != "walls":
            return np.zeros((0, 4))
        # (y_w, inward normal, x velocity, y velocity): the top wall's y and y velocity change
        # when it is pressure-controlled (operations/walls.py)
        return np.array([[0.0, 1.0, s["domain.wall_velocity_bottom"], 0.0],
                         [s["domain.length_y"], -1.0, s["domain.wall_velocity_top"], 0.0]])

    # ---- the schedule's state, for the writers and the tests
    @property
    def skin(self) -> float:
        """The Verlet skin [m] (neighbours.skin)."""
        return self.neighbours.skin

    @property
    def build_step(self) -> int:
        """The step of the last neighbour-list build (checkpoints store it)."""
        return self.neighbours.build_step

    @property
    def rebuilds(self) -> int:
        """Neighbour-list builds so far on this rank (the same count on every rank)."""
        return self.neighbours.rebuilds

    @property
    def operations(self) -> tuple:
        """The step's operations in the order a step runs them: the integrator (which calls
        the neighbour schedule and compute_forces between its kicks), the guard, then the
        recorders."""
        return (self.integrator, self.neighbours, self.guard, *self.recorders)

    # ---- recorders
    def add_recorder(self, recorder):
        """Attach a recorder (pdcdem.recorders.Recorder): it records after each step its
        trigger names, from the current step on (collective if the recorder is)."""
        self.recorders.append(recorder)
        recorder.attach(self)
        return recorder

    def remove_recorder(self, recorder):
        """Detach a recorder (without finishing it)."""
        self.recorders.remove(recorder)

    # ---- one step
    def step(self):
        """Collective: one time step (integrator, neighbour schedule, forces, guard), then the
        recorders whose trigger names this step."""
        t0 = self.integrator.step()
        self.guard.check()  # on the final state of the step (after the VV correction)
        self.timers["guard"] += time.perf_counter() - t0
        self.record_step()

    def record_step(self):
        """The recorders whose trigger names the current step (after its guard)."""
        step = self.step_count
        for r in self.recorders:
            if step >= r.next_step:
                r.record(self)
                r.last_step = step
                r.next_step = r.trigger.next_due(step)

    def _spare_forces(self, n):
        spare, self._forces_spare = getattr(self, "_forces_spare", None), None
        if spare is not None and len(spare[1]) == n:
            return spare
        return np.empty((n, 2)), np.empty(n)

    def compute_forces(self, dt_hist: float):
        """The contact forces of the current state (forces.py), with dt_hist the step over
        which the tangential springs advance (0 at a start: no slip yet)."""
        t0 = time.perf_counter()
        stats, energy = self.forces.compute(self, dt_hist)
        self.timers["contacts"] += time.perf_counter() - t0
        # reduced by the guard at the end of the step; the energy terms are the ledger's
        self._stats_local, self.energy_terms = stats, energy
        self._checked = None  # the guard's (alarm, displacement), if the step's last pass takes them

    def kinetic_energy(self) -> float:
        """Collective: the kinetic energy of all grains now, summed exactly (the same bits on
        any number of ranks)."""
        g, energy = self.grains, accumulator()
        add_kinetic(len(g), g.vel, g.spin, g.mass, g.inertia, energy)
        out = np.zeros(ENERGY_TERMS)
        read_back(self.strips.exact_sum(energy), out)
        return float(out[EN_KINETIC])

    def request_stop(self):
        """Ask for a clean stop (safe in a signal handler): the guard of the next step tells
        every rank, which then finish the step and their recorders (final snapshot, checkpoint)."""
        self.stop_signal = True

    def restore(self, checkpoint):
        """Collective: continue from a checkpoint (io.checkpoint.read_checkpoint): this strip's
        grains with the forces and tangential springs saved, and the step count. Forces are
        not recomputed, so the next step is bit for bit the one the uninterrupted run takes.
        Rigid surface points are rebuilt from position and angle; wall_force reads zero until
        the next step. The recorders' states are restored by the caller (each recorder's
        restore(checkpoint.recorders[name])), after they are attached."""
        # owners, halo and lists as the uninterrupted run had them since its last build: chosen
        # by the positions at that build, with nothing folded or migrated since
        if self.boundary is not None:  # the wall's height and velocity (a barostat's strips) before the owners
            self.boundary.restore(checkpoint.boundary)
        y = checkpoint.grains["pos_ref"][:, 1]
        mine = np.flatnonzero(self.strips.owner(y) == self.strips.rank)
        self.grains = checkpoint.rows_for(mine, self.n_points, self.slots)
        self.step_count = checkpoint.step
        self.t = self.step_count * self.dt
        self.wall_force[:] = 0.0
        self.contact_points = np.zeros(len(self.grains), np.int64)
        self.neighbours.start(checkpoint.build_step)
        for r in self.recorders:  # attached before (the ledger): due from the restored step on
            r.next_step = r.trigger.next_due(self.step_count)

    # ---- running
    def log(self, text):
        """Print on rank 0."""
        if self.strips.rank == 0:
            print(text, flush=True)

    def run(self, n_steps: int | None = None, progress: bool | None = None):
        """Collective: advance n_steps steps (default: to time.t_end), or fewer if a stop is
        requested, then finish every recorder (final snapshot, checkpoint, last ledger row).
        Raises SimulationError on every rank if a guard stops the run.
        progress: True, a progress bar on rank 0; False, nothing; None (default), as the
        scene's output.progress says: a bar, or when off plain lines for cluster logs (step,
        t, steps/s, ETA, contacts, energy balance) at every tenth of the run and at least
        every PROGRESS_SECONDS, none in the first PROGRESS_QUIET seconds."""
        n_steps = self.n_steps - self.step_count if n_steps is None else n_steps
        # progress=None: the scene's choice, a bar or (off) plain lines; False: silent
        report = _Progress(self, n_steps, "bar" if (progress or (progress is None and self.scene["output.progress"]))
                           else "lines" if progress is None else None)
        # the objects alive now (the scene, the state, numba's compiled kernels) outlive the
        # run: frozen, the garbage collections the run's short-lived objects trigger skip them
        # (else a full collection walks every object numba made, some 10% of a small run)
        gc.freeze()
        try:
            done = 0
            while done < n_steps:
                # the compiled loop up to the next step that needs Python (and not past the next
                # progress report), else one step of the step path
                m = self.loop.budget(min(n_steps, report.next + 1 if report.next >= done else n_steps) - done)
                taken = self.loop.run(m) if m else 0
                if not taken:
                    self.step()
                    taken = 1
                done += taken
                if self.stop_requested:  # the same step on every rank: recorders finish collectively
                    break
                if done - 1 == report.next:
                    report.update(done)
        finally:
            gc.unfreeze()
            report.close()
        for r in self.recorders:
            r.finish(self)

    # ---- global views (collective)
    def global_rows(self, fields=("gid", "pos", "vel", "angle", "spin", "radius")) -> dict | None:
        """All grains' fields on rank 0, ordered by global id (None elsewhere)."""
        g = self.grains
        # explicit widths: reshape(0, -1) fails for a rank without grains
        cols = [getattr(g, f).reshape(len(g), int(np.prod(getattr(g, f).shape[1:]))).astype(float) for f in fields]
        rows = self.strips.gather_rows(np.hstack(cols) if len(g) else np.zeros((0, sum(c.shape[1] for c in cols))))
        if rows is None:
            return None
        rows = rows[np.argsort(rows[:, 0], kind="stable")] if fields[0] == "gid" else rows
        out, col = {}, 0
        for f, c in zip(fields, cols):
            w = c.shape[1]
            v = rows[:, col:col + w]
            out[f] = v[:, 0] if w == 1 and getattr(g, f).ndim == 1 else v
            col += w
        out["gid"] = out["gid"].astype(np.int64) if "gid" in out else None
        return out

    def momentum(self) -> np.ndarray:
        """Total (p_x, p_y, L_z about the origin) of all grains, reduced over ranks."""
        g = self.grains
        free = np.isfinite(g.mass)  # wall grains (infinite mass) belong to the walls
        p = g.mass[free][:, None] * g.vel[free]
        lz = np.sum(g.pos[free, 0] * p[:, 1] - g.pos[free, 1] * p[:, 0] + g.inertia[free] * g.spin[free])
        return self.strips.sum([p[:, 0].sum(), p[:, 1].sum(), lz])



class _Progress:
    """Rank 0's report on one run() call: a tqdm bar ("bar"), plain lines ("lines") or
    nothing. The run loop calls update(done) when it reaches step index `next`: every CHECK
    steps and at each tenth of the run (where a line may fall due), so a step costs it one
    comparison, and the compiled step loop (which stops there) a call every CHECK steps."""
    CHECK = 500

    def __init__(self, sim, n_steps: int, kind: str | None):
        self.sim, self.n, self.kind = sim, n_steps, kind
        self.next = -1  # never equal to a step index
        self.bar = None
        if kind is None or n_steps <= 0 or sim.strips.rank != 0:
            return
        self.t0 = self.last_line = time.perf_counter()
        self.first = sim.step_count
        self.tenth = 1  # the next tenth of the run that earns a line
        if kind == "bar":
            from tqdm import tqdm
            self.bar = tqdm(total=n_steps, unit="step", mininterval=1.0, dynamic_ncols=True,
                            desc=f"{sim.scene['scene.name']} ({sim.strips.size} rank{'s' * (sim.strips.size > 1)})")
        self.next = self._next(0)

    def _status(self) -> str:
        sim = self.sim
        return (f"t={sim.t:.4g}s contacts={int(sim.stats[ST_CONTACTS])} "
                f"energy balance {sim.ledger.rows[-1][-1]:+.1e}")

    def _next(self, done: int) -> int:
        """The step index of the next check after `done` steps: CHECK steps on, or the step
        that reaches the next tenth of the run, if sooner."""
        tenth_step = -(-self.tenth * self.n // 10)  # the fewest steps with done * 10 >= tenth * n
        return min(done + self.CHECK, max(tenth_step, done + 1), self.n) - 1

    def update(self, done: int):
        tenth = done * 10 >= self.tenth * self.n
        if tenth:
            self.tenth = done * 10 // self.n + 1
        self.next = self._next(done)
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix_str(self._status(), refresh=False)
            return
        now = time.perf_counter()
        since = now - self.last_line
        if now - self.t0 < PROGRESS_QUIET or not (since >= PROGRESS_SECONDS or (tenth and since >= PROGRESS_QUIET)):
            return
        self.last_line = now
        sim = self.sim
        rate = done / (now - self.t0)
        eta = (self.n - done) / rate if rate > 0 else math.inf
        sim.log(f"{sim.scene['scene.name']}: step {sim.step_count}/{self.first + self.n} ({100 * done / self.n:.0f}%), "
                f"t = {sim.t:.4g} s, {rate:.0f} steps/s, ETA {_duration(eta)}, {int(sim.stats[ST_CONTACTS])} contacts, "
                f"energy balance {sim.ledger.rows[-1][-1]:+.1e}")

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}h{rest // 60:02d}m" if h else f"{rest // 60}m{rest % 60:02d}s"
