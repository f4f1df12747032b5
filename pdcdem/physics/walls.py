"""Flat rigid walls y = y_w moving along x, for DEM and DCDEM (SPEC section 3, "Walls").

`walls` is a (n_walls, 3) array of (y_w, inward normal +1/-1, x velocity); wall k is the
history partner -1-k (history.WALL_BOTTOM, WALL_TOP). A wall counts as infinite mass.
"""
import math

import numpy as np
from numba import njit

from .dcdem import dcdem_pair_forces
from .dem import ST_CONTACTS, ST_OVERFLOW, ST_POINTS, dem_pair_forces, note_overlap
from .ledger import EN_WALL_POWER, exact_add, note_energy
from .history import note_dropped, recall, store
from .law import (LAW_KN, LAW_KT, damping_n, normal_dashpot_power, normal_force, sliding, tangential_force,
                  tangential_loss)
from .surface import arc_range, place_grain


@njit(cache=True)
def wall_candidates(pos_ref, radius, walls, skin):
    """The owned grains that may touch a wall before the next list build, ascending: a grain
    moves less than half the skin between builds (a wall kernel then loops over these, not
    all grains)."""
    near = np.empty(len(pos_ref), np.int64)
    m = 0
    for a in range(len(pos_ref)):
        for w in range(walls.shape[0]):
            if (pos_ref[a, 1] - walls[w, 0]) * walls[w, 1] < radius[a] + skin:
                near[m] = a
                m += 1
                break
    return near[:m].copy()


@njit(cache=True)
def dem_wall_forces(near, pos, vel, spin, radius, mass, gid, walls, law, dt_hist,
                    h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                    force, torque, wall_force, stats, energy):
    """Add wall contact forces on the owned grains `near` (ascending: those that can reach a
    wall before the next list build, wall_candidates); wall_force[k] receives the reaction
    on wall k. The energy of their wall springs that ended goes to the ledger here: a grain
    with a wall spring last step is within reach of the wall, so among `near`."""
    for a in near:
        for w in range(walls.shape[0]):
            y_w, side, u_w = walls[w, 0], walls[w, 1], walls[w, 2]
            lever = (pos[a, 1] - y_w) * side  # centre-to-wall distance
            overlap = radius[a] - lever
            if overlap <= 0.0:
                continue
            ny = -side  # outward normal of the grain, towards the wall
            tx = -ny    # t = (-n_y, n_x) with n = (0, ny)
            # velocity of the grain's material at the contact point, relative to the wall
            rvx = vel[a, 0] - spin[a] * lever * ny - u_w
            rvy = vel[a, 1]
            vn = rvy * ny
            vt = rvx * tx
            c_n = damping_n(law, mass[a])
            partner = -1 - w
            xi_old = recall(h_n, h_partner, h_point, h_xi, a, partner, -1)
            fn = normal_force(law, c_n, overlap, vn)
            ft, xi = tangential_force(law, c_n, fn, xi_old + vt * dt_hist, vt)
            if not store(n_n, n_partner, n_point, n_xi, a, partner, -1, xi):
                stats[ST_OVERFLOW] += 1
            # the wall computes nothing: the whole contact's energy terms go to the grain
            loss = tangential_loss(law, ft, vt, dt_hist, xi_old, xi)
            slides = sliding(law, c_n, fn, xi_old + vt * dt_hist, vt)
            note_energy(energy, 1.0, 0.5 * law[LAW_KN] * overlap * overlap + 0.5 * law[LAW_KT] * xi * xi,
                        normal_dashpot_power(law, fn, overlap, vn), 0.0 if slides else loss, loss if slides else 0.0)
            fx, fy = ft * tx, -fn * ny
            force[a, 0] += fx
            force[a, 1] += fy
            torque[a] += lever * ft
            wall_force[w, 0] -= fx
            wall_force[w, 1] -= fy
            exact_add(energy, EN_WALL_POWER + w, fx * u_w)  # wall w's power on the grain (its own row)
            stats[ST_CONTACTS] += 1
            note_overlap(stats, overlap, radius[a], gid[a])
        note_dropped(a, h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, True, law[LAW_KT], energy)


@njit(cache=True)
def dcdem_wall_forces(near, pos, vel, angle, spin, radius, mass, gid, points, table_c, table_s, placed, walls,
                      law, q, dt_hist,
                      h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                      force, torque, contact_points, wall_force, stats, energy):
    """Each surface point beyond a wall line is a contacting point with dx = its penetration,
    the wall's normal and alpha = dx^q, aggregated like a grain pair; for the owned grains
    `near` a wall (ascending, wall_candidates)."""
    n_p = points.shape[1]
    for a in near:
        xa, ya = pos[a, 0], pos[a, 1]
        ds_a = 2.0 * math.pi * radius[a] / n_p
        for w in range(walls.shape[0]):
            y_w, side, u_w = walls[w, 0], walls[w, 1], walls[w, 2]
            lever = (ya - y_w) * side
            if lever >= radius[a]:
                continue
            psi = math.acos(max(-1.0, lever / radius[a])) if lever > -radius[a] else math.pi
            if not placed[a]:
                place_grain(pos, angle, radius, a, table_c, table_s, points)
                placed[a] = 1
            k_lo, k_hi = arc_range(-0.5 * math.pi * side, psi, angle[a], n_p)
            ny = -side
            tx = -ny
            c_n = damping_n(law, mass[a])
            partner = -1 - w
            sum_al = 0.0
            sum_fx = 0.0
            sum_fy = 0.0
            sum_mo = 0.0
            sum_u = 0.0  # energy ledger: alpha-weighted like the force (see dcdem.py)
            sum_p = 0.0
            sum_r = 0.0
            sum_s = 0.0
            n_contact = 0
            for k in range(k_lo, k_hi + 1):
                i = k % n_p
                rix, riy = points[a, i, 0], points[a, i, 1]
                dx = (y_w - riy) * side
                if dx <= 0.0:
                    continue
                al = (dx / ds_a) ** q  # scaled as in dcdem_pair_forces
                if al <= 0.0:
                    continue
                rvx = vel[a, 0] - spin[a] * (riy - ya) - u_w
                rvy = vel[a, 1] + spin[a] * (rix - xa)
                vn = rvy * ny
                vt = rvx * tx
                xi_old = recall(h_n, h_partner, h_point, h_xi, a, partner, i)
                fn = normal_force(law, c_n, dx, vn)
                ft, xi = tangential_force(law, c_n, fn, xi_old + vt * dt_hist, vt)
                if not store(n_n, n_partner, n_point, n_xi, a, partner, i, xi):
                    stats[ST_OVERFLOW] += 1
                sum_al += al
                sum_fx += al * ft * tx
                sum_fy += al * (-fn * ny)
                sum_mo += al * radius[a] * ft
                sum_u += al * (0.5 * law[LAW_KN] * dx * dx + 0.5 * law[LAW_KT] * xi * xi)
                sum_p += al * normal_dashpot_power(law, fn, dx, vn)
                loss = tangential_loss(law, ft, vt, dt_hist, xi_old, xi)
                if sliding(law, c_n, fn, xi_old + vt * dt_hist, vt):
                    sum_s += al * loss
                else:
                    sum_r += al * loss
                n_contact += 1
            if n_contact == 0:
                continue
            fx, fy = sum_fx / sum_al, sum_fy / sum_al
            force[a, 0] += fx
            force[a, 1] += fy
            torque[a] += sum_mo / sum_al
            note_energy(energy, 1.0, sum_u / sum_al, sum_p / sum_al, sum_r / sum_al, sum_s / sum_al)
            wall_force[w, 0] -= fx
            wall_force[w, 1] -= fy
            exact_add(energy, EN_WALL_POWER + w, fx * u_w)  # wall w's power on the grain (its own row)
            contact_points[a] += n_contact
            stats[ST_CONTACTS] += 1
            stats[ST_POINTS] += n_contact
            if radius[a] - lever > 0.0:
                note_overlap(stats, radius[a] - lever, radius[a], gid[a])


# One kernel call a step for the pairs and the walls together, in scenes with walls: numba
# checks every argument of a call (~1.5 us for a pair kernel's ~25), a tenth of a 357-grain step.

@njit(cache=True)
def dem_forces(n_own, pos, vel, spin, radius, mass, gid, nbr_owner, nbr_index, touching, near, walls, law, dt_hist,
               h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi, force, torque, wall_force, stats, energy):
    """dem_pair_forces, then dem_wall_forces for the grains `near` a wall."""
    dem_pair_forces(n_own, pos, vel, spin, radius, mass, gid, nbr_owner, nbr_index, touching, law, dt_hist,
                    h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi, force, torque, stats, energy)
    dem_wall_forces(near, pos, vel, spin, radius, mass, gid, walls, law, dt_hist,
                    h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi, force, torque, wall_force, stats,
                    energy)


@njit(cache=True)
def dcdem_forces(n_own, pos, vel, angle, spin, radius, mass, gid, points, table_c, table_s, placed,
                 nbr_owner, nbr_index, touching, near, walls, law, q, measure, candidate, dt_hist,
                 h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                 force, torque, contact_points, point_force, point_alpha, wall_force, stats, energy):
    """dcdem_pair_forces, then dcdem_wall_forces for the grains `near` a wall."""
    dcdem_pair_forces(n_own, pos, vel, angle, spin, radius, mass, gid, points, table_c, table_s, placed,
                      nbr_owner, nbr_index, touching, law, q, measure, candidate, dt_hist,
                      h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                      force, torque, contact_points, point_force, point_alpha, stats, energy)
    dcdem_wall_forces(near, pos, vel, angle, spin, radius, mass, gid, points, table_c, table_s, placed, walls,
                      law, q, dt_hist, h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, n_xi,
                      force, torque, contact_points, wall_force, stats, energy)
