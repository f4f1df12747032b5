"""The named bundles of arrays the force kernels read and write.

Python builds the bundles that live for a list build by keyword (a field is named where it is
filled, so two same-typed arrays cannot be swapped silently), the per-step ones (History,
Sums) in field order, which pdcdem/forces.py asserts; it passes them to the kernel entry
points as plain tuples (numba's dispatcher types a plain tuple in C, a namedtuple in Python:
~2x the call cost), and the entry points give the fields their names again with
`Bundle(*t)`, which costs nothing in compiled code. The contact law goes as one float array
(contact/law.py law_array, law_of). A new field is added here and where forces.py packs it.
"""
from collections import namedtuple

from numba import njit

from .ledger import EN_WALL_POWER, EN_WALL_POWER_TOP, exact_add

# Owned grains first (rows < n_own), then the halo copies: the rows the kernels read.
# vel_jump: the x velocity a row's copy carries beyond its grain's (the Lees-Edwards jump
# +-gamma_dot L_y for copies through the seam, else 0), for the work done at the seam.
Rows = namedtuple("Rows", "n_own pos vel angle spin radius mass gid vel_jump")
# DCDEM surface points: the rigid point table (cos, sin), the points placed this step and
# their flags, and the method's choices (weight exponent q, overlap measure, candidate radius)
Surface = namedtuple("Surface", "points table_c table_s placed weight_exponent measure candidate")
# Neighbour lists read flat: the owned grain and the listed row of each entry, a buffer for
# the entries that may touch (as long as the lists), the DEM kernel's map from each entry to
# its spring's slot of the last step (neighbours.spring_slots; empty for DCDEM), its count
# per owned grain of the springs it continued this step (scratch), and its C_n of each entry's
# pair (NaN until the pair first touches; empty for DCDEM)
Lists = namedtuple("Lists", "owner index touching slot kept damping")
# Flat walls (n_walls, 4): (y_w, inward normal +1/-1, x velocity, y velocity); `near` the
# owned grains that can reach a wall before the next list build
Walls = namedtuple("Walls", "lines near")
# Tangential-spring lists (history.py): per grain a count and slots of (partner, point, xi,
# weight: the spring's share of its contact's energy in the ledger)
History = namedtuple("History", "count partner point xi weight")
# What the kernels write: force and torque per owned grain, surface points in contact per
# grain, per-point forces and weights (impact diagnostics; empty when not recorded), the
# reaction on each wall (and the same exactly, rows 2k and 2k+1 of the exact accumulator
# wall_sum: x and y of wall k), the step's statistics (ST_*) and its energy-ledger accumulator, and
# the contact log (stress and contact output; empty when not recorded: see log_contact)
Sums = namedtuple("Sums", "force torque contact_points point_force point_alpha wall_force wall_sum stats energy "
                  "contact_log contact_count")

# The contact log: one row per contact seen from its owned grain A (DEM), or per surface
# point of A in contact (DCDEM), the force on A from that row being
# w (-F_n n + F_t t), t = (-n_y, n_x), acting at A's centre + (r_x, r_y):
#   grain   A's global id
#   partner B's global id, or -1 - k for wall k
#   rx, ry  from A's centre to the point where the force acts [m]
#   nx, ny  A's outward normal there (DEM: the line of centres; DCDEM: point i's chord normal)
#   fn, ft  normal and tangential force of the contact or point [N]
#   weight  the row's share of its contact (DEM 1; DCDEM alpha_i / sum_i alpha_i)
#   sliding 1 where the Coulomb limit holds the tangential force, else 0
#   point   the surface point index i (DEM -1)
LOG_COLUMNS = ("grain", "partner", "rx", "ry", "nx", "ny", "fn", "ft", "weight", "sliding", "point")
LOG_WIDTH = len(LOG_COLUMNS)

STATS_SIZE = 7
# stats slots shared by all contact kernels (the driver reduces them over ranks); the energy
# ledger's terms go to their own exact accumulator (ledger.py)
ST_MAX_OVERLAP, ST_MAX_OVERLAP_GID, ST_CONTACTS, ST_POINTS, ST_LOST_CENTRE, ST_OVERFLOW, \
    ST_MAX_POINTS = range(STATS_SIZE)


@njit(inline="always")
def begin_step(new, sums):
    """Empty the step's outputs in place (the entry kernels start with it, instead of a numpy
    call or an allocation each from Python): the new spring lists' counts (the slots beyond a
    count are never read), the forces, torques, contact counts, wall reactions, statistics and
    energy terms."""
    new.count[:] = 0
    sums.force[:] = 0.0
    sums.torque[:] = 0.0
    sums.contact_points[:] = 0
    sums.wall_force[:] = 0.0
    sums.wall_sum[:] = 0
    sums.stats[:] = 0.0
    sums.energy[:] = 0


@njit(inline="always")
def note_overlap(stats, overlap, r_min, g):
    frac = overlap / r_min
    # ties (the two grains of a pair) go to the lower global id: the same grain named
    # whatever the order of the rows
    if frac > stats[ST_MAX_OVERLAP] or (frac == stats[ST_MAX_OVERLAP] and g < stats[ST_MAX_OVERLAP_GID]):
        stats[ST_MAX_OVERLAP] = frac
        stats[ST_MAX_OVERLAP_GID] = g


@njit(inline="always")
def note_seam_work(energy, vel_jump, b, fx):
    """Energy ledger: the power of the Lees-Edwards boundary through a pair whose partner row
    b is a seam copy, F_x times the jump of b's copy; half from each side of the pair (A with
    B's copy one cell up, B with A's one cell down: the same product). Into the top or bottom
    boundary's row by the side of the seam, so each row is booked by the one strip there."""
    jump = vel_jump[b]
    if jump != 0.0:
        exact_add(energy, EN_WALL_POWER_TOP if jump > 0.0 else EN_WALL_POWER, 0.5 * fx * jump)


@njit(inline="always")
def point_velocity(vel, spin, a, rx, ry):
    """Velocity of grain a's material at (rx, ry) from its centre: v_a + omega_a x r."""
    return vel[a, 0] - spin[a] * ry, vel[a, 1] + spin[a] * rx


@njit(inline="always")
def log_contact(log, count, ga, partner, rx, ry, nx, ny, fn, ft, w, slides, point):
    """Append one row to the contact log (the caller tests that the log is not empty: a
    step that records nothing pays one predictable branch per contact). Rows beyond the
    log's length are counted, not written (the caller of the kernel refuses the sample)."""
    k = count[0]
    if k < log.shape[0]:
        log[k, 0] = ga
        log[k, 1] = partner
        log[k, 2] = rx
        log[k, 3] = ry
        log[k, 4] = nx
        log[k, 5] = ny
        log[k, 6] = fn
        log[k, 7] = ft
        log[k, 8] = w
        log[k, 9] = 1.0 if slides else 0.0
        log[k, 10] = point
    count[0] = k + 1


@njit(inline="always")
def log_normalise(log, count, first, total):
    """Divide the weights of rows first.. (one DCDEM contact's points) by their sum."""
    for k in range(first, min(count[0], log.shape[0])):
        log[k, 8] /= total
