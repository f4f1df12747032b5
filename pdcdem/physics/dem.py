"""Standard DEM: one spring-dashpot contact per overlapping grain pair (paper eqs. 1-2).

Each owned grain computes the force on itself from every neighbour. The pair quantities are
formed so that the force on B, computed on B's side, is the exact negative of the force on
A (Newton's third law to the last bit) and torques use lever arms to the contact point, so
linear and angular momentum are conserved to round-off.
"""
import math

import numpy as np
from numba import njit

from ..contact.law import contact, damping_n, law_of, reduced_mass, sliding
from .bundles import (ST_CONTACTS, ST_MAX_OVERLAP, ST_OVERFLOW, History, Lists, Rows, Sums, log_contact,
                      note_overlap, note_seam_work)
from .history import append_slot, find_slot, note_dropped
from .ledger import note_energy
from .neighbours import SLOT_SCAN


@njit(inline="always")
def row(i):
    """A row index read from the lists as unsigned: numba then indexes without the wrap of a
    negative index (a few instructions per array access of a contact)."""
    return np.uint32(i)


# note_overlap's division is skipped where overlap < max fraction x r_min x NEAR_MAX: the
# margin is far above the round-off of the product and the division, so no contact whose
# fraction reaches the maximum is skipped
NEAR_MAX = 1.0 - 1e-9


@njit(cache=True)
def dem_forces(rows, lists, law, old, new, dt, sums):
    """The DEM step's forces, every bundle as a plain tuple (bundles.py); with walls,
    walls.dem_forces_walls."""
    rows, lists, law = Rows(*rows), Lists(*lists), law_of(law)
    old, new, sums = History(*old), History(*new), Sums(*sums)
    dem_pair_forces(rows, lists, law, old, new, dt, sums)


@njit(inline="always")
def dem_pair_forces(rows, lists, law, old, new, dt, sums):
    """pair_forces on the bundles' arrays (it begins the step: bundles.begin_step)."""
    pair_forces(rows.n_own, rows.pos, rows.vel, rows.spin, rows.radius, rows.mass, rows.gid, rows.vel_jump,
                lists.owner, lists.index, lists.touching, lists.slot, lists.kept, lists.damping, law, old.count,
                old.partner, old.point, old.xi, old.weight, new.count, new.partner, new.point, new.xi, new.weight,
                sums.force, sums.torque, sums.contact_points, sums.wall_force, sums.wall_sum, sums.stats, sums.energy,
                sums.contact_log, sums.contact_count, dt)


# The kernels the step loop calls every step (pair_forces, walls.wall_forces) take the arrays
# themselves, not bundles: numba counts a reference (an atomic increment and decrement) to
# every array of every bundle a compiled call is given and to every array taken out of one,
# which cost more than the forces at 357 grains. Their bundle entry points above pass the
# arrays through.

@njit(cache=True)
def pair_forces(n_own, pos, vel, spin, radius, mass, gid, vel_jump, owner, index, touching, slot, kept, damping, law,
                o_count, o_partner, o_point, o_xi, o_weight, n_count, n_partner, n_point, n_xi, n_weight, force,
                torque, contact_points, wall_force, wall_sum, stats, energy, log_rows, log_count, dt):
    """The DEM contact force and torque on each owned grain, after emptying the step's outputs
    (bundles.begin_step: the wall kernel then adds to them); write its new history, and the
    energy of its pair springs that ended.

    owner[s] is the owned grain of list entry s (neighbours.entry_owners). Most listed
    pairs do not touch (~5% do in the dilute shear cell): a first flat pass over the entries
    keeps those that may, without the branch per grain of a loop over each grain's list,
    whose unpredictable exit is costly. The kept entries are in list order, so each grain's
    forces are summed in global-id order.

    A contact's spring is recalled through slot[s], the slot the entry's spring took in
    the spring lists this kernel wrote last step (which are `old` now), checked against its
    partner there: the plain scan of the grain's slots (history.recall) only for a contact
    new since last step, a slot not confirmed, or a grain marked SLOT_SCAN. A grain's list
    names each partner once (else SLOT_SCAN), so its old lists hold at most one spring per
    partner, and the confirmed slot is the one the scan would find. kept counts the
    springs each grain continued: when that is all its old springs, none ended, and the
    ledger's search for ended ones (history.note_dropped) is skipped for it."""
    n_count[:] = 0  # bundles.begin_step, written out on the arrays
    force[:] = 0.0
    torque[:] = 0.0
    contact_points[:] = 0
    wall_force[:] = 0.0
    wall_sum[:] = 0
    stats[:] = 0.0
    energy[:] = 0
    log = log_rows.shape[0] > 0  # the contact log is kept only at steps that record it
    n_touch = 0
    for s in range(len(index)):
        a, b = row(owner[s]), row(index[s])
        ex = pos[b, 0] - pos[a, 0]
        ey = pos[b, 1] - pos[a, 1]
        r_sum = radius[a] + radius[b]
        # a squared test with a margin far above round-off, without the square root (the
        # exact test below decides), and written "not beyond" so that a NaN pair is kept
        touching[n_touch] = s
        n_touch += not (ex * ex + ey * ey > 1.000001 * r_sum * r_sum)
    kept[:n_own] = 0
    contacts = 0
    for c in range(n_touch):
        s = row(touching[c])
        a, b = row(owner[s]), row(index[s])
        ex = pos[b, 0] - pos[a, 0]
        ey = pos[b, 1] - pos[a, 1]
        d2 = ex * ex + ey * ey
        r_sum = radius[a] + radius[b]
        d = math.sqrt(d2)
        overlap = r_sum - d
        mapped = slot[s]
        if overlap <= 0.0:
            slot[s] = min(mapped, -1)  # no spring stored (SLOT_SCAN stays)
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
        c_n = damping[s]
        if not c_n == c_n:  # NaN: the entry's first contact since the list build
            c_n = damping_n(law, reduced_mass(mass[a], mass[b]))
            damping[s] = c_n
        g = gid[b]
        k = mapped
        if not (0 <= k < o_count[a] and o_partner[a, row(k)] == g and o_point[a, row(k)] == -1):
            k = find_slot(o_count, o_partner, o_point, a, g, -1)
        xi_old = o_xi[a, row(k)] if k >= 0 else 0.0
        fn, ft, xi, u, p, stick, slip = contact(law, c_n, overlap, vn, xi_old, vt, dt)
        stored = append_slot(n_count, n_partner, n_point, n_xi, n_weight, a, g, -1, xi, 1.0)
        if stored < 0:
            stats[ST_OVERFLOW] += 1
        if mapped != SLOT_SCAN:
            slot[s] = stored
            kept[a] += stored >= 0 and k >= 0
        fx = -fn * nx + ft * tx
        if log:
            log_contact(log_rows, log_count, gid[a], g, lever_a * nx, lever_a * ny, nx, ny,
                        fn, ft, 1.0, sliding(law, c_n, fn, xi_old + vt * dt, vt), -1)
        force[a, 0] += fx
        force[a, 1] += -fn * ny + ft * ty
        torque[a] += lever_a * ft
        contacts += 1
        # each pair is seen from both sides: half its energy terms on each
        note_energy(energy, 0.5, u, p, stick, slip)
        note_seam_work(energy, vel_jump, b, fx)
        r_min = min(radius[a], radius[b])
        if overlap >= stats[ST_MAX_OVERLAP] * r_min * NEAR_MAX:  # else it cannot be the largest fraction
            note_overlap(stats, overlap, r_min, gid[a])
    stats[ST_CONTACTS] += contacts  # (a count: the same float as adding 1 per contact)
    for a in range(n_own):
        if o_count[a] != kept[a]:  # (the bundles made only here: springs end at few steps)
            note_dropped(a, History(o_count, o_partner, o_point, o_xi, o_weight),
                         History(n_count, n_partner, n_point, n_xi, n_weight), False, law, energy)
