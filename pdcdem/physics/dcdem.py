"""Distributed-contact DEM pair force (paper section "Distributed contact DEM model"; docs/model.md).

For grain A and a neighbour B: each surface point i of A on the arc facing B looks for the
points j of B within the candidate radius (ds_A), takes its chord normal n_A^i, overlap
dx^ij and weight alpha^ij = (|n_A^i . n_B^j| dx^ij)^q, and computes a spring-dashpot
point-pair force F^ij. The point force F_A^i is the alpha-weighted mean over j, and the
pair force on A is the alpha-weighted mean of the point forces over i (paper eq. 5).
A computes its force from its own points only, so F_AB and F_BA need not be opposite.

Energy ledger (recorders/energy.py): the pair force is not the gradient of any
energy in general, so its "spring energy" and "dissipation" are definitions. They are DEM's
terms for each point pair (1/2 k_n dx^2 and the normal dashpot power), and for each point
spring (1/2 k_t xi^2; the energy its point-pair tangential forces took from the relative
motion and it did not keep, as friction when the point slides), averaged with the same
alpha weights as the force (over partners j, then over points i), half from each side of
the pair. In the one-point limit they are DEM's; the ledger's balance error measures the rest.
"""
import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from ..contact.law import (damping_n, dashpot_power, law_of, normal_energy, normal_force, reduced_mass, sliding,
                           tangential_energy, tangential_energy_change, tangential_force)
from .bundles import (ST_CONTACTS, ST_LOST_CENTRE, ST_MAX_POINTS, ST_OVERFLOW, ST_POINTS, History, Lists, Rows,
                      Sums, Surface, Walls, begin_step, log_contact, log_normalise, note_overlap, note_seam_work,
                      point_velocity)
from .history import share_out, store
from .prefetch import prefetch_read, prefetch_write
from .ledger import EN_SPRINGS_DROPPED, exact_add, note_energy
from .surface import arc_range, chord_normal, half_arc, place_arc_at
from .walls import dcdem_wall_forces

MEASURE_PAPER, MEASURE_PARTNER, MEASURE_SYMMETRIC = 0, 1, 2
CANDIDATE_DS, CANDIDATE_DS_PLUS_OVERLAP = 0, 1


@njit(inline="always")
def point_overlap(measure, rix, riy, nix, niy, rjx, rjy, njx, njy):
    own = (rix - rjx) * nix + (riy - rjy) * niy
    if measure == MEASURE_PAPER:
        return own
    partner = (rjx - rix) * njx + (rjy - riy) * njy
    if measure == MEASURE_PARTNER:
        return partner
    return 0.5 * (own + partner)


# A partner within round-off of the reach (dist^2 >= EDGE reach^2) might lie outside the arc
# of B facing point i that the candidate search used: that arc then decides (partners_on_arc),
# so the window search gives the search's partners, in its order, to the last bit.
EDGE = 1.0 - 1e-3
EPS = 2.220446049250313e-16  # the double's unit round-off times 2 (machine epsilon)


@intrinsic
def fma(typingctx, x, y, z):
    """x y + z rounded once (LLVM's fma: the instruction where the CPU has one)."""
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d, d, d]), "llvm.fma.f64")
        return builder.call(fn, args)
    return types.float64(types.float64, types.float64, types.float64), codegen


ULP_PROBE = 0.75 * EPS  # r + r ULP_PROBE rounds to the double after r (r > 0)


@njit(inline="always")
def weight_power(x, q):
    """x ** q, bit for bit, without pow's log and exp for the default q = 4 (pow was a sixth of
    the kernel). x^4 = (a + e_a)^2 with a + e_a = x^2 exactly (fma), to about 2^-104 relative,
    rounded once to r. libm's pow is within 0.54 ulp of x^4 (glibc's e_pow.c, from Arm's
    optimized routines), so when x^4 lies within 0.45 ulp of r (the other doubles are then
    more than 0.54 ulp away) pow returns r; near a midpoint (a tenth of the x), at a power of
    two (whose lower neighbour is half an ulp away), outside the range where no term under-
    or overflows, and for any other q, pow itself decides."""
    if q == 4.0 and 1e-60 < x < 1e60:
        a = x * x
        e_a = fma(x, x, -a)
        h = a * a
        t = fma(a, a, -h) + 2.0 * a * e_a  # e_a^2 < 2^-105 h is left out
        r = h + t
        ulp = (r + r * ULP_PROBE) - r
        if abs((h - r) + t) <= 0.45 * ulp and ulp != r * EPS:
            return r
    return x ** q


@njit(inline="always")
def partner_window(d, ex, ey, r_a, r_b, angle_b, reach, n_p):
    """Index range (mod Np) of the points of B that can lie within reach of a point of A: the
    arc of B within R_A + reach of A's centre (e = A's centre - B's; it holds the arc facing
    each point of A), one point wider each side for round-off. Empty (lo > hi) where the
    per-point arcs must decide: the window would wrap, or reach >= R_B, where such an arc can
    span the whole circle and its points then run from index 0."""
    psb = half_arc(r_b, d, r_a + reach)
    if psb < 0.0 or reach >= r_b or n_p < 7:
        return 0, -1
    lo, hi = arc_range(math.atan2(ey, ex), psb, angle_b, n_p)
    if hi - lo + 3 >= n_p:
        return 0, -1
    return lo - 1, hi + 1


@njit(inline="always")
def overlap_bound(measure, rix, riy, rjx, rjy, xa, ya, inv_ra, xb, yb, inv_rb):
    """The overlap dx^ij that point_overlap would give with exactly radial normals, from the
    points and the centres alone: with n_A^i = (r_A^i - x_A) / R_A the own measure is
    w . n_A^i for w = r_A^i - r_B^j, and B's is -w . n_B^j. The chord normal of equi-spaced
    points on a circle is radial, so this differs from point_overlap only by round-off (of the
    placed points and their chord normals), which the kernel's `tol` bounds."""
    wx = rix - rjx
    wy = riy - rjy
    own = (wx * (rix - xa) + wy * (riy - ya)) * inv_ra
    if measure == MEASURE_PAPER:
        return own
    partner = -(wx * (rjx - xb) + wy * (rjy - yb)) * inv_rb
    if measure == MEASURE_PARTNER:
        return partner
    return 0.5 * (own + partner)


@njit(inline="always")
def partners_in_window(points, rix, riy, b, lo, hi, reach, out, measure, xa, ya, inv_ra, xb, yb, inv_rb, tol):
    """Points j of B within reach of r_A^i whose overlap can be positive (overlap_bound > -tol),
    in index order from lo, into out; returns their count, or -1 when the window is empty or
    a point is within round-off of the reach.

    Replaces the per-point arc (an atan2 and an acos per point i). The partners are the points
    on one arc of B's circle, so consecutive: any range shorter than the circle that holds
    them all gives them in the order that arc did. A point left out by the bound has
    dx^ij <= 0, which the pair loop would skip: leaving it out changes no sum."""
    if hi < lo:
        return -1
    n_p = points.shape[1]
    j = lo if 0 <= lo < n_p else lo % n_p  # (the kernel passes lo in range: no division)
    m = 0
    for _ in range(hi - lo + 1):
        rjx, rjy = points[b, j, 0], points[b, j, 1]
        dist2 = (rix - rjx) ** 2 + (riy - rjy) ** 2
        if dist2 < reach * reach:
            if dist2 >= EDGE * (reach * reach):
                return -1
            if overlap_bound(measure, rix, riy, rjx, rjy, xa, ya, inv_ra, xb, yb, inv_rb) > -tol:
                out[m] = j
                m += 1
        j = j + 1 if j + 1 < n_p else 0
    return m


@njit(inline="always")
def partners_on_arc(points, rix, riy, b, xb, yb, r_b, angle_b, reach, out, measure, xa, ya, inv_ra, inv_rb, tol):
    """Points j of B within reach of r_A^i from the arc of B facing it; like partners_in_window."""
    n_p = points.shape[1]
    rho = math.sqrt((rix - xb) ** 2 + (riy - yb) ** 2)
    psj = half_arc(r_b, rho, reach)
    if psj < 0.0:
        return 0
    j_lo, j_hi = arc_range(math.atan2(riy - yb, rix - xb), psj, angle_b, n_p)
    m = 0
    for kj in range(j_lo, j_hi + 1):
        j = kj % n_p
        rjx, rjy = points[b, j, 0], points[b, j, 1]
        if (rix - rjx) ** 2 + (riy - rjy) ** 2 < reach * reach:
            if overlap_bound(measure, rix, riy, rjx, rjy, xa, ya, inv_ra, xb, yb, inv_rb) > -tol:
                out[m] = j
                m += 1
    return m


@njit(inline="always")
def half_arc_bound(r_self, dist, r_reach):
    """An upper bound of half_arc (-1 when none) that avoids the acos on small arcs:
    2 tan(psi / 2) = 2 sqrt((1 - cos psi) / (1 + cos psi)) >= psi, with cos psi = u / v as one
    quotient (u, v the law of cosines' terms; -1 only where u >= v, so never where half_arc
    has an arc); the acos where that bound is loose. The factor 1 + 1e-12 covers the
    round-off of either form."""
    u = r_self * r_self + dist * dist - r_reach * r_reach
    v = 2.0 * r_self * dist
    if u >= v:
        return -1.0
    if 2.0 * u > v:
        return 2.0 * math.sqrt((v - u) / (v + u)) * (1.0 + 1e-12)
    return math.acos(max(u / v, -1.0)) * (1.0 + 1e-12) + 1e-12


@njit(inline="always")
def arc_within(phi, psi, angle, n_p):
    """The points of a grain at `angle` that lie within psi of the world direction phi: index
    range [k_lo, k_hi] (mod Np; k_lo > k_hi when none, the whole circle when it spans it).
    Unlike arc_range it rounds inwards: arc_range's end points lie beyond psi and were placed
    and tested for nothing (2 of A's 7 points and 4 of B's 9 window points a pair at Np = 90).
    eps (index units) covers the round-off of k_c and psi / dtheta, which is below 1e-13 for
    angles to 1e3 rad; the round-off of the points and of phi is inside the tolerance of the
    radii that psi comes from."""
    inv_dtheta = n_p * (0.5 / math.pi)
    k_c = (phi - angle) * inv_dtheta
    w = psi * inv_dtheta
    eps = 1e-9 + 16.0 * EPS * (abs(k_c) + w)
    k_lo = int(math.ceil(k_c - w - eps))
    k_hi = int(math.floor(k_c + w + eps))
    if k_hi - k_lo + 1 >= n_p:
        return 0, n_p - 1
    return k_lo, k_hi


@njit(inline="always")
def search_ranges(xa, ya, xb, yb, r_a, r_b, angle_a, angle_b, d, reach, measure, n_p):
    """(found, k_lo, k_hi, w_lo, w_hi, tol, s_a2, s_b2) of a pair whose centres are d apart: the
    arc of A to search [k_lo, k_hi] (mod Np), B's window [w_lo, w_hi] (empty: the per-point
    arcs decide, partners_on_arc), the round-off tolerance of overlap_bound, and the squares
    of the radii s_a about B's centre and s_b about A's beyond which no point of A, of B, can
    overlap (inf where the reach's own ranges are kept); found is False when no point pair
    of the two can overlap."""
    # Which point pairs can overlap (the bound). With radial normals (exact for the chord
    # normals of equi-spaced points, up to round-off) a point pair w = r_A^i - r_B^j,
    # |w| < reach, has own measure (R_A^2 - |r_B^j - x_A|^2 + |w|^2) / (2 R_A) and B's
    # (R_B^2 - |r_A^i - x_B|^2 + |w|^2) / (2 R_B) (law of cosines). |r_B^j - x_A| >= |d - R_B|,
    # so the own measure is below (U_A + reach^2) / (2 R_A), U_A = R_A^2 - (d - R_B)^2
    # (U_B likewise), and dx^ij > 0 needs
    #   symmetric: |r_A^i - x_B|^2 < R_B^2 + R_B (U_A / R_A + reach^2 (1/R_A + 1/R_B)),
    #              |r_B^j - x_A|^2 < R_A^2 + R_A (U_B / R_B + reach^2 (1/R_A + 1/R_B));
    #   paper:     |r_B^j - x_A|^2 < R_A^2 + reach^2;  partner: |r_A^i - x_B|^2 < R_B^2 + reach^2.
    # So A's arc is searched within s_a of B's centre and B's window within s_b of A's,
    # at most the reach's R_B + reach and R_A + reach, each widened by tol, which bounds the
    # round-off of dx and of the arcs (placed points, chord normals, the angles; generous:
    # it only keeps a sliver more points). The points left out have dx^ij <= 0, which the
    # loop below skips anyway, so no sum changes; overlap_bound drops the same way, per
    # point pair, the candidates it would skip, before their chord normals.
    inv_ra, inv_rb = 1.0 / r_a, 1.0 / r_b
    scale = abs(xa) + abs(ya) + abs(xb) + abs(yb) + (r_a + r_b) * (8.0 + abs(angle_a) + abs(angle_b))
    tol = 1e-9 * (r_a + r_b) + 64.0 * EPS * (1.0 + reach * n_p / (2.0 * math.pi * min(r_a, r_b))) * scale
    k_cross = reach * reach * (inv_ra + inv_rb)
    s_a2 = (r_b + reach) ** 2
    s_b2 = (r_a + reach) ** 2
    if measure == MEASURE_PAPER:
        s_b2 = min(s_b2, r_a * r_a + reach * reach)
    elif measure == MEASURE_PARTNER:
        s_a2 = min(s_a2, r_b * r_b + reach * reach)
    else:
        s_a2 = min(s_a2, r_b * r_b + r_b * ((r_a * r_a - (d - r_b) ** 2) * inv_ra + k_cross))
        s_b2 = min(s_b2, r_a * r_a + r_a * ((r_b * r_b - (d - r_a) ** 2) * inv_rb + k_cross))
    s_a = math.sqrt(max(s_a2, 0.0)) + tol
    s_b = math.sqrt(max(s_b2, 0.0)) + tol
    # The order of the sums is the order of A's points from k_lo and of B's from the window's
    # start; both are the same for any range that holds the contributing points and is
    # shorter than the circle (they are then taken in their order on the circle). The
    # reach's own ranges are such a range unless A's arc spans the circle (it then runs from
    # index 0) or B's per-point arcs can (reach >= R_B); those pairs, and coarse surfaces,
    # keep the reach's ranges.
    c_full = (r_a * r_a + d * d - (r_b + reach) ** 2) / (2.0 * r_a * d) if d > 0.0 else -1.0
    if n_p >= 16 and reach < r_b and c_full > -0.8 and \
            (r_b * r_b + d * d - (r_a + reach) ** 2) / (2.0 * r_b * d) > -0.5:
        psi = half_arc_bound(r_a, d, s_a)
        if psi < 0.0:
            return False, 0, -1, 0, -1, 0.0, 0.0, 0.0
        phi = math.atan2(yb - ya, xb - xa)
        k_lo, k_hi = arc_within(phi, psi, angle_a, n_p)
        psb = half_arc_bound(r_b, d, s_b)
        if psb < 0.0 or k_hi < k_lo:
            return False, 0, -1, 0, -1, 0.0, 0.0, 0.0
        w_lo, w_hi = arc_within(phi + math.pi, psb, angle_b, n_p)
        if w_hi < w_lo:
            return False, 0, -1, 0, -1, 0.0, 0.0, 0.0
        if w_hi - w_lo + 3 >= n_p:
            w_lo, w_hi = 0, -1
        # the arcs hold the points within psi, psb (upper bounds): a point of A beyond s_a, an
        # end of B's window beyond s_b is still possible, where the kernel skips it (A's per
        # point, B's by trim_window) before the distances of the window search. No point
        # within s_a, or none within s_b: no point pair of the two overlaps.
        return True, k_lo, k_hi, w_lo, w_hi, tol, s_a * s_a, s_b * s_b
    else:
        # only the arc of A within R_B + reach of B's centre can find partners
        psi = half_arc(r_a, d, r_b + reach)
        if psi < 0.0:
            return False, 0, -1, 0, -1, 0.0, 0.0, 0.0
        k_lo, k_hi = arc_range(math.atan2(yb - ya, xb - xa), psi, angle_a, n_p)
        w_lo, w_hi = partner_window(d, xa - xb, ya - yb, r_a, r_b, angle_b, reach, n_p)
    return True, k_lo, k_hi, w_lo, w_hi, tol, np.inf, np.inf


@njit(inline="always")
def trim_window(points, b, w_lo, w_hi, xa, ya, s_b2):
    """B's window [w_lo, w_hi] (w_lo in [0, Np), w_hi < w_lo + Np) without the points at
    either end beyond s_b of A's centre, which no point of A overlaps (search_ranges): the
    partners with dx > 0 stay, in their order. (w_lo, w_hi) with w_lo > w_hi when none is
    left: the pair then has no point pair that overlaps. The points of the window stay
    consecutive, so partners_in_window still searches a range shorter than the circle; a
    point it leaves out within round-off of the reach has dx <= 0 and decides nothing."""
    n_p = points.shape[1]
    while w_lo <= w_hi:
        j = w_lo if w_lo < n_p else w_lo - n_p
        if not ((points[b, j, 0] - xa) ** 2 + (points[b, j, 1] - ya) ** 2 >= s_b2):
            break
        w_lo += 1
    while w_hi > w_lo:
        j = w_hi if w_hi < n_p else w_hi - n_p
        if not ((points[b, j, 0] - xa) ** 2 + (points[b, j, 1] - ya) ** 2 >= s_b2):
            break
        w_hi -= 1
    if w_lo >= n_p:
        w_lo -= n_p
        w_hi -= n_p
    return w_lo, w_hi


# The spring-list helpers below take the lists' arrays, not the History bundle: numba keeps
# reference counting of a bundle's arrays around the inlined calls in these loops.
@njit(inline="always")
def partner_slots(count, partners, a, partner):
    """(first, last) of grain a's old slots with this partner (first > last if none): a pair's
    springs, which recall_in reads instead of all of a's slots."""
    first, last = 0, -1
    for s in range(count[a]):
        if partners[a, s] == partner:
            if last < first:
                first = s
            last = s
    return first, last


@njit(inline="always")
def recall_in(partners, points, partner, point, a, first, last):
    """history.recall_slot within partner_slots' range: the same slot (the first with this
    partner and point), since no slot outside the range has the partner."""
    for s in range(first, last + 1):
        if partners[a, s] == partner and points[a, s] == point:
            return s
    return -1


@njit(cache=True)
def dcdem_forces(rows, surface, lists, law, old, new, dt, sums):
    """The DCDEM step's forces, every bundle as a plain tuple (bundles.py)."""
    rows, surface, lists, law = Rows(*rows), Surface(*surface), Lists(*lists), law_of(law)
    old, new, sums = History(*old), History(*new), Sums(*sums)
    pair_forces_of(rows, surface, lists, law, old, new, dt, sums)


@njit(cache=True)
def dcdem_forces_walls(rows, surface, lists, walls, law, old, new, dt, sums):
    """dcdem_forces, then the wall forces of the grains near a wall (walls.py). In this
    module, not walls.py, so that a walled DEM scene does not import the DCDEM kernels (a
    DCDEM impact imports walls.py but never compiles its kernels)."""
    rows, surface, lists, walls, law = Rows(*rows), Surface(*surface), Lists(*lists), Walls(*walls), law_of(law)
    old, new, sums = History(*old), History(*new), Sums(*sums)
    pair_forces_of(rows, surface, lists, law, old, new, dt, sums)
    dcdem_wall_forces(rows, surface, walls, law, old, new, dt, sums)


@njit(inline="always")
def pair_forces_of(rows, surface, lists, law, old, new, dt, sums):
    """dcdem_pair_forces on the bundles' arrays (as dem.dem_pair_forces: the compiled step loop
    calls the kernel with arrays, each array of a bundle given to a compiled call costing it a
    reference counted each way)."""
    dcdem_pair_forces(rows.n_own, rows.pos, rows.vel, rows.angle, rows.spin, rows.radius, rows.mass, rows.gid,
                      rows.vel_jump, surface.table_c, surface.table_s, surface.weight_exponent, surface.measure,
                      surface.candidate, lists.owner, lists.index, lists.touching, law, old.count, old.partner,
                      old.point, old.xi, old.weight, new.count, new.partner, new.point, new.xi, new.weight,
                      sums.force, sums.torque, sums.contact_points, sums.point_force, sums.point_alpha,
                      sums.wall_force, sums.wall_sum, sums.stats, sums.energy, sums.contact_log, sums.contact_count,
                      dt)


@njit(cache=True)
def dcdem_pair_forces(n_own, pos, vel, angle, spin, radius, mass, gid, vel_jump, table_c, table_s, q, measure,
                      candidate, nbr_owner, nbr_index, touching, law, old_count, old_partner, old_point,
                      old_xi, old_weight, n_count, n_partner, n_point, n_xi, n_weight, force, torque, contact_points,
                      point_force, point_alpha, wall_force, wall_sum, stats, energy, contact_log, contact_count, dt):
    """Add the DCDEM pair forces on each owned grain, after emptying the step's outputs
    (bundles.begin_step); write its new per-point history. The bundles' arrays
    (pair_forces_of), named again below as the bundles the body reads.

    sums.contact_points[a] counts A's points in contact. sums.point_force / point_alpha
    (n_own, Np, ...) receive F_A^i and alpha_A^i when they are not empty (impact diagnostics
    only). The lists are read flat, as in dem_pair_forces: a first pass keeps the entries
    whose grains can touch, in list order (each grain's pairs then still add up in global-id
    order).
    """
    rows = Rows(n_own, pos, vel, angle, spin, radius, mass, gid, vel_jump)
    new = History(n_count, n_partner, n_point, n_xi, n_weight)
    sums = Sums(force, torque, contact_points, point_force, point_alpha, wall_force, wall_sum, stats, energy,
                contact_log, contact_count)
    begin_step(new, sums)
    dt_hist = dt
    n_p = len(table_c)  # (the point table: one entry per surface point)
    record = point_force.shape[0] > 0
    log = sums.contact_log.shape[0] > 0  # the contact log (stress, contact output) only at steps that record it
    # per-point scratch for the partners j of the current point i
    buf_j = np.empty(n_p, np.int64)
    buf_dx = np.empty(n_p)
    buf_al = np.empty(n_p)
    buf_vn = np.empty(n_p)
    buf_vt = np.empty(n_p)
    # the pair's points: A's arc in arc_a[0], B's window (or whole circle) in arc_b[0], at their
    # indices. Placed for each pair that reads them into scratch that stays in cache, not into
    # surface.points (1.4 KB a grain at Np = 90, 8 MB at 5712 grains: each arc placed there
    # and read back missed the cache); the same values, so the same bits
    arc_a = np.empty((1, n_p, 2))
    arc_b = np.empty((1, n_p, 2))
    # B's chord normals in the current pair: normal_b[j] holds point j's when normal_pair[j]
    # is the pair's index c (the same formula, so the same bits, as computing it again)
    normal_b = np.empty((n_p, 2))
    normal_pair = np.full(n_p, -1, np.int64)
    # each grain's turn R (cos, sin)(angle), computed at its first arc of the step (turned[g])
    turn = np.empty((len(radius), 2))
    turned = np.zeros(len(radius), np.uint8)
    # per owned grain, bit s: its old spring slot s is kept (stored again this step)
    kept = np.zeros(rows.n_own, np.int64)
    # Most listed pairs are near but apart. Points on circles a gap g apart have
    # dx < ds^2 / (2 R) - g for every point pair within ds (R the radius of the grain whose
    # normal measures dx), so no point pair of a pair with g >= ds_A^2 / (2 min(R_A, R_B)) has
    # dx > 0, and the pair adds nothing: skip it before the square root and the placing of
    # points ("not beyond", so that a NaN pair is kept). The gap tested is that bound's largest
    # over the rows, (2 pi / Np)^2 R_max^2 / (2 R_min) (the same for equal grains), 1e-3 wider
    # and plus the round-off of dx (search_ranges' tol at its largest): one test per entry
    # without a division, and any larger gap only keeps more pairs for the exact tests below.
    # (With twice that gap, 10% more of the pairs searched at Np = 90 had no point in contact.)
    r_min, r_max, p_max = np.inf, 0.0, 0.0
    for g in range(len(radius)):
        r_min = min(r_min, radius[g])
        r_max = max(r_max, radius[g])
        p_max = max(p_max, abs(pos[g, 0]), abs(pos[g, 1]))
    gap = 0.0
    if len(radius):
        gap = ((1.0 + 1e-3) * 0.5 * (2.0 * math.pi / n_p) ** 2 * r_max * r_max / r_min + 2e-9 * r_max
               + 64.0 * EPS * (1.0 + r_max / r_min) * (4.0 * p_max + 16.0 * r_max))
    n_touch = 0
    done = 0  # the owned grains below it are booked in the ledger's dropped springs (dropped_until)
    # touch_start[g]: grain g's first entry in touching (the lists hold each grain's pairs together)
    n_own = rows.n_own
    touch_start = np.empty(n_own + 1, np.int64)
    g_next = 0
    for s in range(len(nbr_index)):
        a, b = nbr_owner[s], nbr_index[s]
        while g_next <= a:
            touch_start[g_next] = n_touch
            g_next += 1
        d2 = (pos[b, 0] - pos[a, 0]) ** 2 + (pos[b, 1] - pos[a, 1]) ** 2
        gap_max = radius[a] + radius[b] + gap
        touching[n_touch] = s
        n_touch += not (d2 >= gap_max * gap_max)
    while g_next <= n_own:
        touch_start[g_next] = n_touch
        g_next += 1
    # Both sides of a pair in one pass. For the symmetric measure and equal radii (so equal
    # reach) the point pairs with dx > 0 and alpha > 0 are the same from both sides, with the
    # same dx and alpha to the bit (point_overlap, overlap_bound and the weight are symmetric in
    # the two points; the ranges' bounds leave out only point pairs with dx <= 0). So A's pass
    # over a pair whose B is owned and comes later stages B's point pairs, in the order B's own
    # pass takes them (B's points in window order, each one's partners in A's arc order: the
    # two passes' ranges differ at most by a point at either end, which holds no contributing
    # point), with B's normal and velocities; B's entry replays them into the same per-point
    # code (recall, law, store, sums). Where A's pass met a point within round-off of the reach
    # (partners_on_arc decides) or searched all of B, B's entry computes its side itself.
    share = measure == MEASURE_SYMMETRIC
    stage_of = np.full(max(n_touch, 1), -1, np.int64)  # touching entry -> its staged record
    rec_pt0 = np.empty(max(n_touch, 1), np.int64)  # a record's first point and its count
    rec_npt = np.empty(max(n_touch, 1), np.int64)
    cap_pt = 4 * n_touch + n_p
    cap_pp = 8 * n_touch + n_p * n_p
    pt_j = np.empty(cap_pt, np.int64)  # B's point, its partners' start and count, alpha and slip sums
    pt_q = np.empty(cap_pt, np.int64)
    pt_m = np.empty(cap_pt, np.int64)
    pt_al = np.empty(cap_pt)
    pt_vt = np.empty(cap_pt)
    pt_r = np.empty((cap_pt, 4))  # r_B^j and n_B^j
    pp_dx = np.empty(cap_pp)  # B's point pairs: dx, alpha, v_n, v_t
    pp_al = np.empty(cap_pp)
    pp_vn = np.empty(cap_pp)
    pp_vt = np.empty(cap_pp)
    n_rec, n_pt, n_pp = 0, 0, 0
    # the current pair's point pairs with dx > 0 and alpha > 0, in A's order
    cap_tp = n_p * n_p
    tp_kj = np.empty(cap_tp, np.int64)
    tp_j = np.empty(cap_tp, np.int64)
    tp_dx = np.empty(cap_tp)
    tp_al = np.empty(cap_tp)
    tp_v = np.empty((cap_tp, 2))  # v_A^i
    tp_ord = np.empty(cap_tp, np.int64)
    for c in range(n_touch):
        s = touching[c]
        # rows as unsigned: numba indexes them without the wrap code of a negative index
        a, b = np.uint32(nbr_owner[s]), np.uint32(nbr_index[s])
        if a > done:
            # the springs of the grain after next, on their way from memory while these pairs run
            # (each array's row of a grain's slots is slots x 4 or 8 bytes: the hardware
            # prefetchers do not follow that stride across the pair loop's other reads)
            if a + 2 < n_own:
                g2 = np.int64(a) + 2
                prefetch_read(old_partner, g2, 0)
                prefetch_read(old_point, g2, 0)
                prefetch_read(old_xi, g2, 0)
                prefetch_write(n_partner, g2, 0)
                prefetch_write(n_point, g2, 0)
                prefetch_write(n_xi, g2, 0)
                prefetch_write(n_weight, g2, 0)
            done = dropped_until(a, done, old_count, old_partner, old_point, old_xi, old_weight, new.count, new.partner,
                                 new.point, kept, law, energy)
        xa, ya = pos[a, 0], pos[a, 1]
        r_a, r_b = radius[a], radius[b]
        ds_a = 2.0 * math.pi * r_a / n_p
        xb, yb = pos[b, 0], pos[b, 1]
        d2 = (xb - xa) ** 2 + (yb - ya) ** 2
        d = math.sqrt(d2)
        overlap = r_a + r_b - d
        reach = ds_a
        if candidate == CANDIDATE_DS_PLUS_OVERLAP and overlap > 0.0:
            reach += overlap
        if d >= r_a + r_b + reach:
            continue
        rep = stage_of[c]
        # B's later entry for this pair (rev >= 0) when A's pass can stage B's side
        rev = -1
        if share and rep < 0 and r_a == r_b and b < n_own and b > a:
            for cc in range(touch_start[b], touch_start[b + 1]):
                if nbr_index[touching[cc]] == a:
                    rev = cc
                    break
        inv_ra, inv_rb = 1.0 / r_a, 1.0 / r_b
        k_lo, k_hi, w_lo, w_hi = 0, -1, 0, -1
        tol, s_a2, s_b2 = 0.0, np.inf, np.inf
        whole_b = False
        n_tp = 0
        if rep >= 0:
            n_iter = rec_npt[rep]
            if n_iter == 0:  # no point pair of the two overlaps
                continue
            pt0 = rec_pt0[rep]
        else:
            found, k_lo, k_hi, w_lo, w_hi, tol, s_a2, s_b2 = search_ranges(xa, ya, xb, yb, r_a, r_b, angle[a],
                                                                           angle[b], d, reach, measure, n_p)
            if not found:
                if rev >= 0:
                    stage_of[rev], rec_npt[n_rec] = n_rec, 0
                    n_rec += 1
                continue
            # the points read: A's arc, B's window (the per-point arcs lie in it), and the
            # neighbours either side for the chord normals; all of B without a window, or when a
            # point needs B's arc facing it (partners_on_arc)
            if not turned[a]:
                turn[a, 0], turn[a, 1] = r_a * math.cos(angle[a]), r_a * math.sin(angle[a])
                turned[a] = 1
            if not turned[b]:
                turn[b, 0], turn[b, 1] = r_b * math.cos(angle[b]), r_b * math.sin(angle[b])
                turned[b] = 1
            place_arc_at(xa, ya, turn[a, 0], turn[a, 1], table_c, table_s, arc_a, 0, k_lo - 1, k_hi + 1)
            whole_b = w_hi < w_lo
            if whole_b:
                rev = -1  # (B's per-point arcs decide: B's own pass)
                place_arc_at(xb, yb, turn[b, 0], turn[b, 1], table_c, table_s, arc_b, 0, 0, n_p - 1)
            else:
                place_arc_at(xb, yb, turn[b, 0], turn[b, 1], table_c, table_s, arc_b, 0, w_lo - 1, w_hi + 1)
            # B's window from an index in [0, Np) and A's points i = k mod Np by increments: the
            # same points, without an integer division per point
            w_hi += w_lo % n_p - w_lo
            w_lo = w_lo % n_p
            if w_hi >= w_lo and s_b2 < np.inf:
                w_lo, w_hi = trim_window(arc_b, 0, w_lo, w_hi, xa, ya, s_b2)
                if w_hi < w_lo:
                    if rev >= 0:
                        stage_of[rev], rec_npt[n_rec] = n_rec, 0
                        n_rec += 1
                    continue
            if s_b2 == np.inf:
                rev = -1  # the reach's own ranges (whole circles possible): B's own pass
            n_iter = k_hi - k_lo + 1
            pt0 = 0
        c_n = 0.0  # C_n, at the pair's first point in contact (many pairs searched have none)
        first = new.count[a]  # this pair's springs are stored from here
        old_first, old_last = 0, -2  # partner_slots, at the pair's first point in contact
        first_row = sums.contact_count[0]
        sum_al = 0.0
        sum_fx = 0.0
        sum_fy = 0.0
        sum_mo = 0.0
        sum_u = 0.0  # energy ledger terms, weighted like the force
        sum_p = 0.0
        sum_r = 0.0
        sum_s = 0.0
        n_contact = 0
        i = k_lo % n_p - 1
        for k in range(n_iter):
            if rep >= 0:  # B's side of a pair staged by A's pass
                p_t = pt0 + k
                i = pt_j[p_t]
                q0 = pt_q[p_t]
                m = pt_m[p_t]
                al_sum = pt_al[p_t]
                vt_sum = pt_vt[p_t]
                rix, riy, nix, niy = pt_r[p_t, 0], pt_r[p_t, 1], pt_r[p_t, 2], pt_r[p_t, 3]
                tix, tiy = -niy, nix
                for p in range(m):  # (copied: one set of arrays for the code below)
                    buf_dx[p] = pp_dx[q0 + p]
                    buf_al[p] = pp_al[q0 + p]
                    buf_vn[p] = pp_vn[q0 + p]
                    buf_vt[p] = pp_vt[q0 + p]
            else:
                i = i + 1 if i + 1 < n_p else 0
                rix, riy = arc_a[0, i, 0], arc_a[0, i, 1]
                if (rix - xb) ** 2 + (riy - yb) ** 2 >= s_a2:  # beyond s_a: no partner can overlap
                    continue
                n_j = partners_in_window(arc_b, rix, riy, 0, w_lo, w_hi, reach, buf_j, measure, xa, ya, inv_ra, xb,
                                         yb, inv_rb, tol)
                if n_j < 0:
                    rev = -1
                    if not whole_b:  # the arc facing the point can reach past the window
                        place_arc_at(xb, yb, turn[b, 0], turn[b, 1], table_c, table_s, arc_b, 0, 0, n_p - 1)
                        whole_b = True
                    n_j = partners_on_arc(arc_b, rix, riy, 0, xb, yb, r_b, angle[b], reach, buf_j, measure, xa, ya,
                                          inv_ra, inv_rb, tol)
                if n_j == 0:
                    continue
                nix, niy = chord_normal(arc_a, 0, i, xa, ya)
                tix, tiy = -niy, nix
                vix, viy = point_velocity(vel, spin, a, rix - xa, riy - ya)
                m = 0
                al_sum = 0.0
                vt_sum = 0.0
                for p in range(n_j):
                    j = buf_j[p]
                    rjx, rjy = arc_b[0, j, 0], arc_b[0, j, 1]
                    if normal_pair[j] != c:  # B's point j is the partner of several points of A
                        normal_b[j, 0], normal_b[j, 1] = chord_normal(arc_b, 0, j, xb, yb)
                        normal_pair[j] = c
                    njx, njy = normal_b[j, 0], normal_b[j, 1]
                    dx = point_overlap(measure, rix, riy, nix, niy, rjx, rjy, njx, njy)
                    if dx <= 0.0:
                        continue
                    # dx/ds_A instead of dx: the scale cancels in every weighted mean and
                    # keeps alpha clear of underflow at large exponents
                    al = weight_power(abs(nix * njx + niy * njy) * dx / ds_a, q)
                    if al <= 0.0:
                        continue
                    vjx, vjy = point_velocity(vel, spin, b, rjx - xb, rjy - yb)
                    rvx = vix - vjx
                    rvy = viy - vjy
                    buf_dx[m] = dx
                    buf_al[m] = al
                    buf_vn[m] = rvx * nix + rvy * niy
                    buf_vt[m] = rvx * tix + rvy * tiy
                    al_sum += al
                    vt_sum += al * buf_vt[m]
                    m += 1
                    if rev >= 0:
                        tp_kj[n_tp] = j - w_lo if j >= w_lo else j - w_lo + n_p  # B's order: its window's
                        tp_j[n_tp] = j
                        tp_dx[n_tp] = dx
                        tp_al[n_tp] = al
                        tp_v[n_tp, 0], tp_v[n_tp, 1] = vix, viy
                        n_tp += 1
                if m == 0:
                    continue
            # one tangential spring per (A, i, B), driven by the weighted slip of point i
            vt_i = vt_sum / al_sum
            if old_last == -2:
                old_first, old_last = partner_slots(old_count, old_partner, a, gid[b])
                c_n = damping_n(law, reduced_mass(mass[a], mass[b]))
            slot = recall_in(old_partner, old_point, gid[b], i, a, old_first, old_last)
            xi_old = old_xi[a, slot] if slot >= 0 else 0.0
            xi = xi_old + vt_i * dt_hist
            fn_i = 0.0
            ft_i = 0.0
            u_i = 0.0  # energy ledger sums over the partners
            p_i = 0.0
            w_i = 0.0
            for p in range(m):
                fn = normal_force(law, c_n, buf_dx[p], buf_vn[p])
                ft, _ = tangential_force(law, c_n, fn, xi, buf_vt[p])  # its own Coulomb cap
                fn_i += buf_al[p] * fn
                ft_i += buf_al[p] * ft
                u_i += buf_al[p] * normal_energy(law, buf_dx[p])
                p_i += buf_al[p] * dashpot_power(law, fn, buf_dx[p], buf_vn[p])
                w_i += buf_al[p] * ft * buf_vt[p]
            fn_i /= al_sum
            ft_i /= al_sum
            slides = sliding(law, c_n, fn_i, xi, vt_i)
            _, xi = tangential_force(law, c_n, fn_i, xi, vt_i)  # slip resets the spring
            sum_u += al_sum * tangential_energy(law, xi) + u_i
            sum_p += p_i
            # tangential_loss with the weighted mean of F_t v_t over the partners
            loss = -w_i * dt_hist - al_sum * tangential_energy_change(law, xi_old, xi)
            if slides:
                sum_s += loss
            else:
                sum_r += loss
            if not store(new, a, gid[b], i, xi, al_sum):
                stats[ST_OVERFLOW] += 1
            elif 0 <= slot < 64:
                kept[a] |= np.int64(1) << slot
            fx_i = -fn_i * nix + ft_i * tix
            fy_i = -fn_i * niy + ft_i * tiy
            if log:
                log_contact(sums.contact_log, sums.contact_count, gid[a], gid[b], rix - xa, riy - ya, nix, niy,
                            fn_i, ft_i, al_sum, slides, i)
            sum_al += al_sum
            sum_fx += al_sum * fx_i
            sum_fy += al_sum * fy_i
            sum_mo += al_sum * radius[a] * ft_i  # paper eq. (7): Mo = R_A F_t
            n_contact += 1
            if record:
                point_force[a, i, 0] += fx_i
                point_force[a, i, 1] += fy_i
                point_alpha[a, i] += al_sum
        if rev >= 0 and n_pt + n_tp <= cap_pt and n_pp + n_tp <= cap_pp:
            # B's side, staged: its point pairs by B's point in window order, each one's partners
            # in A's order (a stable insertion sort: a point has few partners)
            for t in range(n_tp):
                u = t
                while u > 0 and tp_kj[tp_ord[u - 1]] > tp_kj[t]:
                    tp_ord[u] = tp_ord[u - 1]
                    u -= 1
                tp_ord[u] = t
            rec_pt0[n_rec] = n_pt
            t = 0
            while t < n_tp:
                j = tp_j[tp_ord[t]]
                rjx, rjy = arc_b[0, j, 0], arc_b[0, j, 1]
                njx, njy = normal_b[j, 0], normal_b[j, 1]
                tjx, tjy = -njy, njx
                vjx, vjy = point_velocity(vel, spin, b, rjx - xb, rjy - yb)
                pt_j[n_pt] = j
                pt_q[n_pt] = n_pp
                pt_r[n_pt, 0], pt_r[n_pt, 1], pt_r[n_pt, 2], pt_r[n_pt, 3] = rjx, rjy, njx, njy
                al_sum = 0.0
                vt_sum = 0.0
                m = 0
                while t < n_tp and tp_j[tp_ord[t]] == j:
                    u = tp_ord[t]
                    rvx = vjx - tp_v[u, 0]  # B's relative velocity, on B's normal
                    rvy = vjy - tp_v[u, 1]
                    pp_dx[n_pp] = tp_dx[u]
                    pp_al[n_pp] = tp_al[u]
                    pp_vn[n_pp] = rvx * njx + rvy * njy
                    pp_vt[n_pp] = rvx * tjx + rvy * tjy
                    al_sum += tp_al[u]
                    vt_sum += tp_al[u] * pp_vt[n_pp]
                    n_pp += 1
                    m += 1
                    t += 1
                pt_m[n_pt] = m
                pt_al[n_pt] = al_sum
                pt_vt[n_pt] = vt_sum
                n_pt += 1
            rec_npt[n_rec] = n_pt - rec_pt0[n_rec]
            stage_of[rev] = n_rec
            n_rec += 1
        if n_contact == 0:
            continue
        share_out(new, a, first, sum_al)
        if log:
            log_normalise(sums.contact_log, sums.contact_count, first_row, sum_al)
        fx = sum_fx / sum_al
        force[a, 0] += fx
        force[a, 1] += sum_fy / sum_al
        torque[a] += sum_mo / sum_al
        note_energy(energy, 0.5, sum_u / sum_al, sum_p / sum_al, sum_r / sum_al, sum_s / sum_al)
        note_seam_work(energy, rows.vel_jump, b, fx)
        contact_points[a] += n_contact
        stats[ST_CONTACTS] += 1
        stats[ST_POINTS] += n_contact
        stats[ST_MAX_POINTS] = max(stats[ST_MAX_POINTS], n_contact)
        if overlap > 0.0:
            note_overlap(stats, overlap, min(radius[a], radius[b]), gid[a])
            if overlap > reach:
                stats[ST_LOST_CENTRE] += 1
    dropped_until(rows.n_own, done, old_count, old_partner, old_point, old_xi, old_weight, new.count, new.partner,
                  new.point, kept, law, energy)


@njit(inline="always")
def dropped_until(end, done, old_count, old_partner, old_point, old_xi, old_weight, new_count, new_partner, new_point,
                  kept, law, energy):
    """The energy of the point springs whose contact ended this step (history.note_dropped),
    for the owned grains done..end-1; returns end. The lists hold each grain's pairs
    together, in grain order, so the pair loop calls it as it reaches a grain's first pair:
    every grain before it is finished, and the last one's slots are still in cache from its
    recalls (a pass of its own after the loop reads every grain's slots again). The sum is
    exact, so the order of the calls changes no bit."""
    for g in range(done, end):
        for s in range(old_count[g]):  # history.note_dropped_kept on the lists' arrays
            partner, point = old_partner[g, s], old_point[g, s]
            if partner < 0 or (s < 64 and (kept[g] >> s) & 1):
                continue
            held = False
            for r in range(new_count[g]):  # history.holds
                if new_partner[g, r] == partner and new_point[g, r] == point:
                    held = True
                    break
            if not held:
                exact_add(energy, EN_SPRINGS_DROPPED, 0.5 * old_weight[g, s] * tangential_energy(law, old_xi[g, s]))
    return end
