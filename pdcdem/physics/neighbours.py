"""O(N) neighbour search: a cell list (counting sort) and per-grain neighbour lists.

Each owned grain gets the full list of grains (owned or halo) within reach, sorted by global
id: forces are then summed in an order that does not depend on how grains are spread over
ranks, which makes 1-rank and 2-rank runs bit-identical. The lists are Verlet lists: built
with the reach widened by a skin and kept while no grain has moved half the skin, since a
listed pair that does not touch adds nothing to the force sums.
"""
import math

import numpy as np
from numba import njit

from ..parallel.rows import STATIC_WIDTH, x_images


@njit(cache=True)
def cell_grid(pos, n, cell_min):
    """Grid origin, cell size and shape covering pos[:n]; cells no smaller than cell_min."""
    lo_x, lo_y = pos[0, 0], pos[0, 1]
    hi_x, hi_y = lo_x, lo_y
    for a in range(1, n):
        lo_x = min(lo_x, pos[a, 0]); hi_x = max(hi_x, pos[a, 0])
        lo_y = min(lo_y, pos[a, 1]); hi_y = max(hi_y, pos[a, 1])
    # no more cells than ~4 per grain, so a sparse scene (two grains far apart) stays cheap
    cap = max(1, int(math.sqrt(4.0 * n)) + 1)
    nx = max(1, min(cap, int((hi_x - lo_x) / cell_min)))
    ny = max(1, min(cap, int((hi_y - lo_y) / cell_min)))
    size_x = max(cell_min, (hi_x - lo_x) / nx * (1 + 1e-12))
    size_y = max(cell_min, (hi_y - lo_y) / ny * (1 + 1e-12))
    return lo_x, lo_y, size_x, size_y, nx, ny


@njit(cache=True)
def neighbour_lists(pos, radius, gid, n_own, n_all, margin, cell_min):
    """Neighbours of each owned grain a: all b != a in pos[:n_all] with |x_a-x_b| < R_a+R_b+margin.

    Returns CSR arrays (start[n_own+1], index) with each grain's neighbours sorted by gid.
    """
    lo_x, lo_y, sx, sy, nx, ny = cell_grid(pos, n_all, cell_min)
    cell = np.empty(n_all, np.int64)
    # the cell's column and row kept: recovering them from `cell` by an integer division
    # and a remainder was ~15% of a build at 5.7k grains
    cell_x = np.empty(n_all, np.int64)
    cell_y = np.empty(n_all, np.int64)
    count = np.zeros(nx * ny + 1, np.int64)
    for a in range(n_all):
        cx = min(nx - 1, max(0, int((pos[a, 0] - lo_x) / sx)))
        cy = min(ny - 1, max(0, int((pos[a, 1] - lo_y) / sy)))
        cell_x[a], cell_y[a] = cx, cy
        cell[a] = cx + nx * cy
        count[cell[a] + 1] += 1
    cell_start = np.cumsum(count)
    fill = cell_start[:-1].copy()
    order = np.empty(n_all, np.int64)
    for a in range(n_all):
        order[fill[cell[a]]] = a
        fill[cell[a]] += 1
    # the grains' coordinates in cell order, so the sweep reads them sequentially (gathering
    # them through `order` at each candidate made the sweep ~1.3x slower at 57k grains)
    xs = np.empty(n_all)
    ys = np.empty(n_all)
    rs = np.empty(n_all)
    for s in range(n_all):
        b = order[s]
        xs[s], ys[s], rs[s] = pos[b, 0], pos[b, 1], radius[b]

    # one sweep, appending to `index`, sized for every grain of each owned grain's 3x3 cells
    # (counted from the cell starts alone): a count-then-fill pair of sweeps scanned every cell
    # twice and was ~2x slower at 57k grains, and growing `index` inside the sweep ~1.4x
    bound = 0
    for a in range(n_own):
        cx, cy = cell_x[a], cell_y[a]
        for jy in range(max(0, cy - 1), min(ny, cy + 2)):
            bound += cell_start[min(nx, cx + 2) + nx * jy] - cell_start[max(0, cx - 1) + nx * jy]
    start = np.zeros(n_own + 1, np.int64)
    index = np.empty(bound, np.int64)
    k = 0
    for a in range(n_own):
        start[a] = k
        cx, cy = cell_x[a], cell_y[a]
        xa, ya, ra = pos[a, 0], pos[a, 1], radius[a]
        c_lo, c_hi = max(0, cx - 1), min(nx, cx + 2)
        for jy in range(max(0, cy - 1), min(ny, cy + 2)):
            # the three cells of a row are consecutive in the cell order: one range
            for s in range(cell_start[c_lo + nx * jy], cell_start[c_hi + nx * jy]):
                dx = xs[s] - xa
                dy = ys[s] - ya
                reach = ra + rs[s] + margin  # the same sum as the kernels'
                if dx * dx + dy * dy < reach * reach:
                    b = order[s]
                    if b == a:
                        continue
                    # insertion sort by global id keeps the list ordered
                    gb = gid[b]
                    j = k
                    while j > start[a] and gid[index[j - 1]] > gb:
                        index[j] = index[j - 1]
                        j -= 1
                    index[j] = b
                    k += 1
    start[n_own] = k
    index = index[:k]
    return start, index


@njit(cache=True)
def entry_owners(start):
    """owner[s]: the owned grain whose list holds entry s (for kernels that loop over the
    entries flat, physics/dem.py)."""
    owner = np.empty(start[-1], np.int64)
    for a in range(len(start) - 1):
        owner[start[a]:start[a + 1]] = a
    return owner


# spring_slots' mark of a list entry whose spring the DEM kernel always finds by the plain scan
SLOT_SCAN = -2


@njit(cache=True)
def spring_slots(start, index, gid):
    """The DEM kernel's map from each list entry to the slot of its spring in the spring lists
    it wrote last step (physics/dem.py dem_pair_forces keeps it): -1, none yet, for a fresh
    list. SLOT_SCAN for every entry of a grain whose list names one partner twice (a grain and
    its periodic image, in a cell narrower than two reaches): two springs with one partner
    are told apart only by the order of the scan, so those entries always scan."""
    slot = np.full(len(index), -1, np.int32)
    for a in range(len(start) - 1):
        for s in range(start[a] + 1, start[a + 1]):
            if gid[index[s]] == gid[index[s - 1]]:  # the list is sorted by global id
                slot[start[a]:start[a + 1]] = SLOT_SCAN
                break
    return slot


@njit(cache=True)
def max_displacement(pos, pos_ref, n):
    """Largest |pos[a] - pos_ref[a]| over a < n (0 for none): how far a grain has moved
    since the lists were built."""
    m = 0.0
    for a in range(n):
        dx = pos[a, 0] - pos_ref[a, 0]
        dy = pos[a, 1] - pos_ref[a, 1]
        m = max(m, dx * dx + dy * dy)
    return math.sqrt(m)


@njit(cache=True)
def sheared_displacement(pos, pos_ref, n, strain, y_mid):
    """Largest |pos[a] - pos_ref[a] - strain (pos_ref[a, 1] - y_mid) x| over a < n (0 for
    none): how far a grain has moved since the build relative to the affine shear flow of a
    Lees-Edwards cell (strain = gamma_dot (t - t_build), the flow at rest at y_mid)."""
    m = 0.0
    for a in range(n):
        dx = pos[a, 0] - pos_ref[a, 0] - strain * (pos_ref[a, 1] - y_mid)
        dy = pos[a, 1] - pos_ref[a, 1]
        m = max(m, dx * dx + dy * dy)
    return math.sqrt(m)


def spatial_order(pos, cell):
    """A permutation that puts grains in rows of cells `cell` high, by x within a row (the
    order of a sweep over the cell list), so neighbours sit close in memory."""
    return np.lexsort((pos[:, 0], np.floor(pos[:, 1] / cell)))


@njit(cache=True)
def build_alone(gid, pos, vel, angle, spin, radius, mass, pos_ref, periodic, length_x, image_reach, margin, cell_min):
    """A list build of a rank with no strip links (one rank, no Lees-Edwards ring), in one call:
    its halo is the periodic x images of its own grains (rows.x_images), the assembled rows
    are the owned ones then the images (Assembled.around: the images' state is zero until the
    halo refresh), and the lists are neighbour_lists of the positions at the build with their
    entry_owners. The same arrays as the general path (strips.build_halo, Assembled.around,
    NeighbourSchedule.build), whose dozens of numpy calls were most of a build at 357 grains.
    Returns (image_src, image_shift, assembled gid, pos, vel, angle, spin, radius, mass,
    start, index, owner)."""
    return build_linked(gid, pos, vel, angle, spin, radius, mass, pos_ref, np.empty((0, STATIC_WIDTH)), periodic,
                        length_x, image_reach, margin, cell_min)


@njit(cache=True)
def build_linked(gid, pos, vel, angle, spin, radius, mass, pos_ref, received, periodic, length_x, image_reach, margin,
                 cell_min):
    """A list build of a strip with links (build_alone is the one with no rows received): the
    halo is the static rows received from the neighbour strips (rows.pack_static: gid, radius,
    mass, position at the build) followed by the periodic x images of the owned and received
    rows. The same arrays as the general path (strips.build_halo, Assembled.around,
    neighbour_lists, entry_owners), whose concatenations and halo allocations cost ~1 ms of a
    2-rank list build at 28k grains a rank. Returns
    (image_src, image_shift, assembled gid, pos, vel, angle, spin, radius, mass, start, index,
    owner); the halo rows' state is zero until the halo refresh."""
    n = len(gid)
    n_r = received.shape[0]
    r_gid = np.empty(n_r, np.int64)
    r_radius, r_mass, r_ref = np.empty(n_r), np.empty(n_r), np.empty((n_r, 2))
    for i in range(n_r):
        r_gid[i] = np.int64(received[i, 0])
        r_radius[i], r_mass[i] = received[i, 1], received[i, 2]
        r_ref[i, 0], r_ref[i, 1] = received[i, 3], received[i, 4]
    if periodic:
        src, shift, i_gid, i_radius, i_mass, i_ref = x_images(gid, radius, mass, pos_ref, r_gid, r_radius, r_mass,
                                                              r_ref, length_x, image_reach)
    else:
        src, shift, i_gid = np.empty(0, np.int64), np.empty(0), np.empty(0, np.int64)
        i_radius, i_mass, i_ref = np.empty(0), np.empty(0), np.empty((0, 2))
    n_all = n + n_r + len(src)
    a_gid = np.empty(n_all, np.int64)
    a_radius, a_mass, a_angle, a_spin = np.empty(n_all), np.empty(n_all), np.zeros(n_all), np.zeros(n_all)
    a_pos, a_vel, ref = np.zeros((n_all, 2)), np.zeros((n_all, 2)), np.empty((n_all, 2))
    for a in range(n):
        a_gid[a], a_radius[a], a_mass[a], a_angle[a], a_spin[a] = gid[a], radius[a], mass[a], angle[a], spin[a]
        for k in range(2):
            a_pos[a, k], a_vel[a, k], ref[a, k] = pos[a, k], vel[a, k], pos_ref[a, k]
    for i in range(n_r):
        a = n + i
        a_gid[a], a_radius[a], a_mass[a] = r_gid[i], r_radius[i], r_mass[i]
        ref[a, 0], ref[a, 1] = r_ref[i, 0], r_ref[i, 1]
    for i in range(len(src)):
        a = n + n_r + i
        a_gid[a], a_radius[a], a_mass[a] = i_gid[i], i_radius[i], i_mass[i]
        ref[a, 0], ref[a, 1] = i_ref[i, 0], i_ref[i, 1]
    start, index = neighbour_lists(ref, a_radius, a_gid, n, n_all, margin, cell_min)
    return src, shift, a_gid, a_pos, a_vel, a_angle, a_spin, a_radius, a_mass, start, index, entry_owners(start)


@njit(cache=True)
def wrap_x_count(pos, length):
    """pos[:, 0] mapped into [0, L) in place as strips.wrap_x maps it (the same two
    comparisons and one add or subtract); returns how many changed."""
    count = 0
    for a in range(len(pos)):
        x = pos[a, 0]
        y = x - length if x >= length else x
        y = y + length if y < 0.0 else y
        count += y != x
        pos[a, 0] = y
    return count
