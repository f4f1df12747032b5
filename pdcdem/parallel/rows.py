"""Halo rows: the grain fields a halo copy needs, packed one float64 row per grain (and
`strip_of`, the strip each grain belongs to).

A halo is fixed at each neighbour-list build and refreshed every step in between, so it
travels in two kinds of rows:

    static (at a build)      0 gid | 1 radius | 2 mass | 3-4 position at the build
    state (every step)       0-1 pos | 2-3 vel | 4 angle | 5 spin

Surface points are not sent: the receiver places them from position and angle, as the owner
does (the same arithmetic on every rank count). Numba loops instead of a numpy call per field,
because the state rows are packed every step. MPI-free: the strips hand these buffers to mpi4py.
A plain copy is exact (no +0.0 is added, so even the sign of a zero survives); a moved copy
(periodic image, Lees-Edwards image) uses the same arithmetic on every rank count, so images
agree to the bit.
"""
import numpy as np
from numba import njit

STATIC_WIDTH = 5
STATE_WIDTH = 6


@njit(cache=True)
def seam_wrap(sel, pos_ref, dx, length):
    """The x wrap (-L, 0 or +L) that brings each Lees-Edwards image pos_ref[sel] + dx back
    into [0, L) at the build; kept for the copy until the next build, so the image moves
    continuously with dX(t) instead of jumping by L."""
    wrap = np.zeros(len(sel))
    for k in range(len(sel)):
        x = pos_ref[sel[k], 0] + dx
        if x >= length:
            wrap[k] = -length
        elif x < 0.0:
            wrap[k] = length
    return wrap


@njit(inline="always")
def _moved(x, y, dx, dy, wrap, seam):
    if seam:
        x = x + dx
        if wrap != 0.0:
            x = x + wrap
        y = y + dy
    return x, y


@njit(cache=True)
def pack_static(sel, wrap, gid, radius, mass, pos_ref, out, dx, dy, seam):
    """Static rows of grains sel: id, radius, mass and the (moved) position at the build."""
    for k in range(len(sel)):
        a = sel[k]
        out[k, 0] = gid[a]
        out[k, 1] = radius[a]
        out[k, 2] = mass[a]
        out[k, 3], out[k, 4] = _moved(pos_ref[a, 0], pos_ref[a, 1], dx, dy, wrap[k], seam)


@njit(cache=True)
def pack_state(sel, wrap, pos, vel, angle, spin, out, dx, dy, du, seam):
    """State rows of grains sel; seam: the Lees-Edwards image, moved by (dx + wrap, dy) with
    x velocity + du."""
    for k in range(len(sel)):
        a = sel[k]
        out[k, 0], out[k, 1] = _moved(pos[a, 0], pos[a, 1], dx, dy, wrap[k], seam)
        out[k, 2] = vel[a, 0] + du if seam else vel[a, 0]
        out[k, 3] = vel[a, 1]
        out[k, 4] = angle[a]
        out[k, 5] = spin[a]


@njit(cache=True)
def unpack_state(rows, row0, pos, vel, angle, spin):
    for k in range(rows.shape[0]):
        r = row0 + k
        pos[r, 0] = rows[k, 0]
        pos[r, 1] = rows[k, 1]
        vel[r, 0] = rows[k, 2]
        vel[r, 1] = rows[k, 3]
        angle[r] = rows[k, 4]
        spin[r] = rows[k, 5]


@njit(cache=True)
def copy_images(src, shift, row0, pos, vel, angle, spin):
    """Rows row0.. become the periodic x images (x + shift) of rows src (owned or received)."""
    for k in range(len(src)):
        r = row0 + k
        s = src[k]
        pos[r, 0] = pos[s, 0] + shift[k]
        pos[r, 1] = pos[s, 1]
        vel[r, 0] = vel[s, 0]
        vel[r, 1] = vel[s, 1]
        angle[r] = angle[s]
        spin[r] = spin[s]


@njit(cache=True)
def x_images(gid, radius, mass, pos_ref, r_gid, r_radius, r_mass, r_pos_ref, length, reach):
    """The periodic x images fixed at a build, of the owned rows and then the received ones
    (the assembled order): first those within reach of x = 0 (moved by +L), then those within
    reach of x = L (moved by -L), each part in row order. Returns (src: their assembled rows,
    shift, and the images' gid, radius, mass and pos_ref). One pass per side instead of some
    twenty numpy calls, which were most of a list build's halo part at 357 grains."""
    n_own = len(gid)
    n_all = n_own + len(r_gid)
    count = 0
    for r in range(n_all):
        x = pos_ref[r, 0] if r < n_own else r_pos_ref[r - n_own, 0]
        count += (x < reach) + (x >= length - reach)
    src = np.empty(count, np.int64)
    shift = np.empty(count)
    out_gid = np.empty(count, np.int64)
    out_radius = np.empty(count)
    out_mass = np.empty(count)
    out_ref = np.empty((count, 2))
    k = 0
    for side in range(2):
        for r in range(n_all):
            own = r < n_own
            q = r if own else r - n_own
            x = pos_ref[q, 0] if own else r_pos_ref[q, 0]
            if (x < reach) if side == 0 else (x >= length - reach):
                src[k] = r
                shift[k] = length if side == 0 else -length
                out_gid[k] = gid[q] if own else r_gid[q]
                out_radius[k] = radius[q] if own else r_radius[q]
                out_mass[k] = mass[q] if own else r_mass[q]
                out_ref[k, 0] = x + shift[k]
                out_ref[k, 1] = pos_ref[q, 1] if own else r_pos_ref[q, 1]
                k += 1
    return src, shift, out_gid, out_radius, out_mass, out_ref


@njit(cache=True)
def strip_of(y, edges):
    """The strip r with edges[r] <= y < edges[r+1] of each y, clipped to [0, len(edges)-2]
    (np.searchsorted(edges, y, "right") - 1, clipped, with NaN after every edge), by a
    bisection per grain: numpy's searchsorted took ~0.3 ms for 28k grains at each build."""
    last = len(edges) - 2
    out = np.empty(len(y), np.int64)
    for k in range(len(y)):
        v = y[k]
        lo, hi = 0, len(edges)  # edges[:lo] <= v, edges[hi:] > v
        if v != v:
            lo = hi
        while lo < hi:
            mid = (lo + hi) // 2
            if edges[mid] <= v:
                lo = mid + 1
            else:
                hi = mid
        out[k] = min(max(lo - 1, 0), last)
    return out


@njit(cache=True)
def reduce_gathered(every, n_sum, n, out, bins, summed):
    """The guard's reduction of the rows every rank contributed (one per rank, in rank order):
    out[:n_sum] their sums, out[n_sum:n] their maxima, and `summed` the exact sum of the
    integer bins whose bits ride in columns n.. (`bins` those columns seen as int64). One call
    instead of numpy's five: after the step's kernels the interpreter runs cache-cold, and each
    numpy call then cost ~15 us a step. The same bits as numpy's every[:, :n_sum].sum(axis=0)
    (which starts from +0.0) and every[:, n_sum:n].max(axis=0) (a NaN wins; of equal values,
    the later rank's, so -0.0 after 0.0 gives -0.0)."""
    size = every.shape[0]
    for j in range(n_sum):
        s = 0.0
        for r in range(size):
            s += every[r, j]
        out[j] = s
    for j in range(n_sum, n):
        m = every[0, j]
        for r in range(1, size):
            x = every[r, j]
            if not (m > x or m != m):
                m = x
        out[j] = m
    for j in range(bins.shape[1]):
        t = 0
        for r in range(size):
            t += bins[r, j]
        summed[j] = t


@njit(cache=True)
def unpack_with_images(rows, row0, src, shift, image_row0, pos, vel, angle, spin):
    """unpack_state(rows, row0, ...) then copy_images(src, shift, image_row0, ...) in one call
    (the refresh of a strip whose copies come from one peer rank)."""
    unpack_state(rows, row0, pos, vel, angle, spin)
    copy_images(src, shift, image_row0, pos, vel, angle, spin)
