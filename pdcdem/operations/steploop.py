"""The compiled step loop's Python side: how many steps it may take now, and the state it
hands back (physics/steploop.py runs them).

On one rank a step is ~5 us of kernel work at 357 grains but ~30 us through the step path,
the rest Python and numba dispatch between the operations. The loop runs the steps between
the ones that need Python: a list build (the loop returns after the drift; the schedule builds
the lists as in the step path, and the loop goes on from the forces), a recorder's step (each
recorder names it, Recorder.loop_due), the end of the run() call or of a progress interval,
and a guard's alarm (the loop stops after that step; its recorders then run here). Those steps
go through Simulation.step as before, so every result is the step path's, bit for bit.

Which scenes use it: one rank, DEM or DCDEM, open, walled (fixed or pressure-controlled top
wall, flat or rough walls) or Lees-Edwards (fixed height or under the barostat), either
integrator, with any recorders. The walls' and the barostat's per-step updates are kernels on
state arrays (physics/wall_motion.py, physics/barostat.py) that operations/walls.py and
operations/barostat.py call on the step path, so both paths run one implementation on one
state; after a call the Python side has only to remake what is not an array (the barostat's
Box, the strips' y_top). The step path remains for several ranks (the halo exchange, the
guard's reduction and the walls' and the barostat's exact sums are reductions every step), a
test fault (it acts in Python between the drift and the forces), and every step of a recorder
due every step other than the energy ledger and the impact trace, whose per-step parts the
loop takes itself (`why_not` says which, per scene).
"""
from __future__ import annotations

import time

import numpy as np

from ..forces import _NO_LOG, _NO_POINTS, LOG_SPARE
from ..physics import steploop as kernels
from ..parallel.rows import STATE_WIDTH
from ..physics import barostat as bk
from ..physics.bundles import LOG_WIDTH, STATS_SIZE
from ..physics.ledger import ENERGY_TERMS
from ..physics.wall_motion import CONST_SIZE, STATE_SIZE
from .barostat import Barostat
from .neighbours import SORT_EVERY
from .walls import Boundary

# steps per call at most, and about the wall time per call at most: between calls Python
# sees a stop signal (SIGTERM) and draws the progress bar
CHUNK = 4096
CALL_SECONDS = 0.2
_NO_TRACE = np.zeros((0, 0, kernels.TRACE_WIDTH))
_NO_ROWS = np.zeros(0, np.int64)


class StepLoop:
    """The compiled loop of a Simulation. `why_not`: why its scene takes the step path at every
    step (None if the loop can run). budget(limit) is how many steps the loop may take now
    (0: the next step takes the step path), run(m) takes them and returns how many it took."""

    def __init__(self, sim):
        self.sim = sim
        self.why_not = self._why_not(sim)
        walls = sim.forces.walls
        # only the scene's own entry point is imported (and compiled), as forces.py does
        if sim.dcdem:
            from ..physics import steploop_dcdem
            self.kernel = steploop_dcdem.dcdem_walls_steps if walls else steploop_dcdem.dcdem_steps
        elif walls:
            from ..physics.steploop_walls import dem_walls_steps
            self.kernel = dem_walls_steps
        else:
            self.kernel = kernels.dem_steps
        self.seconds_per_step = 0.0  # of the last call, to keep a call near CALL_SECONDS
        self.steps = 0  # steps the loop has taken (the others went through Simulation.step)
        self.builds = 0  # list builds the loop made itself
        self._fixed_for = self._fixed_bundles = None

    @staticmethod
    def _why_not(sim) -> str | None:
        if sim.strips.size > 1:
            return "several ranks: the halo exchange and the guard's reduction are every step"
        if sim.fault is not None:
            return "a test fault: it acts between the drift and the forces"
        return None

    def budget(self, limit: int) -> int:
        """Steps the loop may take from now, at most `limit`: up to the step before the first
        one a recorder needs in Python (or the list build the loop finds itself)."""
        sim = self.sim
        nb = sim.neighbours
        if (self.why_not or limit <= 0 or nb.predicted_move is None or nb.skin == 0.0 or sim.strips.edges_moved
                or not len(sim.grains) or sim.ledger not in sim.recorders):
            return 0
        due = min(r.loop_due(sim) for r in sim.recorders)
        m = min(limit, due - 1 - sim.step_count, CHUNK)
        if self.seconds_per_step > 0.0:
            m = min(m, max(1, int(CALL_SECONDS / self.seconds_per_step)))
        return max(m, 0)

    def _fixed(self, sim):
        """The bundles fixed from one list build to the next (every build assembles new
        arrays): the owned grains' state and kicks, the halo rows a rank refreshes from itself
        (strips.refresh_halo), and DCDEM's surface."""
        if self._fixed_for is sim.asm:
            return self._fixed_bundles
        g, plan, asm, f = sim.grains, sim.plan, sim.asm, sim.forces
        h_m, h_j = sim.integrator.kick
        motion = (len(g), g.pos, g.vel, g.angle, g.spin, g.pos_ref, g.mass, g.inertia, g.gid, g.radius, h_m, h_j)
        sent = {d: (sel, wrap, buf) for d, dest, seam, sel, wrap, buf in plan.sends}
        # one rank: each link's copies come from this strip itself, the receive of direction d
        # unpacking what the send of direction d packed (strips._refresh_strips)
        links = {d: (*sent[d], row) for d, source, row, _ in plan.recvs}
        none = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, STATE_WIDTH)), 0)
        images = (asm.pos, asm.vel, asm.angle, asm.spin, *links.get(-1, none), *links.get(1, none),
                  plan.image_src, plan.image_shift, len(asm) - len(plan.image_src))
        # the walls' and the barostat's bundles (their types the same with or without them: one
        # compiled loop per force kernel)
        b = sim.boundary
        wall = (False, False, False, np.zeros(STATE_SIZE), np.zeros(CONST_SIZE), sim.walls, _NO_ROWS, _NO_ROWS,
                _NO_ROWS, np.zeros((0, 2)))
        baro = (False, np.zeros(bk.STATE_SIZE), np.zeros(bk.CONST_SIZE), np.zeros(1))
        if isinstance(b, Boundary):  # the rows of the wall grains, fixed between builds, as Boundary finds them
            wall = (True, b.pressure, b.rough, b.motion, b.const, sim.walls, *b.rough_rows(g), b.top_rows(g), b.force)
        elif isinstance(b, Barostat):  # the box of this build
            built = plan.box
            b.const[bk.BUILT_LENGTH_Y] = built.length_y
            baro = (True, b.motion, b.const, np.array([built.le_unwrapped(sim.neighbours.t_build)]))
        wall = (wall, baro)
        surface = None
        if sim.dcdem:  # its `placed` flags are cleared by the loop at each step
            table_c, table_s = f.point_table
            surface = (asm.points, table_c, table_s, np.zeros(len(asm), np.uint8), f.weight_exponent, f.measure,
                       f.candidate)
        self._fixed_for, self._fixed_bundles = asm, (motion, images, wall, surface)
        return self._fixed_bundles

    def _build(self, sim, m: int) -> tuple:
        """The loop's own list builds (physics/steploop.py Build): on one rank alone (no strip
        links, no Lees-Edwards ring), DEM or DCDEM (its surface points new and unset, as
        Assembled's). The builds of up to m steps, until the one that sorts."""
        nb, strips, b = sim.neighbours, sim.strips, sim.boundary
        active = strips.alone
        free_only = isinstance(b, Boundary) and b.rough
        return (active, bool(strips.box.periodic_x), float(strips.box.length_x), float(strips.image_reach),
                float(sim.margin + nb.skin), float(sim.reach + nb.skin), float(nb.skin), free_only,
                int(nb.sorted_at + SORT_EVERY), np.empty(m if active else 0, np.int64), np.zeros(1, np.int64))

    def run(self, m: int) -> int:
        """Collective on one rank: up to m steps in the compiled loop, with the list builds
        they need; returns the steps taken. The state, the spring lists, the guard's verdict
        and the recorders' books are left as the step path leaves them."""
        sim = self.sim
        t0 = time.perf_counter()
        total, resume, building = 0, False, 0.0
        while True:
            done, alarm, drifted = self._call(m - total, resume)
            total += done
            if not drifted:
                break
            # the next step is drifted and needs its list build: as the step path's after_move
            # (the same rebuild test, then the build and the halo refresh), then its forces
            sim.step_count += 1
            sim.t = sim.step_count * sim.dt
            t1 = time.perf_counter()
            sim.neighbours.after_move()  # (in the timers' "neighbours" and "halo")
            building += time.perf_counter() - t1
            resume = True
        took = time.perf_counter() - t0
        sim.timers["loop"] += took - building
        if total:
            self.steps += total
            self.seconds_per_step = took / total
        if alarm:  # what Guard.check does after the step's pass, then the step's recorders
            sim.guard.alarm(sim.guard.buf[STATS_SIZE:])
            sim.record_step()
        return total

    def _call(self, m: int, resume: bool):
        """One call of the kernel: up to m steps from the current one (resume: the current
        step is drifted and built, the kernel starts at its forces). Returns (steps done,
        alarm, whether the step after them is drifted and waits for its list build)."""
        sim = self.sim
        g, f, nb, guard, ledger = sim.grains, sim.forces, sim.neighbours, sim.guard, sim.ledger
        n = len(g)
        f._pack(sim)
        if len(sim.contact_points) != n:
            sim.contact_points = np.zeros(n, np.int64)
        verlet = sim.integrator.verlet
        # the buffers the loop swaps each step, as the step path does: force pairs (velocity
        # Verlet keeps the old forces for the correction) and the spring lists
        forces = ((g.force, g.torque), sim._spare_forces(n)) if verlet else ((g.force, g.torque),) * 2
        hists = ((g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w), f._fresh_history(n))
        points = _NO_POINTS
        if sim.dcdem and any(getattr(r, "wants_point_forces", False) for r in sim.recorders):
            points = (np.zeros((n, sim.n_points, 2)), np.zeros((n, sim.n_points)))
        log = _NO_LOG
        baro = sim.boundary if isinstance(sim.boundary, Barostat) else None
        if baro is not None:  # the barostat reads the contact log of every step (forces.py's buffers)
            log = (np.empty((n * sim.slots + LOG_SPARE, LOG_WIDTH)), np.zeros(1, np.int64))
            baro.motion[bk.SHIFT_AT], baro.motion[bk.T_AT] = sim.box.shift_at, sim.box.t_at
        out = (sim.contact_points, *points, sim.wall_force, sim.wall_sum, f._stats, f._energy, *log)
        # the Lees-Edwards link's box: the one of the last build (under a barostat the box changes
        # at every drift; the loop follows it in the barostat's state)
        box, ring = (sim.box if baro is None else sim.plan.box), bool(sim.strips.ring)
        gravity = f.gravity or (0.0, 0.0)
        step0 = sim.step_count - 1 if resume else sim.step_count
        plan = (float(sim.dt), int(step0), bool(resume), bool(verlet), float(nb.skin), ring, float(box.le_velocity),
                float(nb.t_build), float(box.le_shift(nb.t_build)) if ring else 0.0, float(box.length_y),
                f.gravity is not None, float(gravity[0]), float(gravity[1]), float(sim.stop_signal),
                float(guard.overlap_limit), bool(guard.warned_lost_centre), float(box.shear_rate), float(sim.reach),
                float(nb.x_margin))
        motion, images, wall, surface = self._fixed(sim)
        next_row = np.array([ledger.next_row], np.int64)
        stride, first = int(ledger.stride), int(ledger.planned_last)
        # room for the ledger's rows of these steps: its trigger is Periodic(stride) | FromStep(first)
        rows = min(m, m // stride + 1 + max(0, step0 + m - first + 1))
        books = (ledger.run, bool(ledger.seam), next_row, stride, first, np.empty(rows, np.int64),
                 np.empty((rows, ENERGY_TERMS)), np.empty((rows, ENERGY_TERMS)), sim.strips.seam_energy)
        tracers = [r for r in sim.recorders if getattr(r, "loop_trace", False)]
        trace = np.empty((m, n, kernels.TRACE_WIDTH)) if tracers else _NO_TRACE
        moved = 0.0 if resume else float(nb.predicted_move)  # (resume: the step's test is taken)
        build = self._build(sim, m)
        common = (m, moved, plan, motion, images, wall, forces, hists, out, guard.buf, books, trace, build, f._rows)
        if sim.dcdem:
            done, moved, alarm, taken, drifted, built, made = self.kernel(*common, surface, f._lists, *f._walls,
                                                                          f._law_t)
        else:
            done, moved, alarm, taken, drifted, built, made = self.kernel(*common, f._lists, *f._walls, f._law_t)
        if built:  # the lists, halo and packs of the loop's last own build
            nb.adopt(made, build[-2][:built], int(build[-1][0]))
            self.builds += built

        # hand the state back as the step path leaves it after step `s`
        s = sim.step_count = step0 + done
        sim.t = s * sim.dt
        if done % 2:  # the buffers swapped roles at every step
            forces, hists = forces[::-1], hists[::-1]
        g.force, g.torque = forces[0]
        if verlet:
            sim._forces_spare = forces[1]
        g.set_history(hists[0])
        f._spare_history = hists[1]
        if done and sim.dcdem:
            sim.point_force, sim.point_alpha = points
        sim._stats_local, sim.energy_terms, sim.stats, sim._checked = f._stats, f._energy, f._stats, None
        nb.predicted_move = moved
        if baro is not None:  # (its state the loop moved in place)
            baro.follow_box()
            if done:  # the last step's contact log, as forces.py keeps it (ContactForces.contact_log)
                f.log, f.log_count, f.log_step = log[0], int(log[1][0]), s
            if alarm == kernels.LOG_OVERFLOW:  # Barostat._measure's refusal, at the same step
                raise RuntimeError(f"step {s}: the contact log overflowed (more contacts than spring slots: "
                                   "raise contact.history_slots)")
        elif sim.boundary is not None and sim.boundary.pressure:
            sim.strips.y_top = sim.boundary.y
        books = kernels.Books(*books)
        ledger.take_rows(books.row_step[:taken], books.row_now[:taken], books.row_run[:taken], sim.dt)
        ledger.next_row = int(next_row[0])
        booked = s - 1 if alarm else s  # the alarm's step is booked after the guard's verdict
        for r in [ledger, *tracers]:
            if r.last_step is None or booked > r.last_step:
                r.last_step, r.next_step = booked, booked + 1
        for r in tracers:
            r.take_trace(sim, np.arange(step0 + 1, booked + 1), trace[:booked - step0])
        return done, alarm, drifted
