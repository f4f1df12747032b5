"""Kernel-level tests of the DCDEM pair force (pdcdem/physics/dcdem.py; the model in docs/model.md).

The kernel is called on two grains, both owned, each the other's only neighbour, and its
sums and spring lists are checked against hand computation on an aligned pair and against
`brute_pair`, an independent numpy re-implementation that tries every point of A against
every point of B (no arcs, no windows), on random pairs.

The aligned pair: equal grains of radius R, A at the origin and B at (2R - delta, 0), both at
angle 0, Np even. Point 0 of A faces point Np/2 of B; theta = 2 pi / Np, c = cos theta,
ds = R theta. For R (1 - c) < delta < 2 R (1 - c) (a small overlap) the point pairs with a
positive overlap are exactly these:
    centre   A0 - B(Np/2):         dx = delta,  |n_A.n_B| = 1
    offsets  A0 - B(Np/2 +- 1):    dx = e_o,    |n_A.n_B| = c
    sides    A(+-1) - B(Np/2):     dx = e_s,    |n_A.n_B| = c
with (chord normals of equi-spaced points are radial) the own, partner and symmetric measures
    own:      e_o = delta - R (1 - c),   e_s = R (1 - c) + delta c
    partner:  e_o = R (1 - c) + delta c, e_s = delta - R (1 - c)
    symmetric e_o = e_s = delta (1 + c) / 2.
The mirror pairs A(+-1) - B(Np/2 -+ 1) have dx = (delta - 2 R (1 - c)) c < 0 in all three, and
every other pair is beyond ds or has dx < 0.
"""
import math
import sys

import numpy as np
import pytest
from helpers import load, run_impact

from pdcdem.contact.law import make_law
from pdcdem.initial import grain_mass
from pdcdem.physics import history
from pdcdem.contact.law import law_array
from pdcdem.physics.bundles import (LOG_WIDTH, ST_CONTACTS, ST_LOST_CENTRE, STATS_SIZE, History, Lists, Rows, Sums,
                                    Surface)
from pdcdem.physics.dcdem import (dcdem_forces, half_arc, partner_window, partners_in_window, partners_on_arc,
                                  point_overlap, search_ranges, trim_window)
from pdcdem.physics.ledger import accumulator
from pdcdem.physics.surface import arc_range, chord_normal, place_surface_points, point_table
from pdcdem.simulation import Simulation

PAPER, PARTNER, SYMMETRIC = 0, 1, 2  # dcdem.MEASURE_*, the order of forces.MEASURES
DS, DS_PLUS_OVERLAP = 0, 1
K_N = 1e6


def law_of(k_n=K_N, e_n=1.0, mu=0.5, k_t=None, ct_ratio=1.0):
    return make_law(k_n, e_n, mu, k_n if k_t is None else k_t, ct_ratio, False)


def run_pair(pos, radius, n_p, angle=(0.0, 0.0), vel=((0.0, 0.0), (0.0, 0.0)), spin=(0.0, 0.0), mass=(1.0, 1.0),
             law=None, q=4.0, measure=SYMMETRIC, candidate=DS, old=None, dt=1e-4, slots=32):
    """One call of the kernel entry (dcdem_forces, plain tuples as the Simulation passes them)
    on grains gid 0 and 1; returns (Sums, the new History)."""
    law = law_of() if law is None else law
    tc, ts = point_table(n_p)
    rows = Rows(n_own=2, pos=np.array(pos, float), vel=np.array(vel, float), angle=np.array(angle, float),
                spin=np.array(spin, float), radius=np.array(radius, float), mass=np.array(mass, float),
                gid=np.array([0, 1], np.int64), vel_jump=np.zeros(2))
    surface = Surface(points=np.zeros((2, n_p, 2)), table_c=tc, table_s=ts, placed=np.zeros(2, np.uint8),
                      weight_exponent=float(q), measure=measure, candidate=candidate)
    lists = Lists(owner=np.array([0, 1], np.int64), index=np.array([1, 0], np.int64),
                  touching=np.zeros(2, np.int64), slot=np.zeros(0, np.int32), kept=np.zeros(0, np.int32),
                  damping=np.zeros(0))
    old = history.empty(2, slots) if old is None else old
    new = history.empty(2, slots)
    sums = Sums(force=np.zeros((2, 2)), torque=np.zeros(2), contact_points=np.zeros(2, np.int64),
                point_force=np.zeros((2, n_p, 2)), point_alpha=np.zeros((2, n_p)), wall_force=np.zeros((0, 2)),
                wall_sum=np.zeros((0, 70), np.int64), stats=np.zeros(STATS_SIZE), energy=accumulator(), contact_log=np.zeros((0, LOG_WIDTH)),
                contact_count=np.zeros(1, np.int64))
    dcdem_forces(tuple(rows), tuple(surface), tuple(lists), law_array(law), old, new, float(dt), tuple(sums))
    return sums, History(*new)


def slots_of(h, a):
    """Grain a's springs in the new lists: {point: (partner, xi, weight)}; fails on a repeat."""
    out = {}
    for s in range(h.count[a]):
        i = int(h.point[a, s])
        assert i not in out, f"two springs for point {i} of grain {a}"
        out[i] = (int(h.partner[a, s]), float(h.xi[a, s]), float(h.weight[a, s]))
    return out


# ---------------------------------------------------------------- numpy re-implementation

def surface_points(pos, radius, angle, n_p):
    th = angle + 2 * np.pi * np.arange(n_p) / n_p
    return np.asarray(pos, float) + radius * np.c_[np.cos(th), np.sin(th)]


def chord_normals(p):
    t = np.roll(p, -1, 0) - np.roll(p, 1, 0)
    n = np.c_[t[:, 1], -t[:, 0]]
    return n / np.linalg.norm(n, axis=1)[:, None]


def coulomb(law, c_t, fn, xi, vt):
    """(F_t, xi after a slip reset): the stick spring k_t xi + C_t v_t capped at mu |F_n|."""
    trial = law.k_t * xi + c_t * vt
    cap = law.mu * abs(fn)
    if abs(trial) > cap:
        return -math.copysign(cap, trial), math.copysign(cap / law.k_t, trial)
    return -trial, xi


def brute_pair(a, b, pos, radius, angle, vel, spin, mass, n_p, law, q=4.0, measure=SYMMETRIC, candidate=DS,
               dt=1e-4, xi_old=None):
    """Force and moment on grain a from b, every point of a against every point of b.
    Returns (F (2,), Mo, {i: (alpha_A^i, F_A^i, xi_i)})."""
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    xi_old = xi_old or {}
    pa = surface_points(pos[a], radius[a], angle[a], n_p)
    pb = surface_points(pos[b], radius[b], angle[b], n_p)
    na, nb = chord_normals(pa), chord_normals(pb)
    ra, rb = pa - pos[a], pb - pos[b]
    va = vel[a] + spin[a] * np.c_[-ra[:, 1], ra[:, 0]]
    vb = vel[b] + spin[b] * np.c_[-rb[:, 1], rb[:, 0]]
    ds = 2 * np.pi * radius[a] / n_p
    overlap = radius[a] + radius[b] - np.linalg.norm(pos[b] - pos[a])
    reach = ds + (overlap if candidate == DS_PLUS_OVERLAP and overlap > 0 else 0.0)
    c_n = law.beta_n * math.sqrt(mass[a] * mass[b] / (mass[a] + mass[b]) * law.k_n)
    c_t = law.ct_ratio * c_n
    w_sum, f_sum, mo_sum, points = 0.0, np.zeros(2), 0.0, {}
    for i in range(n_p):
        n_i = na[i]
        t_i = np.array([-n_i[1], n_i[0]])
        cand = np.flatnonzero(np.sum((pa[i] - pb) ** 2, axis=1) < reach * reach)
        own = (pa[i] - pb[cand]) @ n_i
        partner = np.sum((pb[cand] - pa[i]) * nb[cand], axis=1)
        dx = (own, partner, 0.5 * (own + partner))[measure]
        al = (np.abs(nb[cand] @ n_i) * np.maximum(dx, 0.0) / ds) ** q
        keep = (dx > 0) & (al > 0)
        if not keep.any():
            continue
        cand, dx, al = cand[keep], dx[keep], al[keep]
        rv = va[i] - vb[cand]
        vn, vt = rv @ n_i, rv @ t_i
        vt_i = al @ vt / al.sum()
        xi = xi_old.get(i, 0.0) + vt_i * dt
        fn = law.k_n * dx + c_n * vn
        ft = np.array([coulomb(law, c_t, f, xi, v)[0] for f, v in zip(fn, vt)])  # a cap per partner
        fn_i, ft_i = al @ fn / al.sum(), al @ ft / al.sum()
        _, xi = coulomb(law, c_t, fn_i, xi, vt_i)
        f_i = -fn_i * n_i + ft_i * t_i
        points[i] = (al.sum(), f_i, xi)
        w_sum += al.sum()
        f_sum += al.sum() * f_i
        mo_sum += al.sum() * radius[a] * ft_i
    if not points:
        return np.zeros(2), 0.0, points
    return f_sum / w_sum, mo_sum / w_sum, points


def random_pair(rng, n_p, equal=False, overlap_ds=(0.05, 0.5)):
    """Two grains at rest with a small overlap (a fraction of A's point spacing), a random
    line of centres and random angles."""
    r_a = rng.uniform(0.5, 2.0)
    r_b = r_a if equal else rng.uniform(0.5, 2.0)
    ds = 2 * np.pi * min(r_a, r_b) / n_p
    d = r_a + r_b - rng.uniform(*overlap_ds) * ds
    phi = rng.uniform(-np.pi, np.pi)
    pos = np.array([[0.1, -0.2], [0.1 + d * np.cos(phi), -0.2 + d * np.sin(phi)]])
    return pos, np.array([r_a, r_b]), rng.uniform(-np.pi, np.pi, 2)


def aligned(n_p, delta_fraction, R=0.05):
    """The aligned pair of the module docstring: delta = delta_fraction R (1 - c)."""
    c = math.cos(2 * math.pi / n_p)
    delta = delta_fraction * R * (1 - c)
    return np.array([[0.0, 0.0], [2 * R - delta, 0.0]]), np.array([R, R]), delta, c


def aligned_force(R, n_p, delta, e_o, e_s, q=4.0, k=K_N):
    """Hand computation of the aligned pair's force on A (along x; F_y = 0 at rest), with the
    point weights: returns (F_x, alpha_A^0, alpha_A^(+-1), F_n at point 0)."""
    c, ds = math.cos(2 * math.pi / n_p), 2 * math.pi * R / n_p
    al_c, al_o, al_s = (delta / ds) ** q, (c * e_o / ds) ** q, (c * e_s / ds) ** q
    al_0 = al_c + 2 * al_o                      # point 0: the centre and both offsets
    fn_0 = k * (al_c * delta + 2 * al_o * e_o) / al_0
    # points +-1: F_n = k e_s along -n = -(c, +-s); their y parts cancel
    f_x = -(al_0 * fn_0 + 2 * al_s * k * e_s * c) / (al_0 + 2 * al_s)
    return f_x, al_0, al_s, fn_0


# ---------------------------------------------------------------- 1. static pairs

def test_aligned_pair_weights_and_means_by_hand():
    """Weights alpha = (|n_A.n_B| dx/ds)^q, the alpha-weighted mean over partners per point,
    then over A's points (paper eq. 5), on the aligned pair, every number by hand."""
    R, n_p = 0.05, 50
    pos, radius, delta, c = aligned(n_p, 1.5, R)
    e = delta * (1 + c) / 2
    sums, new = run_pair(pos, radius, n_p)
    f_x, al_0, al_s, fn_0 = aligned_force(R, n_p, delta, e, e)
    assert sums.force[0, 0] == pytest.approx(f_x, rel=1e-12)
    assert abs(sums.force[0, 1]) < 1e-12 * abs(f_x)
    assert sums.torque[0] == 0.0  # at rest: no slip, no tangential force
    # the weighted mean sits below k delta: the offsets carry smaller overlaps
    assert 0.8 * K_N * delta < -f_x < K_N * delta
    # per point: A's points 0 and +-1 only, with their weights and forces
    assert np.flatnonzero(sums.point_alpha[0]).tolist() == [0, 1, n_p - 1]
    assert sums.point_alpha[0, 0] == pytest.approx(al_0, rel=1e-12)
    assert sums.point_alpha[0, 1] == pytest.approx(al_s, rel=1e-12)
    assert sums.point_alpha[0, n_p - 1] == pytest.approx(al_s, rel=1e-12)
    assert sums.point_force[0, 0] == pytest.approx([-fn_0, 0.0], rel=1e-12, abs=1e-12 * fn_0)
    s = math.sin(2 * math.pi / n_p)
    assert sums.point_force[0, 1] == pytest.approx([-K_N * e * c, -K_N * e * s], rel=1e-12)
    assert sums.point_force[0, n_p - 1] == pytest.approx([-K_N * e * c, K_N * e * s], rel=1e-12)
    assert sums.contact_points.tolist() == [3, 3]
    assert sums.stats[ST_CONTACTS] == 2  # A from B and B from A
    # one spring per contacting point, weighted by its share alpha_A^i / sum alpha_A
    springs = slots_of(new, 0)
    w = al_0 + 2 * al_s
    assert sorted(springs) == [0, 1, n_p - 1]
    assert springs[0] == pytest.approx((1, 0.0, al_0 / w), rel=1e-12)
    assert springs[1] == pytest.approx((1, 0.0, al_s / w), rel=1e-12)
    assert springs[n_p - 1] == pytest.approx((1, 0.0, al_s / w), rel=1e-12)
    assert sorted(slots_of(new, 1)) == [n_p // 2 - 1, n_p // 2, n_p // 2 + 1]
    # symmetric configuration: B's force is A's, opposite
    assert sums.force[1] == pytest.approx(-sums.force[0], rel=1e-12, abs=1e-12 * abs(f_x))


@pytest.mark.parametrize("n_p", [20, 50, 150, 300])
def test_static_pairs_match_the_brute_force(n_p):
    """Random static pairs with a small overlap (equal and unequal radii, random angles and
    line of centres): force, per-point weights and forces, and spring slots of both grains
    as the brute force gives them."""
    rng = np.random.default_rng(n_p)
    law = law_of(e_n=0.5)  # damping on: at rest it must not act
    checked = 0
    for case in range(6):
        pos, radius, angle = random_pair(rng, n_p, equal=case % 2 == 0)
        mass = (2.0, 3.0)
        sums, new = run_pair(pos, radius, n_p, angle=angle, mass=mass, law=law)
        for a, b in ((0, 1), (1, 0)):
            f, mo, points = brute_pair(a, b, pos, radius, angle, np.zeros((2, 2)), (0.0, 0.0), mass, n_p, law)
            assert points, "no contact: the configuration does not test anything"
            scale = np.linalg.norm(f)
            assert sums.force[a] == pytest.approx(f, rel=1e-9, abs=1e-9 * scale)
            assert sums.torque[a] == pytest.approx(mo, abs=1e-9 * scale * radius[a])
            assert np.flatnonzero(sums.point_alpha[a]).tolist() == sorted(points)
            w = sum(p[0] for p in points.values())
            springs = slots_of(new, a)
            assert sorted(springs) == sorted(points)
            for i, (al_i, f_i, xi_i) in points.items():
                assert sums.point_alpha[a, i] == pytest.approx(al_i, rel=1e-9)
                assert sums.point_force[a, i] == pytest.approx(f_i, rel=1e-9, abs=1e-9 * scale)
                assert springs[i] == pytest.approx((b, xi_i, al_i / w), rel=1e-9, abs=1e-15)
            assert sums.contact_points[a] == len(points)
            checked += 1
    assert checked == 12


def test_pair_force_asymmetry_present_and_absent():
    """A computes its force from its own points: for a generic pair F_AB + F_BA != 0 (and the
    brute force agrees on both), for a pair symmetric under the point reflection through its
    midpoint (equal radii, B turned by pi from A) F_BA = -F_AB to round-off."""
    n_p, law = 50, law_of()
    rng = np.random.default_rng(17)
    for case in range(8):  # equal and unequal radii: 1e-5 to 0.3 of the force
        pos, radius, angle = random_pair(rng, n_p, equal=case % 2 == 0, overlap_ds=(0.2, 0.4))
        sums, _ = run_pair(pos, radius, n_p, angle=angle, law=law)
        f_ab = brute_pair(0, 1, pos, radius, angle, np.zeros((2, 2)), (0, 0), (1, 1), n_p, law)[0]
        f_ba = brute_pair(1, 0, pos, radius, angle, np.zeros((2, 2)), (0, 0), (1, 1), n_p, law)[0]
        asym = np.linalg.norm(sums.force[0] + sums.force[1])
        assert asym > 1e-6 * np.linalg.norm(sums.force[0])
        assert asym == pytest.approx(np.linalg.norm(f_ab + f_ba), rel=1e-4)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        r = rng.uniform(0.5, 2)
        mid, phi, turn = rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        e = 0.5 * (2 * r - 0.3 * 2 * np.pi * r / n_p) * np.array([np.cos(phi), np.sin(phi)])
        sums, _ = run_pair([mid - e, mid + e], [r, r], n_p, angle=(turn, turn + np.pi), law=law)
        f = np.linalg.norm(sums.force[0])
        assert f > 0
        assert np.linalg.norm(sums.force[0] + sums.force[1]) < 1e-12 * f


# ---------------------------------------------------------------- 2. friction, spring history

def test_per_partner_coulomb_cap_and_one_spring_per_point():
    """A slides along B (A moves at +v along y, no damping, mu small): every point-pair force
    sits at its own cap mu F_n^ij, so F_t^i = -mu F_n^i, and each point's spring is reset to
    the cap mu F_n^i / k_t. The new lists hold one slot per contacting point, (B's gid, i)."""
    R, n_p, mu, v, dt = 0.05, 50, 0.01, 0.1, 1e-4
    pos, radius, delta, c = aligned(n_p, 1.5, R)
    e = delta * (1 + c) / 2
    law = law_of(mu=mu)  # e_n = 1: no dashpots
    assert K_N * v * c * dt > mu * K_N * delta  # the slip of one step exceeds every cap
    sums, new = run_pair(pos, radius, n_p, vel=((0.0, v), (0.0, 0.0)), law=law, dt=dt)
    _, al_0, al_s, fn_0 = aligned_force(R, n_p, delta, e, e)
    w = al_0 + 2 * al_s
    f_x = -(al_0 * fn_0 + 2 * al_s * K_N * e * c) / w
    assert sums.force[0] == pytest.approx([f_x, mu * f_x], rel=1e-12)
    # paper eq. (7): Mo = R_A F_t, averaged like the force
    assert sums.torque[0] == pytest.approx(-mu * R * (al_0 * fn_0 + 2 * al_s * K_N * e) / w, rel=1e-12)
    for g, partner, points in ((0, 1, (n_p - 1, 0, 1)), (1, 0, (n_p // 2 - 1, n_p // 2, n_p // 2 + 1))):
        assert new.count[g] == 3
        springs = slots_of(new, g)
        assert sorted(springs) == sorted(points)
        centre, side = points[1], points[0]
        assert springs[centre] == pytest.approx((partner, mu * fn_0 / K_N, al_0 / w), rel=1e-12)
        assert springs[side] == pytest.approx((partner, mu * e, al_s / w), rel=1e-12)
        assert springs[points[2]] == pytest.approx(springs[side], rel=1e-12)
    # B sees the same contact mirrored
    assert sums.force[1] == pytest.approx(-sums.force[0], rel=1e-12)
    assert sums.torque[1] == pytest.approx(sums.torque[0], rel=1e-12)


@pytest.mark.parametrize("reset", [False, True])
def test_coulomb_cap_is_per_partner_and_history_is_per_point_and_partner(reset):
    """An old spring xi_0 on (A, point 0, B), at rest, with the paper's overlap measure (its
    offsets' overlap e_o = delta / 3 is far below the centre's delta, so their caps differ).
    k_t xi_0 lies between the offsets' cap mu k e_o and the centre's mu k delta: the centre
    pair keeps -k_t xi_0, the offsets are capped at -mu k e_o, and F_t^0 is their
    alpha-weighted mean, not what a cap on the point's mean force mu F_n^0 gives. Below the
    point's cap (reset False) the spring keeps xi_0; above it (True) it is reset to
    mu F_n^0 / k_t. Springs of A with another partner (gid 7) or at a point out of contact
    are not recalled and not kept."""
    R, n_p, mu = 0.05, 50, 0.2
    pos, radius, delta, c = aligned(n_p, 1.5, R)
    e_o, e_s = delta - R * (1 - c), R * (1 - c) + delta * c
    law = law_of(mu=mu)
    _, al_0, al_s, fn_0 = aligned_force(R, n_p, delta, e_o, e_s)
    cap_0 = mu * fn_0 / K_N  # the point's cap, as a stretch
    xi_0 = 0.5 * (cap_0 + mu * delta) if reset else 0.9 * cap_0
    assert mu * e_o < xi_0 < mu * delta and (xi_0 > cap_0) == reset
    old = history.empty(2, 32)
    for partner, point, xi in [(7, 1, 5.0), (1, 0, xi_0), (7, 0, -3.0), (1, 5, 2.0)]:
        history.store(History(*old), 0, partner, point, xi, 1.0)
    assert old[0][0] == 4
    sums, new = run_pair(pos, radius, n_p, law=law, old=old, measure=PAPER)
    ds = 2 * math.pi * R / n_p
    al_c, al_o = (delta / ds) ** 4, (c * e_o / ds) ** 4
    ft_0 = (al_c * (-K_N * xi_0) + 2 * al_o * (-mu * K_N * e_o)) / al_0
    w = al_0 + 2 * al_s
    assert sums.force[0, 1] == pytest.approx(al_0 * ft_0 / w, rel=1e-12)
    assert sums.torque[0] == pytest.approx(R * al_0 * ft_0 / w, rel=1e-12)
    # a cap on the point's mean force would give -min(k_t xi_0, mu F_n^0)
    assert abs(ft_0 + min(K_N * xi_0, mu * fn_0)) > 3e-3 * abs(ft_0)
    springs = slots_of(new, 0)
    assert sorted(springs) == [0, 1, n_p - 1]
    assert springs[0] == pytest.approx((1, cap_0 if reset else xi_0, al_0 / w), rel=1e-12)
    assert springs[1][:2] == (1, 0.0) and springs[n_p - 1][:2] == (1, 0.0)  # gid 7's springs not read


@pytest.mark.parametrize("n_p", [30, 90])
def test_moving_pairs_with_friction_and_old_springs_match_the_brute_force(n_p):
    """Random pairs of unequal grains in relative motion and spin, with damping (e_n = 0.6),
    friction and last step's springs on some points (others to be created, one of another
    partner): force, moment R_A F_t, and every new spring's (partner, point, xi, weight) as
    the brute force gives them; both sticking and sliding springs occur."""
    rng = np.random.default_rng(40 + n_p)
    law = law_of(e_n=0.6, mu=0.3, k_t=0.7 * K_N, ct_ratio=0.8)
    dt, slid, stuck = 2e-5, 0, 0
    for case in range(6):
        pos, radius, angle = random_pair(rng, n_p, overlap_ds=(0.1, 0.6))
        vel, spin, mass = rng.normal(0, 0.5, (2, 2)), rng.normal(0, 5, 2), rng.uniform(1, 3, 2)
        # springs from last step: every other point of A in contact, some beyond their cap, and one for gid 7
        first = brute_pair(0, 1, pos, radius, angle, vel, spin, mass, n_p, law, dt=dt)[2]
        overlap = radius.sum() - np.linalg.norm(pos[1] - pos[0])
        cap = law.mu * K_N * overlap / law.k_t  # about the cap of the deepest point, as a stretch
        xi_old = {i: rng.uniform(-1.5, 1.5) * cap for i in list(first)[::2]}
        old = history.empty(2, 32)
        for i, xi in xi_old.items():
            history.store(History(*old), 0, 1, i, xi, 1.0)
        history.store(History(*old), 0, 7, list(first)[-1], 1.0, 1.0)
        sums, new = run_pair(pos, radius, n_p, angle=angle, vel=vel, spin=spin, mass=mass, law=law, old=old, dt=dt)
        for a, b, xis in ((0, 1, xi_old), (1, 0, {})):
            f, mo, points = brute_pair(a, b, pos, radius, angle, vel, spin, mass, n_p, law, dt=dt, xi_old=xis)
            scale = np.linalg.norm(f)
            assert sums.force[a] == pytest.approx(f, rel=1e-9, abs=1e-9 * scale)
            assert sums.torque[a] == pytest.approx(mo, rel=1e-9, abs=1e-9 * scale * radius[a])
            w = sum(p[0] for p in points.values())
            springs = slots_of(new, a)
            assert sorted(springs) == sorted(points)
            for i, (al_i, _, xi_i) in points.items():
                assert springs[i] == pytest.approx((b, xi_i, al_i / w), rel=1e-9, abs=1e-15)
                fn_i = -sums.point_force[a, i] @ chord_normals(surface_points(pos[a], radius[a], angle[a], n_p))[i]
                at_cap = abs(abs(xi_i) * law.k_t - law.mu * fn_i) < 1e-9 * law.mu * fn_i
                slid += at_cap
                stuck += not at_cap
    assert slid >= 3 and stuck >= 3


def run_rows(pos, radius, angle, vel, spin, mass, gid, n_own, owner, index, n_p, law, old, dt):
    """One call of dcdem_forces on the rows given (the first n_own owned, the rest halo rows),
    with the contact log; returns (Sums, the new History)."""
    tc, ts = point_table(n_p)
    n = len(pos)
    rows = Rows(n_own=n_own, pos=np.array(pos, float), vel=np.array(vel, float), angle=np.array(angle, float),
                spin=np.array(spin, float), radius=np.array(radius, float), mass=np.array(mass, float),
                gid=np.array(gid, np.int64), vel_jump=np.zeros(n))
    surface = Surface(points=np.zeros((n, n_p, 2)), table_c=tc, table_s=ts, placed=np.zeros(n, np.uint8),
                      weight_exponent=4.0, measure=SYMMETRIC, candidate=DS)
    lists = Lists(owner=np.array(owner, np.int64), index=np.array(index, np.int64),
                  touching=np.zeros(len(index), np.int64), slot=np.zeros(0, np.int32), kept=np.zeros(0, np.int32),
                  damping=np.zeros(0))
    new = history.empty(n_own, old[1].shape[1])
    sums = Sums(force=np.zeros((n_own, 2)), torque=np.zeros(n_own), contact_points=np.zeros(n_own, np.int64),
                point_force=np.zeros((n_own, n_p, 2)), point_alpha=np.zeros((n_own, n_p)),
                wall_force=np.zeros((0, 2)), wall_sum=np.zeros((0, 70), np.int64), stats=np.zeros(STATS_SIZE),
                energy=accumulator(), contact_log=np.zeros((64, LOG_WIDTH)), contact_count=np.zeros(1, np.int64))
    dcdem_forces(tuple(rows), tuple(surface), tuple(lists), law_array(law), old, new, float(dt), tuple(sums))
    return sums, History(*new)


def test_both_sides_in_one_pass_have_the_separate_passes_bits():
    """Equal grains, symmetric measure: B's side of a pair, staged by A's pass and replayed at
    B's entry, has the bits of B's own pass (B's entry naming a halo copy of A, for which A's
    pass stages nothing): forces, moments, ledger, springs, point forces and contact log, with
    motion, damping, friction (sticking and sliding) and old springs on both grains."""
    rng = np.random.default_rng(13)
    law = law_of(e_n=0.6, mu=0.3, k_t=0.7 * K_N, ct_ratio=0.8)
    n_p, dt = 90, 2e-5
    for case in range(8):
        pos, radius, angle = random_pair(rng, n_p, equal=True, overlap_ds=(0.1, 0.6))
        vel, spin, mass = rng.normal(0, 0.5, (2, 2)), rng.normal(0, 5, 2), np.full(2, rng.uniform(1, 3))
        cap = law.mu * K_N * (radius.sum() - np.linalg.norm(pos[1] - pos[0])) / law.k_t
        old = history.empty(2, 32)
        for g in (0, 1):
            for i in rng.choice(n_p, 40, replace=False):
                history.store(History(*old), g, 1 - g, int(i), rng.uniform(-1.5, 1.5) * cap, 1.0)
        one = run_rows(pos, radius, angle, vel, spin, mass, [0, 1], 2, [0, 1], [1, 0], n_p, law, old, dt)
        r3 = [0, 1, 0]  # row 2: a halo copy of A (gid 0), which B's entry names
        two = run_rows(pos[r3], radius[r3], angle[r3], vel[r3], spin[r3], mass[r3], [0, 1, 0], 2, [0, 1], [1, 2],
                       n_p, law, old, dt)
        assert one[0].contact_count[0] > 0 and one[0].contact_points[1] > 0
        for x, y in zip(list(one[0]) + list(one[1]), list(two[0]) + list(two[1])):
            assert np.array_equal(x, y)


# ---------------------------------------------------------------- 3. partner search

def test_partner_window_against_brute_force():
    """For random pairs (Np 7..400, radii 0.2..2, gaps and overlaps, both candidate radii)
    and every point i of A: the window search gives the points of B within the reach of
    r_A^i in index order from the window's start, with two points to spare at each end, and
    where it declines (-1) the per-point arc gives the same set."""
    out = np.empty(400, np.int64)
    windows = found = declined = 0
    for seed in range(300):
        rng = np.random.default_rng(1000 + seed)
        n_p = int(rng.integers(7, 401))
        r = rng.uniform(0.2, 2.0, 2)
        ds = 2 * np.pi * r[0] / n_p
        overlap = rng.uniform(-1.2 * ds, 0.3 * r.min())
        reach = ds + (max(overlap, 0.0) if rng.random() < 0.5 else 0.0)
        d = r.sum() - overlap
        phi = rng.uniform(-np.pi, np.pi)
        pos = np.array([[0.3, 0.7], [0.3 + d * np.cos(phi), 0.7 + d * np.sin(phi)]])
        angle = rng.uniform(-10, 10, 2)
        points = np.zeros((2, n_p, 2))
        place_surface_points(pos, angle, r, 2, points)
        ex, ey = pos[0] - pos[1]
        lo, hi = partner_window(d, ex, ey, r[0], r[1], angle[1], reach, n_p)
        windows += hi >= lo
        for i in range(n_p):
            rix, riy = points[0, i]
            dist2 = (rix - points[1, :, 0]) ** 2 + (riy - points[1, :, 1]) ** 2
            brute = np.flatnonzero(dist2 < reach * reach)
            # tol = inf: the overlap bound keeps every candidate (it is tested below)
            m = partners_in_window(points, rix, riy, 1, lo, hi, reach, out, SYMMETRIC, pos[0, 0], pos[0, 1],
                                   1 / r[0], pos[1, 0], pos[1, 1], 1 / r[1], np.inf)
            if m >= 0:
                expected = sorted(brute, key=lambda j: (j - lo) % n_p)
                assert out[:m].tolist() == expected, (seed, i)
                found += m > 0
                # a partner lies strictly inside the arc whose outward-rounded ends the window
                # widens by one point each side for round-off: two points to spare at each end
                if m:
                    assert (expected[0] - lo) % n_p >= 2 and (hi - lo) - (expected[-1] - lo) % n_p >= 2, (seed, i)
            else:
                declined += 1
                m = partners_on_arc(points, rix, riy, 1, pos[1, 0], pos[1, 1], r[1], angle[1], reach, out, SYMMETRIC,
                                    pos[0, 0], pos[0, 1], 1 / r[0], 1 / r[1], np.inf)
                assert sorted(out[:m].tolist()) == brute.tolist(), (seed, i)
                # the arc's partners are consecutive points of B
                assert m == 0 or all((out[k + 1] - out[k]) % n_p == 1 for k in range(m - 1))
    # both paths were exercised on many points
    assert windows > 150 and found > 1000 and declined > 1000


def kernel_point_pairs(pos, r, angle, points, n_p, reach, measure):
    """The point pairs (i, j) with dx > 0 the kernel evaluates for A = 0, B = 1, in its order:
    its search ranges (search_ranges), the window or per-point arc search with the overlap
    bound, then the overlap itself."""
    out = np.empty(n_p, np.int64)
    d = float(np.hypot(*(pos[1] - pos[0])))
    found, k_lo, k_hi, w_lo, w_hi, tol, s_a2, s_b2 = search_ranges(pos[0, 0], pos[0, 1], pos[1, 0], pos[1, 1], r[0],
                                                                   r[1], angle[0], angle[1], d, reach, measure, n_p)
    pairs = []
    if not found:
        return pairs
    if w_hi >= w_lo and s_b2 < np.inf:  # the kernel trims B's window to s_b
        w_lo, w_hi = w_lo % n_p, w_hi + w_lo % n_p - w_lo
        w_lo, w_hi = trim_window(points, 1, w_lo, w_hi, pos[0, 0], pos[0, 1], s_b2)
        if w_hi < w_lo:
            return pairs
    for k in range(k_lo, k_hi + 1):
        i = k % n_p
        rix, riy = points[0, i]
        if (rix - pos[1, 0]) ** 2 + (riy - pos[1, 1]) ** 2 >= s_a2:  # the kernel's skip of points beyond s_a
            continue
        args = (measure, pos[0, 0], pos[0, 1], 1 / r[0])
        m = partners_in_window(points, rix, riy, 1, w_lo, w_hi, reach, out, *args, pos[1, 0], pos[1, 1], 1 / r[1], tol)
        if m < 0:
            m = partners_on_arc(points, rix, riy, 1, pos[1, 0], pos[1, 1], r[1], angle[1], reach, out, *args, 1 / r[1],
                                tol)
        pairs += [(i, int(j)) for j in out[:m] if overlap_of(points, pos, i, int(j), measure) > 0.0]
    return pairs


def overlap_of(points, pos, i, j, measure):
    nix, niy = chord_normal(points, 0, i, pos[0, 0], pos[0, 1])
    njx, njy = chord_normal(points, 1, j, pos[1, 0], pos[1, 1])
    return point_overlap(measure, points[0, i, 0], points[0, i, 1], nix, niy, points[1, j, 0], points[1, j, 1], njx, njy)


@pytest.mark.parametrize("measure", [PAPER, PARTNER, SYMMETRIC])
def test_search_bound_keeps_every_overlapping_point_pair_in_order(measure):
    """The kernel narrows A's arc and B's window to where a point pair can overlap and drops
    candidates whose overlap bound is not positive (dcdem.search_ranges, overlap_bound). On
    random pairs (radii 0.3..2, Np 7..400, overlaps up to 0.2 R_min and gaps up to 1.5 ds,
    both candidate radii, grains up to 10 m from the origin, angles up to 1e3 rad) it must
    evaluate exactly the point pairs within the reach with dx > 0 that every point of A
    against every point of B gives, each point i's partners in the order of the reach's own
    window and the points i in the order of the reach's own arc (so every sum adds up in the
    order it did without the bound: the same bits); and it must search fewer points."""
    searched = plain = overlapping = 0
    for seed in range(250):
        rng = np.random.default_rng(7000 + 31 * measure + seed)
        n_p = int(rng.choice([7, 12, 16, 30, 90, 300, int(rng.integers(7, 401))]))
        r = rng.uniform(0.3, 2.0, 2)
        ds = 2 * np.pi * r[0] / n_p
        overlap = rng.uniform(-1.5 * ds, 0.2 * r.min()) if seed % 4 else rng.uniform(0.0, 0.2 * r.min())
        candidate = DS_PLUS_OVERLAP if seed % 2 else DS
        reach = ds + (overlap if candidate == DS_PLUS_OVERLAP and overlap > 0 else 0.0)
        d = r.sum() - overlap
        phi = rng.uniform(-np.pi, np.pi)
        x0 = rng.uniform(-10, 10, 2)
        pos = np.array([x0, x0 + d * np.array([np.cos(phi), np.sin(phi)])])
        angle = rng.uniform(-1e3, 1e3, 2) if seed % 3 == 0 else rng.uniform(-np.pi, np.pi, 2)
        points = np.zeros((2, n_p, 2))
        place_surface_points(pos, angle, r, 2, points)
        d = float(np.hypot(*(pos[1] - pos[0])))
        # every point of A against every point of B (the distances as arrays: the same two
        # squares and one sum per pair as a scalar loop, without its Np^2 Python steps)
        dist2 = ((points[0][:, None, :] - points[1][None, :, :]) ** 2).sum(axis=-1)
        brute = [(int(i), int(j)) for i, j in zip(*np.nonzero(dist2 < reach * reach))
                 if overlap_of(points, pos, int(i), int(j), measure) > 0]
        got = kernel_point_pairs(pos, r, angle, points, n_p, reach, measure)
        assert sorted(got) == sorted(brute), (seed, n_p, overlap / r.min())
        if brute:
            # the search without the bound: the reach's arc and window, every candidate kept
            psi = half_arc(r[0], d, r[1] + reach)
            k_lo, k_hi = arc_range(math.atan2(pos[1, 1] - pos[0, 1], pos[1, 0] - pos[0, 0]), psi, angle[0], n_p)
            w_lo, w_hi = partner_window(d, *(pos[0] - pos[1]), r[0], r[1], angle[1], reach, n_p)
            plain_pairs, out = [], np.empty(n_p, np.int64)
            for k in range(k_lo, k_hi + 1):
                i = k % n_p
                rix, riy = points[0, i]
                args = (measure, pos[0, 0], pos[0, 1], 1 / r[0])
                m = partners_in_window(points, rix, riy, 1, w_lo, w_hi, reach, out, *args, pos[1, 0], pos[1, 1],
                                       1 / r[1], np.inf)
                if m < 0:
                    m = partners_on_arc(points, rix, riy, 1, pos[1, 0], pos[1, 1], r[1], angle[1], reach, out, *args,
                                        1 / r[1], np.inf)
                plain_pairs += [(i, int(j)) for j in out[:m] if overlap_of(points, pos, i, int(j), measure) > 0.0]
            assert got == plain_pairs, seed
            overlapping += 1
            found, k0, k1, v0, v1, _, _, _ = search_ranges(pos[0, 0], pos[0, 1], pos[1, 0], pos[1, 1], r[0], r[1], angle[0],
                                                      angle[1], d, reach, measure, n_p)
            searched += (k1 - k0 + 1) * max(v1 - v0 + 1, 1)
            plain += (k_hi - k_lo + 1) * max(w_hi - w_lo + 1, 1)
    assert overlapping > 120
    assert searched < plain  # the bound narrows the search


@pytest.mark.parametrize("candidate", [DS, DS_PLUS_OVERLAP])
@pytest.mark.parametrize("measure", [PAPER, PARTNER, SYMMETRIC])
def test_deep_unequal_pairs_match_the_brute_force(measure, candidate):
    """The whole kernel on random unequal pairs overlapping by up to 0.2 R_min, every measure
    and candidate radius: force, moment, the points in contact and their springs as the
    brute force (every point of A against every point of B) gives them."""
    rng = np.random.default_rng(50 + 3 * measure + candidate)
    law = law_of(e_n=0.5)
    checked = 0
    for case in range(8):
        n_p = int(rng.choice([16, 30, 90, 300]))
        r = rng.uniform(0.5, 2.0, 2)
        d = r.sum() - rng.uniform(0.01, 0.2) * r.min()
        phi = rng.uniform(-np.pi, np.pi)
        pos = np.array([[1.5, -3.0], [1.5 + d * np.cos(phi), -3.0 + d * np.sin(phi)]])
        angle = rng.uniform(-np.pi, np.pi, 2)
        vel, spin, mass = rng.normal(0, 0.1, (2, 2)), rng.normal(0, 1.0, 2), (2.0, 3.0)
        sums, new = run_pair(pos, r, n_p, angle=angle, vel=vel, spin=spin, mass=mass, law=law, measure=measure,
                             candidate=candidate, slots=n_p)
        for a, b in ((0, 1), (1, 0)):
            f, mo, points = brute_pair(a, b, pos, r, angle, vel, spin, mass, n_p, law, measure=measure,
                                       candidate=candidate)
            if not points:
                assert sums.contact_points[a] == 0 and not sums.force[a].any()
                continue
            scale = np.linalg.norm(f)
            assert sums.force[a] == pytest.approx(f, rel=1e-9, abs=1e-9 * scale)
            assert sums.torque[a] == pytest.approx(mo, abs=1e-9 * scale * r[a])
            assert sorted(slots_of(new, a)) == sorted(points)
            assert sums.contact_points[a] == len(points)
            checked += 1
    assert checked >= 12


# ---------------------------------------------------------------- 4. variants

def test_candidate_radius_ds_plus_overlap_keeps_the_contact_centre():
    """Overlap 1.5 ds: with the candidate radius ds the aligned centre points (a distance
    delta apart) are no partners, the pair counts as a lost centre and its force drops to
    about half of k delta; with ds + overlap the centre is found again."""
    R, n_p = 0.05, 50
    ds = 2 * math.pi * R / n_p
    delta = 1.5 * ds
    pos = np.array([[0.0, 0.0], [2 * R - delta, 0.0]])
    radius = np.array([R, R])
    law = law_of()
    res = {}
    for cand in (DS, DS_PLUS_OVERLAP):
        sums, _ = run_pair(pos, radius, n_p, law=law, candidate=cand)
        f, _, points = brute_pair(0, 1, pos, radius, (0, 0), np.zeros((2, 2)), (0, 0), (1, 1), n_p, law,
                                  candidate=cand)
        assert sums.force[0] == pytest.approx(f, rel=1e-9, abs=1e-9 * np.linalg.norm(f))
        res[cand] = sums, points
    lost, kept = res[DS][0], res[DS_PLUS_OVERLAP][0]
    assert 0 not in res[DS][1] and lost.point_alpha[0, 0] == 0.0
    assert lost.stats[ST_LOST_CENTRE] == 2
    assert 0 in res[DS_PLUS_OVERLAP][1] and kept.point_alpha[0, 0] > 0.0
    assert kept.stats[ST_LOST_CENTRE] == 0
    assert -lost.force[0, 0] < 0.7 * K_N * delta
    assert -kept.force[0, 0] > 0.9 * K_N * delta


@pytest.mark.parametrize("measure", [PAPER, PARTNER, SYMMETRIC])
def test_overlap_measures_by_hand(measure):
    """The three overlap measures on the aligned pair at delta = 1.5 R (1 - c): own (paper),
    partner and symmetric overlaps differ by R (1 - c) (1 + c) / 2 and so do the forces."""
    R, n_p = 0.05, 50
    pos, radius, delta, c = aligned(n_p, 1.5, R)
    own_o, own_s = delta - R * (1 - c), R * (1 - c) + delta * c
    e_o, e_s = [(own_o, own_s), (own_s, own_o), (delta * (1 + c) / 2,) * 2][measure]
    sums, _ = run_pair(pos, radius, n_p, measure=measure)
    f_x = aligned_force(R, n_p, delta, e_o, e_s)[0]
    assert sums.force[0, 0] == pytest.approx(f_x, rel=1e-12)
    forces = {m: aligned_force(R, n_p, delta, *e)[0] for m, e in
              {PAPER: (own_o, own_s), PARTNER: (own_s, own_o), SYMMETRIC: (delta * (1 + c) / 2,) * 2}.items()}
    # the measures do differ here, by more than the tolerance above
    assert abs(forces[PAPER] - forces[SYMMETRIC]) > 1e-3 * abs(forces[SYMMETRIC])
    assert abs(forces[PARTNER] - forces[SYMMETRIC]) > 1e-3 * abs(forces[SYMMETRIC])


def test_weight_exponent_large_gives_the_deepest_point_pair():
    """alpha^q with q -> infinity selects the point pair with the largest |n_A.n_B| dx (the
    aligned centre, dx = delta): the pair force tends to k delta along -n_A^0."""
    R, n_p = 0.05, 50
    ds = 2 * math.pi * R / n_p
    delta = 0.3 * ds
    pos = np.array([[0.0, 0.0], [2 * R - delta, 0.0]])
    errors = []
    for q in (1.0, 4.0, 8.0, 16.0, 64.0, 256.0):
        sums, _ = run_pair(pos, [R, R], n_p, q=q)
        f = brute_pair(0, 1, pos, (R, R), (0, 0), np.zeros((2, 2)), (0, 0), (1, 1), n_p, law_of(), q=q)[0]
        assert sums.force[0] == pytest.approx(f, rel=1e-9, abs=1e-9 * np.linalg.norm(f))
        errors.append(np.linalg.norm(sums.force[0] - [-K_N * delta, 0.0]) / (K_N * delta))
    # the other pairs' weights fall off as (their alpha / the centre's)^q: to round-off at q = 256
    assert all(e1 < e0 or e1 < 1e-14 for e0, e1 in zip(errors, errors[1:]))
    assert errors[0] > 0.1 and errors[2] > 1e-3 and errors[-1] < 1e-14


def test_weight_power_is_pow_to_the_bit():
    """dcdem.weight_power(x, q) is x ** q (libm's pow) to the last bit: for q = 4 without pow
    where x^4 is clear of a rounding midpoint, pow itself elsewhere; on x like the kernel's
    weights, tiny and huge x, x near 1, the range's ends, and q other than 4."""
    from numba import njit
    from pdcdem.physics.dcdem import weight_power

    @njit
    def mismatches(xs, q):
        bad = 0
        for x in xs:
            y = weight_power(x, q)
            bad += not (y == x ** q or (y != y and x ** q != x ** q))
        return bad

    rng = np.random.default_rng(4)
    xs = np.concatenate([rng.random(2_000_000), rng.random(200_000) * 1e-3, np.exp(rng.uniform(-160, 160, 400_000)),
                         1.0 + (rng.random(200_000) - 0.5) * 1e-6, [0.0, 1.0, 2.0, 0.5, 1e-60, 1e60, np.inf, np.nan],
                         [np.nextafter(1e-60, 0), np.nextafter(1e60, np.inf)]])
    for q in (4.0, 3.0, 2.5):
        assert mismatches(xs, q) == 0, q


def test_sphere_mass_model():
    """grains.mass_model = "sphere": m = 4/3 pi R^3 rho and J = 2/5 m R^2 in grain_mass and in
    a Simulation's grains; the DCDEM impact at Np = 50 then lasts pi sqrt(m*/k_n) of those
    masses (half the period of the linear spring), not of the disks'."""
    s = load("normal_impact", grains__mass_model="sphere", initial__radii=[0.05, 0.03])
    rho, radius = s["grains.density"], np.array([0.05, 0.03])
    m, j = grain_mass(s, radius)
    assert m == pytest.approx(4 / 3 * np.pi * radius**3 * rho, rel=1e-14)
    assert j == pytest.approx(0.4 * m * radius**2, rel=1e-14)
    disk = grain_mass(load("normal_impact"), radius)[0]
    assert disk == pytest.approx(np.pi * radius**2 * rho, rel=1e-14)  # thickness 1 m
    sim = Simulation(s.with_values(output__progress=False))
    g = sim.grains
    assert g.mass[np.argsort(g.gid)] == pytest.approx(m, rel=1e-14)
    assert g.inertia[np.argsort(g.gid)] == pytest.approx(j, rel=1e-14)
    _, rec = run_impact(grains__mass_model="sphere", contact__mu=0.0)
    m1 = 4 / 3 * np.pi * 0.05**3 * rho
    t_c = np.pi * math.sqrt(0.5 * m1 / s["contact.k_n"])
    assert rec.summary["contact_duration"] == pytest.approx(t_c, rel=0.01)


# ---------------------------------------------------------------- 5. known limits, pinned

def kinetic_gain(rec):
    """Kinetic energy after the impact over before, from the recorder's rows (no spin: mu = 0)."""
    tr = rec.traces()
    m = rec.rows[0][1][:, 11]
    ke = [m[0] * np.sum(tr["velocity_1"][k] ** 2) + m[1] * np.sum(tr["velocity_2"][k] ** 2) for k in (0, -1)]
    return ke[1] / ke[0]


def test_limit_frictionless_dcdem_gains_energy_in_an_oblique_impact():
    """Documented limit, pinned: the DCDEM pair force is not the gradient of an energy. It is
    an alpha-weighted mean of point-pair springs along the points' own chord normals, whose
    partners and weights change as the surfaces slide past each other, so its work over a
    contact depends on the path. An elastic (e_n = 1) frictionless oblique impact therefore does
    work on the grains: at Np = 150, with the paper's candidate radius ds, they leave with 0.92%
    more kinetic energy than they came with, and with a tangential velocity change although
    mu = 0 (the pair force is not along the line of centres); with the default ds + overlap,
    0.41% less. Equal grains here: F_AB = -F_BA, momentum is kept; the energy is not.
    It is not the time step (the same gain at 4x the steps per collision) nor the integrator
    (DEM on the same impact keeps the energy to 1e-5). A change that makes the force
    conservative fails this test by design: then pin the new value."""
    gains = {}
    ds = {"dcdem__candidate_radius": "ds"}
    for label, keys in {"dcdem": ds, "dcdem_fine_dt": ds | {"time__steps_per_collision": 800.0},
                        "dcdem_default": {}, "dem": {"scene__method": "dem"}}.items():
        _, rec = run_impact("oblique_impact", contact__mu=0.0, contact__e_n=1.0, **keys)
        gains[label] = kinetic_gain(rec), rec.summary
    assert gains["dcdem_default"][0] - 1 == pytest.approx(-0.00414, abs=3e-4)
    gain, summary = gains["dcdem"]
    assert gain - 1 == pytest.approx(0.00915, abs=3e-4)
    assert summary["restitution"] == pytest.approx(1.00746, abs=3e-4)
    assert summary["tangential_velocity_change"] == pytest.approx(-0.00633, abs=3e-4)
    assert summary["max_force_asymmetry"] < 1e-9 * summary["peak_normal_force"]
    assert summary["momentum_error"] < 1e-12
    assert gains["dcdem_fine_dt"][0] == pytest.approx(gain, abs=2e-4)
    assert abs(gains["dem"][0] - 1) < 1e-5


def test_golden_scale_invariant_impacts():
    """Golden numbers, pinned as measured: the DCDEM force depends on lengths only through
    dx/ds and the angles, so an impact whose lengths (radii, gap, speed) scale by 10, with the
    density scaled by 1/100 (same masses) or k_n by 100 (same m/k_n), runs the same
    dimensionless collision: the normal impact at Np = 50 (e_n = 1) has effective stiffness
    F_n/overlap at peak = 0.99376 k_n and restitution 1 - 2.37e-5 (DEM: 1 - 4e-8; the DCDEM
    loss is the non-gradient force of the limit above), and the frictionless oblique impact at
    Np = 50 loses 0.512% kinetic energy (with the paper's candidate radius ds it gained 0.438%,
    with F_n/overlap 0.97865 and restitution 0.98938), at every scale to 1e-9. A change of the model that
    moves these fails here by design: then pin the new values."""
    base = {"contact__mu": 0.0, "contact__e_n": 1.0, "dcdem__points": 50}
    golden = {"normal_impact": (0.9937648183424, 0.9999763487470, 0.9999763490267),
              "oblique_impact": (0.9922650123246, 0.9970163098914, 0.9948845882032)}
    for name, (k_eff, e, gain) in golden.items():
        s = load(name)
        r = np.array(s["initial.radii"])
        scaled = {"initial__radii": list(10 * r), "initial__gap": 10 * s["initial.gap"],
                  "initial__normal_speed": 10 * s["initial.normal_speed"]}
        for keys in ({}, scaled | {"grains__density": s["grains.density"] / 100},
                     scaled | {"contact__k_n": 100 * s["contact.k_n"]}):
            sim, rec = run_impact(name, **base, **keys)
            got = rec.summary
            assert got["peak_normal_force"] / got["peak_overlap"] / sim.scene["contact.k_n"] == \
                pytest.approx(k_eff, rel=1e-9), (name, keys)
            assert got["restitution"] == pytest.approx(e, rel=1e-9), (name, keys)
            assert kinetic_gain(rec) == pytest.approx(gain, rel=1e-9), (name, keys)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


# ---------------------------------------------------------------- 5. springs: recall and the dropped ones

def test_recall_within_the_partners_slots_is_the_first_matching_slot():
    """dcdem.recall_in on dcdem.partner_slots' range gives history.recall_slot's slot (the first
    with that partner and point, -1 if none) on random spring lists, repeats included."""
    from pdcdem.physics.dcdem import partner_slots, recall_in
    rng = np.random.default_rng(11)
    found = 0
    for case in range(200):
        h = History(*history.empty(3, 12))
        n = int(rng.integers(0, 13))
        h.count[1] = n
        h.partner[1, :n] = rng.integers(0, 4, n)
        h.point[1, :n] = rng.integers(0, 5, n)
        for partner in range(5):
            first, last = partner_slots(h.count, h.partner, 1, partner)
            for point in range(6):
                want = history.recall_slot(h, 1, partner, point)
                assert recall_in(h.partner, h.point, partner, point, 1, first, last) == want, (case, partner, point)
                found += want >= 0
    assert found > 500


def test_dropped_springs_booked_for_grains_before_between_and_after_the_pairs():
    """The ledger's energy of the springs whose contact ended (history.note_dropped_kept), which
    the kernel books per grain as the pair loop passes it: grains 0 and 1 touch (aligned, point 0
    of grain 0 faces point Np/2 of grain 1), grains 2 and 3 are listed but apart. Old springs:
    one that continues (grain 0, partner 1, point 0) and ended ones on every grain, before,
    between and after the touching pairs; the books must hold exactly the ended ones'
    0.5 weight 0.5 k_t xi^2."""
    from pdcdem.physics.ledger import EN_SPRINGS_DROPPED, read_back
    n_p, R = 30, 0.05
    c = math.cos(2 * math.pi / n_p)
    delta = 1.5 * R * (1 - c)
    pos = np.array([[0.0, 0.0], [2 * R - delta, 0.0], [1.0, 0.0], [1.5, 0.0]])
    law = law_of(k_t=7e5)
    tc, ts = point_table(n_p)
    rows = Rows(n_own=4, pos=pos, vel=np.zeros((4, 2)), angle=np.zeros(4), spin=np.zeros(4), radius=np.full(4, R),
                mass=np.ones(4), gid=np.arange(4, dtype=np.int64), vel_jump=np.zeros(4))
    surface = Surface(points=np.zeros((4, n_p, 2)), table_c=tc, table_s=ts, placed=np.zeros(4, np.uint8),
                      weight_exponent=4.0, measure=SYMMETRIC, candidate=DS)
    lists = Lists(owner=np.array([0, 1, 2, 3], np.int64), index=np.array([1, 0, 3, 2], np.int64),
                  touching=np.zeros(4, np.int64), slot=np.zeros(0, np.int32), kept=np.zeros(0, np.int32),
                  damping=np.zeros(0))
    old = History(*history.empty(4, 8))
    springs = {0: [(1, n_p // 2, 1e-4, 0.25), (1, 0, 2e-4, 0.5), (3, 5, -3e-4, 0.75)],  # (partner, point, xi, weight)
               1: [(0, 3, 4e-4, 0.5)], 2: [(3, 7, 5e-4, 1.0), (1, 2, -6e-4, 0.125)], 3: [(2, 1, 7e-4, 0.5)]}
    for g, ss in springs.items():
        old.count[g] = len(ss)
        for s, (partner, point, xi, w) in enumerate(ss):
            old.partner[g, s], old.point[g, s], old.xi[g, s], old.weight[g, s] = partner, point, xi, w
    new = history.empty(4, 8)
    sums = Sums(force=np.zeros((4, 2)), torque=np.zeros(4), contact_points=np.zeros(4, np.int64),
                point_force=np.zeros((0, n_p, 2)), point_alpha=np.zeros((0, n_p)), wall_force=np.zeros((0, 2)),
                wall_sum=np.zeros((0, 70), np.int64), stats=np.zeros(STATS_SIZE), energy=accumulator(),
                contact_log=np.zeros((0, LOG_WIDTH)), contact_count=np.zeros(1, np.int64))
    dcdem_forces(tuple(rows), tuple(surface), tuple(lists), law_array(law), tuple(old), new, 1e-4, tuple(sums))
    new = History(*new)
    kept = {(g, int(new.partner[g, s]), int(new.point[g, s])) for g in range(4) for s in range(new.count[g])}
    assert (0, 1, 0) in kept and sums.contact_points[0] > 0 and sums.contact_points[2:].sum() == 0
    ended = [0.5 * w * (0.5 * law.k_t * xi * xi) for g, ss in springs.items() for partner, point, xi, w in ss
             if (g, partner, point) not in kept]
    assert len(ended) == 6
    out = np.zeros(sums.energy.shape[0])
    read_back(sums.energy, out)
    assert out[EN_SPRINGS_DROPPED] == pytest.approx(math.fsum(ended), rel=1e-15)
