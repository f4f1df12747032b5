"""The compiled step loop: many time steps of one rank in one call, with the same operations,
in the same order, as the step-by-step path (operations/integrator.py, neighbours.py,
guard.py and the energy ledger's fold), so the same bits.

One step here is: the kick and drift, the pressure-controlled top wall's drift or the
barostat's rescale of the cell, the rebuild test (from the displacement the last guard
predicted for this drift, exactly, and the top wall's move since the build; in a Lees-Edwards
cell the schedule's test in sheared coordinates on the drifted positions, with the barostat's
margins), the halo refresh of a rank that is its own neighbour (the Lees-Edwards images
through the seam, in the barostat's current box, and the periodic x images), the scene's
force kernels (DEM: forces.py's bundles' arrays into dem.pair_forces and walls.wall_forces,
which its entry points call; DCDEM: the arrays into dcdem.dcdem_pair_forces, and the bundles
into walls.dcdem_wall_forces, as dcdem.dcdem_forces_walls), the body force, the
walls' own update (Boundary.after_forces on one rank: the rough walls' sums, the walls' total
force, the top wall's kick; physics/wall_motion.py) or the barostat's (its stress from the
step's contact log, the rescale's work, the height's rate; physics/barostat.py), the
correcting kick with the guard's sums (or the guard's own pass after semi-implicit Euler),
then the ledger's fold of the step's terms, its row sums at the steps its trigger names, and the impact
trace. At a step that needs a list build the loop returns after the drift; Python builds
the lists (neighbours.py, as the step path does) and calls the loop again to go on from that
step's forces (`resume`). It stops after a step whose guard raises an alarm (before that
step's fold: Python then decides, as after any step). On one rank alone (no Lees-Edwards
ring) a scene's build is the loop's own (`Build`; DCDEM's with its new surface, whose points
the kernels place): NeighbourSchedule.rebuild's operations without the ones it leaves to
Python (the spatial sort, every SORT_EVERY steps: the loop then returns as above; the balance
and the migration do nothing on one rank), and the arrays of the last build are handed back
(`made`). At 357 grains the round trip through Python at each of
them cost more than the steps between two builds' forces (~7 us a step). What only Python
does (recorders' writes, sorts, reports) is left to the steps the caller
(operations/steploop.py) does not give the loop.

The loop's own bundles below are passed as plain tuples and named again inside, as the
kernels' (bundles.py).
"""
import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..contact.law import law_of
from .bundles import History, Lists, Rows, Sums
from .dem import pair_forces
from .guard import guard_pass
from .integrate import kick_correct, kick_drift, predict
from .ledger import EN_SEAM_FOLD, EN_SEAM_FOLD_TOP, body_force, fold, kinetic_energy, read_back
from .neighbours import build_alone, sheared_displacement, spring_slots, wrap_x_count
from .barostat import LENGTH_Y, MARGIN, SHEAR_RATE, SHIFT_AT, T_AT, barostat_drift, barostat_kick, stress_of_log
from .wall_motion import MOVED, TOP, Y, Y_BUILD, rough_sums, top_wall_drift, top_wall_kick, wall_totals
from ..parallel.rows import copy_images, pack_state, unpack_state

# scalars of the loop: dt, the step before the first (resume: whose drift and list build are
# done, the loop starting at its forces), the integrator, the rebuild test
# (skin, Lees-Edwards ring, jump velocity gamma_dot L_y, time of the last build), the seam
# images (dX at the build, L_y), the body force, the guard's inputs (this rank's stop
# request, guards.max_overlap_fraction, the lost-centre warning given), and the rebuild test
# in sheared coordinates (gamma_dot, the reach, the periodic x images' margin beyond it)
Plan = namedtuple("Plan", "dt step0 resume verlet skin ring le_velocity t_build shift_build length_y gravity g_x "
                  "g_y stop limit warned shear_rate reach x_margin")
# the owned grains' state the integrator moves, and the kicks' h/m and h/J (kick_factors)
Motion = namedtuple("Motion", "n_own pos vel angle spin pos_ref mass inertia gid radius h_m h_j")
# the halo rows of one rank (assembled arrays): the two Lees-Edwards links (the owned rows
# sent, their x wrap, the state buffer, the first row written) and the periodic x images
# (source rows, shift, first row written)
Images = namedtuple("Images", "pos vel angle spin down_sel down_wrap down_buf down_row up_sel up_wrap up_buf up_row "
                    "image_src image_shift image_row")
# what the kernels write besides force and torque: Sums' fields from contact_points on
Outputs = namedtuple("Outputs", "contact_points point_force point_alpha wall_force wall_sum stats energy "
                     "contact_log contact_count")
# the ledger: running sums, Lees-Edwards rows, its rows trigger (next row step, Periodic
# stride, FromStep first) and the rows taken: their step, and the step's terms with the
# kinetic energy and the running sums, read back
# (seam_energy: the Lees-Edwards folds of a list build, booked at the resumed step)
Books = namedtuple("Books", "run seam next_row stride first_every row_step row_now row_run seam_energy")
# the walls' own operation (operations/walls.py; physics/wall_motion.py): whether the scene has
# it, a pressure-controlled top wall, rough walls; the top wall's state and constants, the
# wall lines, the rows of the wall grains and the wall of each, the rows of the top wall's
# grains, and the walls' total force read back (Boundary.force)
Wall = namedtuple("Wall", "active pressure rough state const lines rough_rows rough_wall top_rows force")
# a Lees-Edwards barostat (operations/barostat.py; physics/barostat.py): whether the scene has
# one, its state and constants, and the unwrapped shift of the last build's box at its build,
# [built.le_unwrapped(t_build)]
Baro = namedtuple("Baro", "active state const built_unwrapped")
# the list builds the loop makes itself (NeighbourSchedule.rebuild and build on one rank alone,
# strips.build_alone): whether it may (else it returns for Python's), the x fold (periodic x,
# L_x), build_alone's image reach, margin and cell size, the skin and whether the wall lists
# keep only free grains (Boundary.is_free: rough walls), the first step whose build sorts (it
# returns for it), and what Python books: the steps of the builds and the x folds counted
Build = namedtuple("Build", "active periodic length_x image_reach margin cell_min skin free_only sort_at steps folds")

# columns of the impact trace per step and grain, ImpactRecorder's: gid, pos, vel, spin,
# force, torque, surface points in contact, radius, mass
TRACE_WIDTH = 12
# the loop's alarm when the barostat's contact log overflowed (the guard's alarms are 1)
LOG_OVERFLOW = 2


# Reference counts: numba counts a reference (an atomic increment and decrement; at 357 grains
# ~600 of each a step before this was written so, a quarter of the time) to each array a
# variable holds whenever the variable is set, an inlined helper's argument included, and to
# each array a compiled call is given (also in a bundle), unless the two fall in one block of
# straight code, where they cancel. So the loop takes each array out of its bundle where it
# uses it, the helpers it runs every step are either written out in it or straight code, and
# the kernels take arrays; a bundle goes whole only into the branches a scene rarely takes.

@njit(inline="always")
def sheared_due(plan, motion, baro, s):
    """NeighbourSchedule._sheared_due at t = s dt, with its operations in its order, in the box
    of the last build (plan's L_y and jump velocity). Its `extra` is 0 in a box of fixed height
    (dX grows by exactly the flow's gamma_dot L_y dt_b, strips.seam_growth's same product; +0.0
    changes no bit); under a barostat, the rescale's margin and dX's growth beyond the flow's."""
    m = motion
    t = s * plan.dt
    dt_b = t - plan.t_build
    strain = abs(plan.shear_rate * dt_b)
    d = sheared_displacement(m.pos, m.pos_ref, m.n_own, plan.shear_rate * dt_b, 0.5 * plan.length_y)
    extra = 0.0
    if baro.active:
        extra = baro.state[MARGIN]
        extra += abs(seam_growth(baro, t) - plan.le_velocity * dt_b)
    near = 2.0 * d + strain * (plan.reach + plan.skin + 2.0 * d) + extra
    stream = d + strain * (0.5 * plan.length_y + plan.skin) + extra
    return near > plan.skin or stream > plan.x_margin


@njit(inline="always")
def seam_growth(baro, t):
    """Strips.seam_growth under a barostat (the box is a new one at every drift): the growth of
    the unwrapped shift from the build's box at t_build to the current box at t."""
    st = baro.state
    now = st[SHIFT_AT] + baro.const[SHEAR_RATE] * st[LENGTH_Y] * (t - st[T_AT])
    return now - baro.built_unwrapped[0]


@njit(inline="always")
def seam_copies(images, plan, baro, t):
    """strips.refresh_halo's copies through the Lees-Edwards seam on a rank that is its own
    neighbour, with the same kernels (parallel/rows.py), at dX(t) (its _seam_move: direction -1
    is the image one cell up; under a barostat in the current box). The periodic x images
    follow (copy_images, in the loop)."""
    pos, vel, angle, spin = images.pos, images.vel, images.angle, images.spin
    length_y, le_velocity = plan.length_y, plan.le_velocity
    if baro.active:
        shift = plan.shift_build + seam_growth(baro, t)
        length_y = baro.state[LENGTH_Y]
        le_velocity = baro.const[SHEAR_RATE] * length_y
    else:
        shift = plan.shift_build + plan.le_velocity * (t - plan.t_build)
    for direction, sel, wrap, buf in ((-1, images.down_sel, images.down_wrap, images.down_buf),
                                      (1, images.up_sel, images.up_wrap, images.up_buf)):
        s = -float(direction)
        pack_state(sel, wrap, pos, vel, angle, spin, buf, s * shift, s * length_y, s * le_velocity, True)
    unpack_state(images.down_buf, images.down_row, pos, vel, angle, spin)
    unpack_state(images.up_buf, images.up_row, pos, vel, angle, spin)


@njit(inline="always")
def take_seam(seam_energy, energy):
    """At the resumed step: the kinetic energy the seam gave the grains folded at its build
    (strips.take_seam_energy), into the step's terms after the kernel's."""
    for row in (EN_SEAM_FOLD, EN_SEAM_FOLD_TOP):
        for b in range(energy.shape[1]):
            energy[row, b] += seam_energy[row, b]
            seam_energy[row, b] = 0


@njit(inline="always")
def barostat_after_forces(baro, out, motion):
    """Barostat.after_forces on one rank: its stress from the step's contact log, its kick.
    Returns LOG_OVERFLOW (and does nothing) if the contact log overflowed, else 0."""
    m = motion
    count = out.contact_count[0]
    if count > out.contact_log.shape[0]:
        return LOG_OVERFLOW
    c_before = stress_of_log(baro.state, baro.const, out.contact_log, count, m.n_own, m.pos, m.vel, m.mass)
    barostat_kick(baro.state, baro.const, c_before, out.energy, True)
    return 0


@njit(inline="always")
def take_row(books, energy, motion, s, rows):
    """The ledger's row sums at step s, a step its rows trigger names (EnergyLedger._reduced on
    one rank), and its next such step. Returns the count of rows taken."""
    m = motion
    now = energy.copy()
    kinetic_energy(m.n_own, m.vel, m.spin, m.mass, m.inertia, now)
    read_back(now, books.row_now[rows])
    read_back(books.run.copy(), books.row_run[rows])
    books.row_step[rows] = s
    # Periodic(stride) | FromStep(first_every): the first of their steps after s
    books.next_row[0] = min((s // books.stride + 1) * books.stride, max(s + 1, books.first_every))
    return rows + 1


@njit(inline="always")
def write_trace(trace, k, motion, force, torque, contact_points):
    """The impact trace of the k-th step of the call."""
    m = motion
    for a in range(m.n_own):
        trace[k, a, 0] = m.gid[a]
        trace[k, a, 1] = m.pos[a, 0]
        trace[k, a, 2] = m.pos[a, 1]
        trace[k, a, 3] = m.vel[a, 0]
        trace[k, a, 4] = m.vel[a, 1]
        trace[k, a, 5] = m.spin[a]
        trace[k, a, 6] = force[a, 0]
        trace[k, a, 7] = force[a, 1]
        trace[k, a, 8] = torque[a]
        trace[k, a, 9] = contact_points[a]
        trace[k, a, 10] = m.radius[a]
        trace[k, a, 11] = m.mass[a]


@njit(inline="always")
def build_lists(build, motion, images, s, dcdem):
    """NeighbourSchedule.rebuild at step s on one rank alone, with the step path's operations in
    its order: the x fold (strips.apply_box), pos_ref from the folded positions, then build():
    strips.build_alone's halo, assembled rows and lists, and forces.py's pack of them (DEM: the
    kernel's fresh spring map, kept and damping; dcdem: _pack's empty ones). The owned rows keep
    their order (no sort, no migration), so the kicks' h/m, h/J and the walls' rows stay.
    Returns the new motion, images, force rows and lists, and the arrays Python adopts."""
    m = motion
    n = m.n_own
    if build.periodic:
        build.folds[0] += wrap_x_count(m.pos, build.length_x)
    m.pos_ref[:] = m.pos
    src, shift, gid, pos, vel, angle, spin, radius, mass, start, index, owner = build_alone(
        m.gid, m.pos, m.vel, m.angle, m.spin, m.radius, m.mass, m.pos_ref, build.periodic, build.length_x,
        build.image_reach, build.margin, build.cell_min)
    n_all = len(gid)
    touching = np.empty(len(index), np.int64)
    if dcdem:  # (a constant of each entry point: the branch not taken is compiled away)
        slot, kept, damping = np.zeros(0, np.int32), np.zeros(0, np.int32), np.full(0, np.nan)
    else:
        slot, kept, damping = spring_slots(start, index, gid), np.zeros(n, np.int32), np.full(len(index), np.nan)
    vel_jump = np.zeros(n_all)
    motion = Motion(n, pos[:n], vel[:n], angle[:n], spin[:n], m.pos_ref, mass[:n], m.inertia, gid[:n], radius[:n],
                    m.h_m, m.h_j)
    im = images
    images = Images(pos, vel, angle, spin, im.down_sel, im.down_wrap, im.down_buf, im.down_row, im.up_sel, im.up_wrap,
                    im.up_buf, im.up_row, src, shift, n)
    rows = (n, pos, vel, angle, spin, radius, mass, gid, vel_jump)  # Rows'
    lists = (owner, index, touching, slot, kept, damping)  # Lists'
    made = (src, shift, gid, pos, vel, angle, spin, radius, mass, vel_jump, start, index, owner, touching, slot, kept,
            damping)
    return motion, images, rows, lists, made


@njit(inline="always")
def no_made():
    """`made` before any build of the call: build_lists' arrays and the wall list, empty."""
    i, f, f2 = np.empty(0, np.int64), np.empty(0), np.empty((0, 2))
    return (i, f, i, f2, f2, f, f, f, f, f, i, i, i, i, np.empty(0, np.int32), np.empty(0, np.int32), f, i)


@njit(inline="always")
def dem_build(build, motion, images, args, s):
    """The loop's list build for dem_steps: the new force bundles, and `made` (its wall list empty)."""
    rows, lists, law = args
    motion, images, rows, lists, made = build_lists(build, motion, images, s, False)
    return motion, images, (rows, lists, law), (*made, np.empty(0, np.int64))


# ---- the steps and their entry points. The steps are one function, inlined into each entry
# point with the scene's force call as a compile-time argument (a global kernel passed inside
# compiled code, so numba types it as that one function). Each entry point is cached and
# names only its own kernel: dem_steps here, dem_walls_steps in steploop_walls.py, dcdem_steps
# and dcdem_walls_steps in steploop_dcdem.py (a scene imports and compiles only its own; an
# entry point that took the kernel as a Python argument would not be cached). `args` is the
# force call's own bundles, passed through. Each runs up to n steps and returns (steps done,
# the predicted displacement for the next rebuild test, alarm, rows taken, and whether the step
# after those is drifted and waits for its list build, the count of the loop's own list builds
# and the arrays of the last, `made`).
# forces: ((force, torque), (force, torque)), the two pairs velocity Verlet swaps each step
# (semi-implicit Euler uses the first); hists: two History tuples, swapped each step as
# forces.py swaps the spring lists; buf: the guard's buffer.

@njit(inline="always")
def steps(force_call, build_call, n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build,
          args):
    plan, motion, images, out, books = Plan(*plan), Motion(*motion), Images(*images), Outputs(*out), Books(*books)
    wall, baro, build = Wall(*wall[0]), Baro(*wall[1]), Build(*build)
    builds = 0
    made = no_made()
    # the steps between two builds in one inner loop (run_steps), which sets no variable that
    # holds arrays: a loop's own such variables (the bundles a build remakes) would count
    # references to all their arrays at every step
    k, taken, built = 0, 0, plan.resume  # (resume: the first step's lists were built in Python)
    while True:
        k, moved, alarm, taken, due = run_steps(force_call, k, n, built, moved, plan, motion, images, wall, baro,
                                                forces, hists, out, buf, books, trace, taken, args)
        s = plan.step0 + k + 1
        if not due or not build.active or s >= build.sort_at:
            return k, moved, alarm, taken, due, builds, made
        motion, images, args, made = build_call(build, motion, images, args, s)
        build.steps[builds] = s
        builds += 1
        built = True


@njit(inline="always")
def run_steps(force_call, k0, n, built_first, moved, plan, motion, images, wall, baro, forces, hists, out, buf, books,
              trace, taken, args):
    """Steps k0.. of the call, up to the n-th, as long as no list build is due; built_first:
    step k0 was drifted and its lists built (its forces next). Returns (steps done, the
    predicted displacement, alarm, rows taken, whether the next step is drifted and its build
    due)."""
    done, alarm = k0, 0
    for k in range(k0, n):
        s = plan.step0 + k + 1
        # this step's old and new buffers of the pairs that swap roles every step, taken out
        # where they are used (a variable holding one would count references at every step)
        h_old = k % 2
        f_old = h_old if plan.verlet else 0
        f_new = 1 - f_old if plan.verlet else 0
        built = built_first and k == k0
        if not built:
            # the integrator's first half with the forces of the last step (predict, or
            # semi-implicit Euler's kick and drift), the pressure wall's drift
            # (Boundary.drift) or the barostat's, the rebuild test, then the halo refresh at
            # t = s dt (after the list build if one is due)
            if plan.verlet:
                predict(motion.n_own, motion.pos, motion.angle, motion.vel, motion.spin, forces[f_old][0],
                        forces[f_old][1], motion.h_m, motion.h_j, plan.dt)
            else:
                kick_drift(motion.n_own, motion.pos, motion.angle, motion.vel, motion.spin, forces[f_old][0],
                           forces[f_old][1], motion.h_m, motion.h_j, plan.dt)
            if wall.pressure:
                top_wall_drift(wall.state, wall.const, wall.lines, motion.pos, wall.top_rows)
            if baro.active:
                barostat_drift(baro.state, baro.const, motion.pos, motion.n_own, s * plan.dt)
            if plan.ring:
                due = sheared_due(plan, motion, baro, s)
            else:  # NeighbourSchedule.rebuild_due: the last guard's prediction, the top wall's move
                moved_since = max(moved, wall.state[MOVED]) if wall.active else moved
                seam = 0.0  # (the step path's seam term: 0 without the ring)
                due = 2.0 * moved_since + seam > plan.skin
            if due:
                return done, moved, 0, taken, True
        if not (plan.resume and k == 0):  # (resume: Python made this step's refresh too)
            if plan.ring:
                seam_copies(images, plan, baro, s * plan.dt)
            copy_images(images.image_src, images.image_shift, images.image_row, images.pos, images.vel, images.angle,
                        images.spin)
        # per-point forces are summed into (impact diagnostics): empty them, as forces.py's new
        # buffers are at each step; forces.py gives a new count with each step's log
        if out.point_force.shape[0] > 0:
            out.point_force[:] = 0.0
            out.point_alpha[:] = 0.0
        if out.contact_log.shape[0] > 0:
            out.contact_count[0] = 0
        force_call(args, hists[h_old], hists[1 - h_old], plan.dt, forces[f_new][0], forces[f_new][1], out)
        if plan.resume and k == 0 and plan.ring:
            take_seam(books.seam_energy, out.energy)
        # after the kernel: the body force, the walls' own operation or the barostat's, then
        # the correcting kick with the guard's sums (or the guard's pass); nothing after an
        # overflow of the barostat's contact log
        if plan.gravity:
            body_force(motion.n_own, motion.vel, motion.mass, plan.g_x, plan.g_y, forces[f_new][0], out.energy)
        if wall.active:  # Boundary.after_forces on one rank
            if built:  # the top wall's move is counted from here
                wall.state[Y_BUILD] = wall.state[Y]
                wall.state[MOVED] = 0.0
            if wall.rough:  # the wall grains' forces and power into the walls' sums
                rough_sums(wall.rough_rows, wall.rough_wall, forces[f_new][0], motion.vel, out.wall_sum, out.energy)
            wall_totals(out.wall_sum, wall.force)  # (wall.force: Boundary.force)
            if wall.pressure:  # the top wall's velocity
                top_wall_kick(wall.state, wall.const, wall.force[TOP, 1], wall.lines, motion.vel, wall.top_rows)
        alarm = 0
        if baro.active:
            alarm = barostat_after_forces(baro, out, motion)
        if alarm:
            moved2 = 0.0
        elif plan.verlet:
            alarm, moved2 = kick_correct(motion.n_own, motion.vel, motion.spin, forces[f_new][0], forces[f_new][1],
                                         forces[f_old][0], forces[f_old][1], motion.h_m, motion.h_j, motion.pos,
                                         motion.pos_ref, plan.dt, out.stats, plan.stop, plan.limit, plan.warned, buf)
        else:
            alarm, moved2 = guard_pass(motion.n_own, motion.pos, motion.vel, motion.spin, forces[f_new][0],
                                       forces[f_new][1], motion.h_m, motion.pos_ref, plan.dt, out.stats, plan.stop,
                                       plan.limit, plan.warned, buf)
        moved = math.sqrt(moved2)
        done = k + 1
        if alarm:
            break
        # the recorders' share of the step that runs every step: the ledger's fold, its row
        # sums at the steps its rows trigger names, and the impact trace
        fold(out.energy, books.run, books.seam)
        if s >= books.next_row[0]:
            taken = take_row(books, out.energy, motion, s, taken)
        if trace.shape[0] > 0:
            write_trace(trace, k, motion, forces[f_new][0], forces[f_new][1], out.contact_points)
    return done, moved, alarm, taken, False


@njit(inline="always")
def sums_of(force, torque, out):
    """The Sums bundle of a step (the DCDEM kernels')."""
    return Sums(force, torque, out.contact_points, out.point_force, out.point_alpha, out.wall_force, out.wall_sum,
                out.stats, out.energy, out.contact_log, out.contact_count)


@njit(inline="always")
def pair_call(rows, lists, law, old, new, dt, force, torque, out):
    """dem.dem_pair_forces on the loop's arrays: the kernel is given arrays, not bundles (each
    array of a bundle given to a compiled call costs it a reference counted each way)."""
    pair_forces(rows.n_own, rows.pos, rows.vel, rows.spin, rows.radius, rows.mass, rows.gid, rows.vel_jump,
                lists.owner, lists.index, lists.touching, lists.slot, lists.kept, lists.damping, law, old.count,
                old.partner, old.point, old.xi, old.weight, new.count, new.partner, new.point, new.xi, new.weight, force,
                torque, out.contact_points, out.wall_force, out.wall_sum, out.stats, out.energy, out.contact_log,
                out.contact_count, dt)


@njit(inline="always")
def dem_call(args, old, new, dt, force, torque, out):
    """dem.dem_forces: the loop's force call (straight code: the references of its bundles
    inlined here cancel in one block)."""
    pair_call(Rows(*args[0]), Lists(*args[1]), law_of(args[2]), History(*old), History(*new), dt, force, torque, out)


@njit(cache=True)
def dem_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows, lists, law):
    return steps(dem_call, dem_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace,
                 build, (rows, lists, law))
