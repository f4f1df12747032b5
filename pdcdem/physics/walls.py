"""Flat rigid walls y = y_w moving along x, for DEM and DCDEM (docs/model.md, "Walls").

Wall k is a line (y_w, inward normal +1/-1, x velocity, y velocity) of the Walls bundle and
the history partner -1-k (history.WALL_BOTTOM, WALL_TOP). A wall counts as infinite mass; a
pressure-controlled wall (operations/walls.py) moves in y, so its y velocity enters the
contact's relative normal velocity and its power. The wall computes nothing: a contact's
whole energy terms go to its grain, and the reaction to sums.wall_force[k], and exactly (the
same bits on any number of ranks, for the wall's equation of motion) to rows 2k, 2k+1 of
sums.wall_sum.
"""
import math

import numpy as np
from numba import njit

from ..contact.law import contact, damping_n, law_of, sliding, tangential_energy
from .bundles import (ST_CONTACTS, ST_OVERFLOW, ST_POINTS, History, Lists, Rows, Sums, Walls, log_contact,
                      log_normalise, note_overlap, point_velocity)
from .dem import dem_pair_forces
from .history import append_slot, find_slot, recall, share_out, store
from .ledger import EN_SPRINGS_DROPPED, EN_WALL_POWER, exact_add, note_energy
from .surface import arc_range, place_grain


@njit(inline="always")
def note_wall(wall_sum, energy, w, fx, fy, u_w, v_w):
    """The reaction (-fx, -fy) of a grain's contact with wall w into the wall's exact sums, and
    the wall's power on the grain, F . (u_w, v_w), into its own ledger row (a fixed wall's
    v_w = 0 adds nothing: exact_add leaves zeros out)."""
    exact_add(wall_sum, 2 * w, -fx)
    exact_add(wall_sum, 2 * w + 1, -fy)
    exact_add(energy, EN_WALL_POWER + w, fx * u_w)
    exact_add(energy, EN_WALL_POWER + w, fy * v_w)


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
def dem_forces_walls(rows, lists, walls, law, old, new, dt, sums):
    """dem.dem_forces, then the wall forces of the grains near a wall."""
    rows, lists, walls, law = Rows(*rows), Lists(*lists), Walls(*walls), law_of(law)
    old, new, sums = History(*old), History(*new), Sums(*sums)
    dem_pair_forces(rows, lists, law, old, new, dt, sums)
    dem_wall_forces(rows, walls, law, old, new, dt, sums)


@njit(inline="always")
def dem_wall_forces(rows, walls, law, old, new, dt, sums):
    """wall_forces on the bundles' arrays."""
    wall_forces(rows.pos, rows.vel, rows.spin, rows.radius, rows.mass, rows.gid, walls.lines, walls.near, law,
                old.count, old.partner, old.point, old.xi, old.weight, new.count, new.partner, new.point, new.xi,
                new.weight, sums.force, sums.torque, sums.wall_force, sums.wall_sum, sums.stats, sums.energy,
                sums.contact_log, sums.contact_count, dt)


@njit(cache=True)
def wall_forces(pos, vel, spin, radius, mass, gid, lines, near, law, o_count, o_partner, o_point, o_xi, o_weight,
                n_count, n_partner, n_point, n_xi, n_weight, force, torque, wall_force, wall_sum, stats, energy,
                log_rows, log_count, dt):
    """Add wall contact forces on the owned grains `near` (ascending). The energy of their
    wall springs that ended goes to the ledger here: a grain with a wall spring last step is
    within reach of the wall, so among `near`. On the arrays, not the bundles, as
    dem.pair_forces (the step loop calls it every step); the history's recall, store and
    note_dropped (walls) are written out on them for the same reason: an inlined helper given
    a bundle counts a reference to each of its arrays at each grain."""
    log = log_rows.shape[0] > 0
    for a in near:
        for w in range(lines.shape[0]):
            y_w, side, u_w, v_w = lines[w, 0], lines[w, 1], lines[w, 2], lines[w, 3]
            lever = (pos[a, 1] - y_w) * side  # centre-to-wall distance
            overlap = radius[a] - lever
            if overlap <= 0.0:
                continue
            ny = -side  # outward normal of the grain, towards the wall
            tx = -ny    # t = (-n_y, n_x) with n = (0, ny)
            # velocity of the grain's material at the contact point, relative to the wall
            # (the lever-arm form, as for DEM pairs)
            rvx = vel[a, 0] - spin[a] * lever * ny - u_w
            rvy = vel[a, 1] - v_w
            vn = rvy * ny
            vt = rvx * tx
            c_n = damping_n(law, mass[a])
            partner = -1 - w
            k = find_slot(o_count, o_partner, o_point, a, partner, -1)  # history.recall
            xi_old = o_xi[a, k] if k >= 0 else 0.0
            fn, ft, xi, u, p, stick, slip = contact(law, c_n, overlap, vn, xi_old, vt, dt)
            if append_slot(n_count, n_partner, n_point, n_xi, n_weight, a, partner, -1, xi, 1.0) < 0:
                stats[ST_OVERFLOW] += 1
            note_energy(energy, 1.0, u, p, stick, slip)
            fx, fy = ft * tx, -fn * ny
            if log:
                log_contact(log_rows, log_count, gid[a], partner, 0.0, lever * ny, 0.0, ny, fn, ft,
                            1.0, sliding(law, c_n, fn, xi_old + vt * dt, vt), -1)
            force[a, 0] += fx
            force[a, 1] += fy
            torque[a] += lever * ft
            wall_force[w, 0] -= fx
            wall_force[w, 1] -= fy
            note_wall(wall_sum, energy, w, fx, fy, u_w, v_w)
            stats[ST_CONTACTS] += 1
            note_overlap(stats, overlap, radius[a], gid[a])
        # history.note_dropped(a, old, new, True, law, energy)
        for s in range(o_count[a]):
            partner, point = o_partner[a, s], o_point[a, s]
            if partner >= 0:
                continue
            if find_slot(n_count, n_partner, n_point, a, partner, point) < 0:  # not history.holds
                exact_add(energy, EN_SPRINGS_DROPPED, 1.0 * o_weight[a, s] * tangential_energy(law, o_xi[a, s]))


@njit(cache=True)
def dcdem_wall_forces(rows, surface, walls, law, old, new, dt, sums):
    """Each surface point beyond a wall line is a contacting point with dx = its penetration,
    the wall's normal and alpha = dx^q, aggregated like a grain pair; for the owned grains
    walls.near (ascending)."""
    pos, vel, angle, spin, radius, mass, gid = (rows.pos, rows.vel, rows.angle, rows.spin, rows.radius, rows.mass,
                                                rows.gid)
    points, placed, q = surface.points, surface.placed, surface.weight_exponent
    lines = walls.lines
    force, torque, wall_force, stats, energy = sums.force, sums.torque, sums.wall_force, sums.stats, sums.energy
    log = sums.contact_log.shape[0] > 0
    n_p = points.shape[1]
    for a in walls.near:
        xa, ya = pos[a, 0], pos[a, 1]
        ds_a = 2.0 * math.pi * radius[a] / n_p
        for w in range(lines.shape[0]):
            y_w, side, u_w, v_w = lines[w, 0], lines[w, 1], lines[w, 2], lines[w, 3]
            lever = (ya - y_w) * side
            if lever >= radius[a]:
                continue
            psi = math.acos(max(-1.0, lever / radius[a])) if lever > -radius[a] else math.pi
            if not placed[a]:
                place_grain(pos, angle, radius, a, surface.table_c, surface.table_s, points)
                placed[a] = 1
            k_lo, k_hi = arc_range(-0.5 * math.pi * side, psi, angle[a], n_p)
            ny = -side
            tx = -ny
            c_n = damping_n(law, mass[a])
            partner = -1 - w
            first = new.count[a]
            first_row = sums.contact_count[0]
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
                vx, vy = point_velocity(vel, spin, a, rix - xa, riy - ya)
                vn = (vy - v_w) * ny
                vt = (vx - u_w) * tx
                xi_old = recall(old, a, partner, i)
                fn, ft, xi, u, p, stick, slip = contact(law, c_n, dx, vn, xi_old, vt, dt)
                if not store(new, a, partner, i, xi, al):
                    stats[ST_OVERFLOW] += 1
                if log:
                    log_contact(sums.contact_log, sums.contact_count, gid[a], partner, rix - xa, riy - ya, 0.0, ny,
                                fn, ft, al, sliding(law, c_n, fn, xi_old + vt * dt, vt), i)
                sum_al += al
                sum_fx += al * ft * tx
                sum_fy += al * (-fn * ny)
                sum_mo += al * radius[a] * ft
                sum_u += al * u
                sum_p += al * p
                sum_r += al * stick
                sum_s += al * slip
                n_contact += 1
            if n_contact == 0:
                continue
            share_out(new, a, first, sum_al)
            if log:
                log_normalise(sums.contact_log, sums.contact_count, first_row, sum_al)
            fx, fy = sum_fx / sum_al, sum_fy / sum_al
            force[a, 0] += fx
            force[a, 1] += fy
            torque[a] += sum_mo / sum_al
            note_energy(energy, 1.0, sum_u / sum_al, sum_p / sum_al, sum_r / sum_al, sum_s / sum_al)
            wall_force[w, 0] -= fx
            wall_force[w, 1] -= fy
            note_wall(sums.wall_sum, energy, w, fx, fy, u_w, v_w)
            sums.contact_points[a] += n_contact
            stats[ST_CONTACTS] += 1
            stats[ST_POINTS] += n_contact
            if radius[a] - lever > 0.0:
                note_overlap(stats, radius[a] - lever, radius[a], gid[a])
