"""Standard DEM: one spring-dashpot contact per overlapping grain pair (paper eqs. 1-2).

Each owned grain computes the force on itself from every neighbour. The pair quantities are
formed so that the force on B, computed on B's side, is the exact negative of the force on
A (Newton's third law to the last bit) and torques use lever arms to the contact point, so
linear and angular momentum are conserved to round-off.
"""
import math

from numba import njit

from .history import note_dropped, recall, store
from .ledger import note_energy
from .law import (LAW_KN, LAW_KT, damping_n, normal_dashpot_power, normal_force, reduced_mass, sliding,
                  tangential_force, tangential_loss)

STATS_SIZE = 7
# stats slots shared by all contact kernels (the driver reduces them over ranks); the energy
# ledger's terms go to their own exact accumulator (physics/ledger.py)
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


@njit(cache=True)
def dem_pair_forces(n_own, pos, vel, spin, radius, mass, gid, nbr_owner, nbr_index, touching, law, dt_hist,
                    h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                    force, torque, stats, energy):
    """The DEM contact force and torque on each owned grain (written: the arrays need no
    clearing first; the wall kernel adds to them); write its new history, and the energy of
    its pair springs that ended.

    nbr_owner[s] is the owned grain of list entry s (neighbours.entry_owners), `touching` a
    buffer as long as the lists. Most listed pairs do not touch (~5% do in the shear cells):
    a first flat pass over the entries keeps those that may, without the branch per grain
    of a loop over each grain's list, whose unpredictable exit cost as much as the forces at
    5.7k grains. The kept entries are in list order, so each grain's forces are summed in
    global-id order, as before."""
    n_touch = 0
    for s in range(len(nbr_index)):
        a, b = nbr_owner[s], nbr_index[s]
        ex = pos[b, 0] - pos[a, 0]
        ey = pos[b, 1] - pos[a, 1]
        r_sum = radius[a] + radius[b]
        # a squared test with a margin far above round-off, without the square root (the
        # exact test below decides), and written "not beyond" so that a NaN pair is kept
        touching[n_touch] = s
        n_touch += not (ex * ex + ey * ey > 1.000001 * r_sum * r_sum)
    force[:n_own] = 0.0
    torque[:n_own] = 0.0
    for c in range(n_touch):
        s = touching[c]
        a, b = nbr_owner[s], nbr_index[s]
        ex = pos[b, 0] - pos[a, 0]
        ey = pos[b, 1] - pos[a, 1]
        d2 = ex * ex + ey * ey
        r_sum = radius[a] + radius[b]
        d = math.sqrt(d2)
        overlap = r_sum - d
        if overlap <= 0.0:
            continue
        if d > 0.0:
            nx, ny = ex / d, ey / d  # outward normal of A, towards B
        else:
            nx, ny = 1.0, 0.0
        tx, ty = -ny, nx
        lever_a = radius[a] - 0.5 * overlap
        lever_b = radius[b] - 0.5 * overlap
        # spin part summed in global-id order so A and B get the same bits
        if gid[a] < gid[b]:
            spin_part = spin[a] * lever_a + spin[b] * lever_b
        else:
            spin_part = spin[b] * lever_b + spin[a] * lever_a
        rvx = vel[a, 0] - vel[b, 0]
        rvy = vel[a, 1] - vel[b, 1]
        vn = rvx * nx + rvy * ny
        vt = (rvx * tx + rvy * ty) + spin_part
        c_n = damping_n(law, reduced_mass(mass[a], mass[b]))
        xi_old = recall(h_n, h_partner, h_point, h_xi, a, gid[b], -1)
        fn = normal_force(law, c_n, overlap, vn)
        ft, xi = tangential_force(law, c_n, fn, xi_old + vt * dt_hist, vt)
        if not store(n_n, n_partner, n_point, n_xi, a, gid[b], -1, xi):
            stats[ST_OVERFLOW] += 1
        force[a, 0] += -fn * nx + ft * tx
        force[a, 1] += -fn * ny + ft * ty
        torque[a] += lever_a * ft
        stats[ST_CONTACTS] += 1
        # each pair is seen from both sides: half its energy terms on each
        loss = tangential_loss(law, ft, vt, dt_hist, xi_old, xi)
        slides = sliding(law, c_n, fn, xi_old + vt * dt_hist, vt)
        note_energy(energy, 0.5, 0.5 * law[LAW_KN] * overlap * overlap + 0.5 * law[LAW_KT] * xi * xi,
                    normal_dashpot_power(law, fn, overlap, vn), 0.0 if slides else loss, loss if slides else 0.0)
        note_overlap(stats, overlap, min(radius[a], radius[b]), gid[a])
    for a in range(n_own):
        if h_n[a]:
            note_dropped(a, h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, False, law[LAW_KT], energy)
