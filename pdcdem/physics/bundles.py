"""The named bundles of arrays the force kernels read and write.

Python builds each bundle by keyword (a field is named where it is filled, so two
same-typed arrays cannot be swapped silently) and passes it to the kernel entry points as a
plain tuple (numba's dispatcher types a plain tuple in C, a namedtuple in Python: ~2x the call
cost); the entry points give the fields their names again with `Bundle(*t)`, which costs
nothing in compiled code. A new field is added here and where the bundle is built.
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
# Neighbour lists read flat: the owned grain and the listed row of each entry, and a buffer
# for the entries that may touch (as long as the lists)
Lists = namedtuple("Lists", "owner index touching")
# Flat walls (n_walls, 4): (y_w, inward normal +1/-1, x velocity, y velocity); `near` the
# owned grains that can reach a wall before the next list build
Walls = namedtuple("Walls", "lines near")
# Tangential-spring lists (history.py): per grain a count and slots of (partner, point, xi,
# weight: the spring's share of its contact's energy in the ledger)
History = namedtuple("History", "count partner point xi weight")
# What the kernels write: force and torque per owned grain, surface points in contact per
# grain, per-point forces and weights (impact diagnostics; empty when not recorded), the
# reaction on each wall (and the same exactly, rows 2k and 2k+1 of the exact accumulator
# wall_sum: x and y of wall k), the step's statistics (ST_*) and its energy-ledger accumulator
Sums = namedtuple("Sums", "force torque contact_points point_force point_alpha wall_force wall_sum stats energy")

STATS_SIZE = 7
# stats slots shared by all contact kernels (the driver reduces them over ranks); the energy
# ledger's terms go to their own exact accumulator (ledger.py)
ST_MAX_OVERLAP, ST_MAX_OVERLAP_GID, ST_CONTACTS, ST_POINTS, ST_LOST_CENTRE, ST_OVERFLOW, \
    ST_MAX_POINTS = range(STATS_SIZE)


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
