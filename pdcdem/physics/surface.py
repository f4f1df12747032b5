"""Surface points of the distributed contacts and their chord normals.

Points are equi-spaced, counter-clockwise, at angle + 2 pi k / Np, and move rigidly with
their grain in this version; they are still real per-point data (the paper's next step is
deformable grains): the force kernels read them, not the angle, placing the points they
read from the grain's position and angle (place_arc).
"""
import math

import numpy as np
from numba import njit


@njit(cache=True)
def point_table(n_p):
    """cos and sin of the points' directions 2 pi k / Np on an unrotated grain."""
    ck = np.empty(n_p)
    sk = np.empty(n_p)
    for k in range(n_p):
        ck[k] = math.cos(2.0 * math.pi * k / n_p)
        sk[k] = math.sin(2.0 * math.pi * k / n_p)
    return ck, sk


@njit(inline="always")
def place_arc(pos, angle, radius, a, ck, sk, points, lo, hi):
    """points[a, k mod Np] = pos[a] + R_a (cos, sin)(angle_a + 2 pi k / Np) for k = lo..hi
    (every point when that spans the circle): the grain's rotation applied to the table
    (angle addition), one cos/sin pair per call instead of one per point.

    The pair kernel places the arcs of a pair's grains that it reads (a grain's whole circle
    is 7x the points a contact reads at Np = 90), for each pair, into scratch rows of its own
    (place_arc_at; in the grains' rows each arc missed the cache); the wall kernel places
    whole grains into their rows, once a step (their `placed` flags). A separate pass over
    every grain's points, owned and halo, was a third of a DCDEM step at 57k grains and does
    not scale on 2 ranks, which share the memory bus. The kernels test the flags themselves:
    behind the test in an inlined helper, numba kept reference counting of the arrays on every
    call (8% of the pair kernel)."""
    place_arc_at(pos[a, 0], pos[a, 1], radius[a] * math.cos(angle[a]), radius[a] * math.sin(angle[a]), ck, sk,
                 points, a, lo, hi)


@njit(inline="always")
def place_arc_at(x, y, c, s, ck, sk, points, row, lo, hi):
    """place_arc of a grain centred at (x, y) with its turn (c, s) = R (cos, sin)(angle) given,
    into points[row]: the pair kernel computes the turn once per grain and step, and places a
    pair's arcs into scratch rows of its own (the same values, so the same bits)."""
    n_p = points.shape[1]
    count = min(hi - lo + 1, n_p)
    lo = lo % n_p
    for k in range(lo, min(lo + count, n_p)):  # then the part past index Np - 1, from 0
        points[row, k, 0] = x + (c * ck[k] - s * sk[k])
        points[row, k, 1] = y + (s * ck[k] + c * sk[k])
    for k in range(lo + count - n_p):
        points[row, k, 0] = x + (c * ck[k] - s * sk[k])
        points[row, k, 1] = y + (s * ck[k] + c * sk[k])


@njit(inline="always")
def place_grain(pos, angle, radius, a, ck, sk, points):
    """Every point of grain a (place_arc)."""
    place_arc(pos, angle, radius, a, ck, sk, points, 0, points.shape[1] - 1)


@njit(cache=True)
def place_surface_points(pos, angle, radius, n, points):
    """Every point of grains a < n (what the kernels do per grain on demand)."""
    ck, sk = point_table(points.shape[1])
    for a in range(n):
        place_grain(pos, angle, radius, a, ck, sk, points)


@njit(inline="always")
def chord_normal(points, a, i, cx, cy):
    """Outward unit normal at point i: perpendicular to the chord r[i+1] - r[i-1].

    The paper's eq. (3) divides by x[i+1] - x[i-1] and fails at vertical tangents; the
    perpendicular of the same chord does not. Coincident neighbours fall back to the
    radial direction, and a point at the centre to +x, so no NaN can appear.
    """
    n_p = points.shape[1]
    ip = i + 1 if i + 1 < n_p else 0
    im = i - 1 if i > 0 else n_p - 1
    tx = points[a, ip, 0] - points[a, im, 0]
    ty = points[a, ip, 1] - points[a, im, 1]
    length = math.sqrt(tx * tx + ty * ty)
    if length > 0.0:
        return ty / length, -tx / length
    rx = points[a, i, 0] - cx
    ry = points[a, i, 1] - cy
    length = math.sqrt(rx * rx + ry * ry)
    if length > 0.0:
        return rx / length, ry / length
    return 1.0, 0.0


@njit(inline="always")
def arc_range(phi, psi, angle, n_p):
    """Index range [k_lo, k_hi] (to be taken mod Np) of the points of a grain at angle
    `angle` that lie within +-psi of the world direction phi."""
    d_theta = 2.0 * math.pi / n_p
    k_c = (phi - angle) / d_theta
    k_lo = int(math.floor(k_c - psi / d_theta))
    k_hi = int(math.ceil(k_c + psi / d_theta))
    if k_hi - k_lo + 1 >= n_p:
        k_lo = 0
        k_hi = n_p - 1
    return k_lo, k_hi


@njit(inline="always")
def half_arc(r_self, dist, r_reach):
    """Half-angle of the arc of a circle (radius r_self) within r_reach of a point at
    distance dist from its centre (law of cosines); -1 when none, pi when all."""
    if dist <= 0.0:
        return math.pi if r_self < r_reach else -1.0
    c = (r_self * r_self + dist * dist - r_reach * r_reach) / (2.0 * r_self * dist)
    if c >= 1.0:
        return -1.0
    if c <= -1.0:
        return math.pi
    return math.acos(c)
