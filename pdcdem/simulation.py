"""A simulation assembled from what its scene declares.

The scene's method picks the DEM or DCDEM kernel, its boundary adds walls or Lees-Edwards,
its outputs add recorders; nothing else is built or compiled. The step is the same on every
rank count: forces on each owned grain are summed over neighbours in global-id order, so
1 and 2 ranks give the same bits.

Neighbour lists and halos are Verlet lists (neighbours.skin): built with the reach widened by
the skin and kept until a grain has moved half of it, a decision taken collectively, so every
rank rebuilds at the same step. Only a build folds grains into the cell, migrates them and
balances the strips; in between, the halo copies are refreshed in place every step. The
schedule depends on the trajectory alone, and a checkpoint stores the positions of the last
build, so a restarted run rebuilds (and folds) exactly where the uninterrupted one does.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from . import initial
from .analysis.energy import EnergyLedger
from .parallel.strips import Box, Strips
from .forces import ContactForces
from .physics.bundles import ST_CONTACTS, ST_LOST_CENTRE, ST_MAX_OVERLAP, ST_MAX_OVERLAP_GID, ST_MAX_POINTS, STATS_SIZE
from .physics.guard import (GF_ALARM, GF_LOST_CENTRE, GF_MAX_POINTS, GF_MOVED, GF_NONFINITE, GF_OVERFLOW, GF_OVERLAP,
                           GF_STOP, GUARD_FLAGS, guard_pass)
from .physics.integrate import kick_correct, kick_drift, kick_factors, predict
from .physics.ledger import EN_KINETIC, ENERGY_TERMS, accumulator, read_back
from .physics.ledger import kinetic_energy as add_kinetic
from .contact import damping_beta
from .physics.neighbours import entry_owners, max_displacement, neighbour_lists, spatial_order
from .scene import Scene, SceneError
from .state import Assembled, Grains

# Test hook only: "RANK:STEP:nan|raise" makes one rank go bad at one step (a grain's velocity
# becomes NaN, or an exception), because no scene input fails on a single rank; the failure
# tests use it to show that every rank then stops, naming the rank and the cause.
TEST_FAULT = "PDCDEM_TEST_FAULT"

# Fewest surface points: below 7 the point spacing ds = 2 pi R / Np exceeds the radius, the
# surface is not resolved (Np = 3 and 5 give pair forces that are 60% and 17% out of balance
# and do not end at separation, docs/stability), so such a scene is refused.
MIN_POINTS = 7
# default tangential springs per grain: a DEM grain rarely touches more than 6 partners (a dense
# 2D pack), a DCDEM grain about 4-9 points per partner
HISTORY_SLOTS = {"dem": 16, "dcdem": 96}
# default Verlet skin, in units of the smallest radius: fewer rebuilds against longer lists
SKIN_RADII = 0.3
# steps between spatial sorts of the owned grains (at the next list build; LAMMPS's atom sort
# default): grains mix slowly, and a sort gathers every field of every grain
SORT_EVERY = 1000


class SimulationError(RuntimeError):
    """A run stopped by a guard; raised identically on every rank."""


def contact_time(k_n, e_n, m_eff):
    """Analytic duration of a linear spring-dashpot contact (SPEC section 2)."""
    beta = damping_beta(e_n)
    omega = math.sqrt(k_n / m_eff) * math.sqrt(1.0 - 0.25 * beta * beta)
    return math.pi / omega


class Simulation:
    def __init__(self, scene: Scene, comm=None):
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
        self.slots = slots if slots is not None else HISTORY_SLOTS["dcdem" if self.dcdem else "dem"]
        self.forces = ContactForces(scene, self.n_points, self.slots)
        self.law = self.forces.law

        pos, vel, radius = self._initial_state()
        mass, inertia = initial.grain_mass(scene, radius)
        self.dt = self._time_step(mass, inertia, radius)
        self.step_count = 0
        self.t = 0.0
        self.n_steps = int(math.ceil(scene["time.t_end"] / self.dt - 1e-9))

        self.box = self._box(pos)
        r_max = float(radius.max())
        # largest centre distance at which two grains interact, plus the candidate search
        self.margin = self.forces.margin(r_max)
        self.reach = 2.0 * r_max + self.margin + 1e-12
        skin = scene["neighbours.skin"]
        self.skin = float(SKIN_RADII * radius.min() if skin is None else skin)
        y_range = (float(pos[:, 1].min()) - r_max, float(pos[:, 1].max()) + r_max)
        self.strips = Strips(self.comm, self.box, self.reach + self.skin, y_range)
        if self.dt_warning:
            self.log(self.dt_warning)
        self.walls = self._walls()
        mine = np.flatnonzero(self.strips.owner(pos[:, 1]) == self.strips.rank)
        self.grains = Grains.create(pos[mine], vel[mine], radius[mine], mass[mine], inertia[mine],
                                    gid=mine, n_points=self.n_points, slots=self.slots)
        self.wall_force = np.zeros((len(self.walls), 2))
        self.stats = np.zeros(STATS_SIZE)
        self.timers = dict.fromkeys(("neighbours", "contacts", "integrate", "halo", "guard"), 0.0)
        self._guard_buf = np.zeros(STATS_SIZE + GUARD_FLAGS)
        self._overlap_limit = float(scene["guards.max_overlap_fraction"])
        self.warned_lost_centre = False
        self.recorders = []
        # stop_signal: set on this rank (SIGTERM); stop_requested: the collective verdict of
        # the per-step guard, the same on every rank at the same step
        self.stop_signal = self.stop_requested = False
        fault = os.environ.get(TEST_FAULT, "").split(":")
        self._fault = (int(fault[1]), fault[2]) if len(fault) == 3 and int(fault[0]) == self.strips.rank else None
        self.rebuilds = 0  # list builds on this rank (the same count on every rank)
        self._balanced_at = 0
        self.verlet = scene["time.integrator"] == "velocity_verlet"
        self._moved_next = None  # the largest displacement after the next drift (the guard's)
        self.contact_points = np.zeros(len(self.grains), np.int64)
        self._sort()
        self._build(0)
        self._refresh()
        self.compute_forces(dt_hist=0.0)
        self._guard()
        # every run keeps the energy ledger (its sums ride on the guard's reduction)
        self.ledger = EnergyLedger()
        self.add_recorder(self.ledger)

    # ---- assembly from the scene
    def _initial_state(self):
        s = self.scene
        if s["initial.kind"] == "impact_pair":
            if s["domain.y_boundary"] != "none":
                raise SceneError(f"{s.source}: initial.kind = 'impact_pair' needs domain.y_boundary = 'none'")
            pos, vel, radius = initial.impact_pair(s)
            initial.check_no_overlap(pos, radius)
        else:
            if s["domain.y_boundary"] == "none":
                raise SceneError(f"{s.source}: initial.kind = 'random_pack' needs domain.y_boundary = "
                                 "'walls' or 'lees_edwards'")
            pos, vel, radius = initial.random_pack(s)
            initial.check_no_overlap(pos, radius, s["domain.length_x"])
        return pos, vel, radius

    def _box(self, pos) -> Box:
        s = self.scene
        if s["domain.y_boundary"] == "none":
            return Box(math.inf, math.inf, False, "none")
        return Box(s["domain.length_x"], s["domain.length_y"], True, s["domain.y_boundary"],
                   s["domain.shear_rate"] if s["domain.y_boundary"] == "lees_edwards" else 0.0)

    def _walls(self) -> np.ndarray:
        s = self.scene
        if s["domain.y_boundary"] != "walls":
            return np.zeros((0, 3))
        return np.array([[0.0, 1.0, s["domain.wall_velocity_bottom"]],
                         [s["domain.length_y"], -1.0, s["domain.wall_velocity_top"]]])

    def _time_step(self, mass, inertia, radius) -> float:
        """dt from steps_per_collision and the stiffest (lightest) pair, or the explicit dt,
        checked against the linear stability limit of the code's own scheme (timestep.py):
        refused above DT_SAFETY of the limit of two of the lightest grains in contact (sticking,
        with mu > 0, where contacts can last: more than two grains, or walls); a warning above
        DT_SAFETY of the limit of a dense pack of them."""
        from . import timestep
        s = self.scene
        c = s.contact
        light = np.sort(mass)[:2]
        m_eff = light[0] * light[1] / (light[0] + light[1]) if len(mass) > 1 else mass[0]
        t_c = contact_time(c.k_n, c.e_n, m_eff)
        dt = s["time.dt"] if s["time.dt"] is not None else t_c / s["time.steps_per_collision"]
        self.t_contact = t_c
        self.dt_warning = None
        if not math.isfinite(timestep.DT_SAFETY):  # a study looking for the real blow-up
            return dt
        k = int(np.argmin(mass))
        grain = (float(radius[k]), float(mass[k]), float(inertia[k]))
        law = dict(k_n=c.k_n, k_t=self.law.k_t, e_n=c.e_n, ct_ratio=self.law.ct_ratio)
        integrator = s["time.integrator"]
        lasting = len(mass) > 2 or s["domain.y_boundary"] == "walls"
        sticking = lasting and c.mu > 0
        limit = timestep.DT_SAFETY * timestep.pair_limit(law, grain, integrator, sticking)
        key = "time.dt" if s["time.dt"] is not None else "time.steps_per_collision"
        if dt > limit:
            raise SceneError(
                f"{s.source}: {key} gives dt = {dt:.4g} s, above the explicit stability limit {limit:.4g} s "
                f"({timestep.DT_SAFETY} of the linear limit of {integrator} for two of the lightest grains in "
                f"{'sticking ' if sticking else ''}contact); use time.dt <= {limit:.4g} s or "
                f"time.steps_per_collision >= {math.ceil(t_c / limit)} (docs/stability)")
        if len(mass) > 2:
            pack = timestep.pack_limit(law, grain, integrator, c.mu > 0, below=dt / timestep.DT_SAFETY)
            if pack is not None:
                contacts = "sticking" if c.mu > 0 else "frictionless"
                self.dt_warning = (
                    f"warning: dt = {dt:.4g} s is above {timestep.DT_SAFETY} of the linear stability limit "
                    f"{pack:.4g} s of a dense hexagonal pack of these grains ({contacts} contacts, {integrator}): "
                    f"a crowded region may become unstable (the guards stop a blow-up); "
                    f"time.steps_per_collision >= {math.ceil(t_c / (timestep.DT_SAFETY * pack))} keeps below it "
                    "(docs/stability)")
        return dt

    def add_recorder(self, recorder):
        self.recorders.append(recorder)
        recorder.start(self)

    # ---- one step
    def _after_move(self):
        """Rebuild the lists and the halo if a grain has moved too far (folding, migrating and
        balancing then), else refresh the halo copies in place; surface points follow."""
        t0 = time.perf_counter()
        if self._fault and self.step_count == self._fault[0]:
            if self._fault[1] == "raise":
                raise RuntimeError(f"{TEST_FAULT}: fault injected at step {self.step_count}")
            self.grains.vel[:1] = np.nan
        lists = self.timers["neighbours"]
        if self._rebuild_due():
            self._rebuild()
        self._refresh()
        self.timers["halo"] += time.perf_counter() - t0 - (self.timers["neighbours"] - lists)

    def _rebuild_due(self) -> bool:
        """Collective: some grain may have come within reach of one not in its list. A pair's
        distance changes by at most the two grains' displacements since the build, plus, across
        the Lees-Edwards seam, the growth of dX; the lists hold pairs up to one skin beyond reach.
        The largest displacement is the one the last guard reduced (its pass predicted this
        drift with the drift's own operations, so it is exact); after a restore it is reduced
        here."""
        if self.skin == 0.0 or self.strips.edges_moved:
            return True
        moved, self._moved_next = self._moved_next, None
        if moved is None:
            g = self.grains
            moved = self.strips.max([max_displacement(g.pos, g.pos_ref, len(g))])[0]
        seam = abs(self.box.le_velocity) * (self.t - self.t_build) if self.strips.ring else 0.0
        return 2.0 * moved + seam > self.skin

    def _rebuild(self):
        g = self.grains
        self.strips.apply_box(g, self.t)
        every = self.scene["parallel.balance_every"]
        if every and self.step_count - self._balanced_at >= every:  # at the same builds on every rank
            self._balanced_at = self.step_count
            self.strips.balance(g.pos[:, 1], 1.0 + self.contact_points)
        self.grains = self.strips.migrate(g)
        if self.step_count - self._sorted_at >= SORT_EVERY:
            self._sort()
        self.grains.pos_ref[:] = self.grains.pos
        self._build(self.step_count)

    def _sort(self):
        """Put the owned grains in spatial order (rows of cells one reach high), so that
        neighbours sit close in memory: the kernels' reads of a neighbour then mostly hit the
        cache (at 57k DEM grains the contact kernel and list build are ~1.5x faster sorted).
        Forces are summed in global-id order, so the order of the rows changes no result."""
        g = self.grains
        self._sorted_at = self.step_count
        if len(g) > 1:
            self.grains = g.take(spatial_order(g.pos, self.reach + self.skin))

    def _build(self, step: int):
        """Halo and neighbour lists for the positions at the build of `step` (pos_ref), into
        new assembled arrays; a restart calls it with the checkpoint's last build."""
        g = self.grains
        self.build_step, self.t_build = step, step * self.dt
        self.plan, halo, halo_ref = self.strips.build_halo(g, self.t_build)
        t0 = time.perf_counter()
        # the rows are fixed until the next build: the kicks' h/m and h/J per grain now
        self._kick = kick_factors(0.5 * self.dt if self.verlet else self.dt, g.mass, g.inertia)
        self.asm = Assembled.around(g, halo)
        if len(self.walls):  # the owned grains the wall kernels loop over
            from .physics.walls import wall_candidates
            self.wall_near = wall_candidates(g.pos_ref, g.radius, self.walls, self.skin)
        self.lists = None
        if len(g):
            ref = np.concatenate([g.pos_ref, halo_ref])
            self.lists = self.pair_lists(neighbour_lists(ref, self.asm.radius, self.asm.gid, len(g), len(self.asm),
                                                         self.margin + self.skin, self.reach + self.skin))
        self.rebuilds += 1
        self.timers["neighbours"] += time.perf_counter() - t0

    @staticmethod
    def pair_lists(lists):
        """(start, index, owner, touching) from neighbour_lists' (start, index): the owner of
        each entry and a buffer for the entries that may touch (the pair kernels read the
        lists flat)."""
        start, index = lists
        return start, index, entry_owners(start), np.empty(len(index), np.int64)

    def _refresh(self):
        """Halo copies from their owners' current state (the force kernels then place the rigid
        surface points of the grains they need from position and angle)."""
        asm = self.asm
        self.strips.refresh_halo(self.plan, asm, self.t)

    def step(self):
        t0 = time.perf_counter()
        dt = self.dt
        g = self.grains
        if self.verlet:
            # The dashpots and springs need v(t+dt), not the half-step velocity: predict it
            # with the old forces and correct once the new ones are known. Without this the
            # scheme is leapfrog (the same positions as semi-implicit Euler) and restitution
            # is off by ~1% at 50 steps per collision.
            predict(len(g), g.pos, g.angle, g.vel, g.spin, g.force, g.torque, *self._kick, dt)
            self.step_count += 1
            self.t = self.step_count * dt
            self.timers["integrate"] += time.perf_counter() - t0
            self._after_move()
            g = self.grains
            # the old forces for the correction: the arrays themselves, the new ones go to
            # last step's spare pair (cheaper than copying them)
            f_old, t_old = g.force, g.torque
            g.force, g.torque = self._spare_forces(len(g))
            self.compute_forces(dt)
            self._forces_spare = (f_old, t_old)
            t1 = time.perf_counter()
            self._checked = kick_correct(len(g), g.vel, g.spin, g.force, g.torque, f_old, t_old, *self._kick,
                                         g.pos, g.pos_ref, dt, self._stats_local, float(self.stop_signal),
                                         self._overlap_limit, self.warned_lost_centre, self._guard_buf)
        else:  # semi-implicit Euler: forces at the current state were computed last step
            kick_drift(len(g), g.pos, g.angle, g.vel, g.spin, g.force, g.torque, *self._kick, dt)
            self.step_count += 1
            self.t = self.step_count * dt
            self.timers["integrate"] += time.perf_counter() - t0
            self._after_move()
            self.compute_forces(dt)
            t1 = time.perf_counter()
        t2 = time.perf_counter()
        self.timers["integrate"] += t2 - t1
        self._guard()  # on the final state of the step (after the VV correction)
        self.timers["guard"] += time.perf_counter() - t2
        for r in self.recorders:
            r.after_step(self)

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

    def _guard(self):
        """Collective check each step: the same verdict, and the same message, on all ranks.
        The step's last pass over the grains fills the guard's buffer and says whether
        anything needs a closer look (physics/guard.py); on more than one rank one collective
        reduces it. The message is only formatted when there is something to say."""
        g, stats, checked, buf = self.grains, self._stats_local, self._checked, self._guard_buf
        if checked is None:  # not taken by the velocity Verlet correction (semi-implicit Euler, a start)
            checked = guard_pass(len(g), g.pos, g.vel, g.spin, g.force, g.torque, self._kick[0], g.pos_ref,
                                 self.dt, stats, float(self.stop_signal), self._overlap_limit, self.warned_lost_centre,
                                 buf)
        self._checked = None
        alarm, moved = checked
        if self.strips.size > 1:
            buf = self.strips.guard_reduction(buf, STATS_SIZE)
            flags = buf[STATS_SIZE:]
            alarm, moved = flags[GF_ALARM], flags[GF_MOVED]
            stats = buf[:STATS_SIZE]
            stats[ST_MAX_OVERLAP], stats[ST_MAX_POINTS] = flags[GF_OVERLAP], flags[GF_MAX_POINTS]
        self.stats = stats
        self._moved_next = math.sqrt(moved)  # for the next step's rebuild test
        if alarm:
            self._alarm(buf[STATS_SIZE:])

    def _alarm(self, flags):
        """What the guard stops on (or warns of), from the reduced flags: the same on every rank."""
        stats, limit = self._stats_local, self._overlap_limit
        self.stop_requested = bool(flags[GF_STOP])
        where = f"step {self.step_count} (t = {self.t:.6g} s)"
        if flags[GF_NONFINITE]:
            bad = self._first_bad_gid()
            raise SimulationError(f"{where}: non-finite position, velocity or force on grain {bad}; "
                                  "lower dt (time.steps_per_collision) or check the contact parameters")
        if flags[GF_OVERLAP] > limit:
            mine = stats[ST_MAX_OVERLAP] == flags[GF_OVERLAP]
            gid, rank = self.strips.locate(stats[ST_MAX_OVERLAP_GID] if mine else math.inf)
            raise SimulationError(f"{where}: grain {int(gid)} (rank {rank}) overlaps by {flags[GF_OVERLAP]:.3g} of its "
                                  f"radius, beyond "
                                  f"guards.max_overlap_fraction = {limit} (small-deformation limit); "
                                  "stiffen contact.k_n or lower the impact speed")
        if flags[GF_OVERFLOW]:
            raise SimulationError(f"{where}: a grain has more tangential springs than "
                                  f"contact.history_slots = {self.slots}; raise it")
        if flags[GF_LOST_CENTRE] and not self.warned_lost_centre:
            self.warned_lost_centre = True
            self.log(f"warning: {where}: {int(self.stats[ST_LOST_CENTRE])} grain pairs overlap by more than "
                     "the candidate radius ds, so their contact centre has no partner points and the pair "
                     "force drops (SPEC 3.9); consider dcdem.candidate_radius = 'ds_plus_overlap'")

    def kinetic_energy(self) -> float:
        """Collective: the kinetic energy of all grains now, summed exactly (the same bits on
        any number of ranks)."""
        g, energy = self.grains, accumulator()
        add_kinetic(len(g), g.vel, g.spin, g.mass, g.inertia, energy)
        out = np.zeros(ENERGY_TERMS)
        read_back(self.strips.exact_sum(energy), out)
        return float(out[EN_KINETIC])

    def _first_bad_gid(self):
        g = self.grains
        # a bad state first (its neighbours' forces follow from it), then a bad force
        for fields in (np.c_[g.pos, g.vel, g.angle, g.spin], np.c_[g.force, g.torque]):
            bad = ~np.isfinite(fields).all(axis=1)
            gid, rank = self.strips.locate(float(g.gid[bad].min()) if bad.any() else math.inf)
            if math.isfinite(gid):
                return f"{int(gid)} (rank {rank})"
        return "(not found)"

    def request_stop(self):
        """Ask for a clean stop (safe in a signal handler): the guard of the next step tells
        every rank, which then finish the step and their recorders (final snapshot, checkpoint)."""
        self.stop_signal = True

    def restore(self, checkpoint):
        """Continue from a checkpoint (io.checkpoint): this strip's grains with the forces and
        tangential springs saved, and the step count. Forces are not recomputed, so the next
        step is bit for bit the one the uninterrupted run takes. Rigid surface points are
        rebuilt from position and angle; wall_force reads zero until the next step."""
        # owners, halo and lists as the uninterrupted run had them since its last build: chosen
        # by the positions at that build, with nothing folded or migrated since
        y = checkpoint.grains["pos_ref"][:, 1]
        mine = np.flatnonzero(self.strips.owner(y) == self.strips.rank)
        self.grains = checkpoint.rows_for(mine, self.n_points, self.slots)
        self.step_count = checkpoint.step
        self.t = self.step_count * self.dt
        self.wall_force[:] = 0.0
        self.contact_points = np.zeros(len(self.grains), np.int64)
        self._balanced_at = self.step_count
        self._moved_next = None
        self._sort()
        self._build(checkpoint.build_step)
        self._refresh()

    # ---- running
    def log(self, text):
        if self.strips.rank == 0:
            print(text, flush=True)

    def run(self, n_steps: int | None = None, progress: bool | None = None):
        n_steps = self.n_steps - self.step_count if n_steps is None else n_steps
        show = (self.scene["output.progress"] if progress is None else progress) and self.strips.rank == 0
        bar = None
        if show and n_steps > 0:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, unit="step", mininterval=1.0, dynamic_ncols=True,
                       desc=f"{self.scene['scene.name']} ({self.strips.size} rank{'s' * (self.strips.size > 1)})")
        try:
            for k in range(n_steps):
                self.step()
                if self.stop_requested:  # the same step on every rank: recorders finish collectively
                    break
                if bar is not None and (k % 50 == 49 or k == n_steps - 1):
                    bar.update(k + 1 - bar.n)
                    bar.set_postfix_str(f"t={self.t:.4g}s contacts={int(self.stats[ST_CONTACTS])} "
                                        f"energy balance {self.ledger.rows[-1][-1]:+.1e}", refresh=False)
        finally:
            if bar is not None:
                bar.close()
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
        p = g.mass[:, None] * g.vel
        lz = np.sum(g.pos[:, 0] * p[:, 1] - g.pos[:, 1] * p[:, 0] + g.inertia * g.spin)
        return self.strips.sum([p[:, 0].sum(), p[:, 1].sum(), lz])

