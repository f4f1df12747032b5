"""Halo rows: the read-only grain fields (state.HALO order) packed one float64 row per grain.

    column 0 gid | 1-2 pos | 3-4 vel | 5 angle | 6 spin | 7 radius | 8 mass | 9.. points (x0, y0, x1, y1, ...)

The same layout as `Halo.pack`, written by one numba loop instead of a numpy call per field
(the halo is rebuilt every step, so its Python overhead is paid every step). MPI-free: the
strips hand these buffers to mpi4py. A plain copy is exact; a moved copy (periodic image,
Lees-Edwards image) uses the same arithmetic on every rank count, so images agree to the bit.
"""
import numpy as np
from numba import njit

HEAD = 9  # columns before the surface points


def halo_width(n_points: int) -> int:
    return HEAD + 2 * n_points


@njit(cache=True)
def pack_halo(sel, gid, pos, vel, angle, spin, radius, mass, points, out, row0, dx, dy, du, seam_length):
    """Write grains sel into out[row0:row0+len(sel)].

    seam_length > 0: the Lees-Edwards image one cell up or down, moved by (dx, dy) with x
    velocity + du, x wrapped back into [0, seam_length) and the points following by the
    grain's actual x change. Otherwise dx != 0 gives a periodic x image and dx = 0 an exact
    copy (no +0.0 is added, so even the sign of a zero survives).
    """
    n_p = points.shape[1]
    for k in range(len(sel)):
        a = sel[k]
        r = row0 + k
        out[r, 0] = gid[a]
        out[r, 1] = pos[a, 0]
        out[r, 2] = pos[a, 1]
        out[r, 3] = vel[a, 0]
        out[r, 4] = vel[a, 1]
        out[r, 5] = angle[a]
        out[r, 6] = spin[a]
        out[r, 7] = radius[a]
        out[r, 8] = mass[a]
        for i in range(n_p):
            out[r, HEAD + 2 * i] = points[a, i, 0]
            out[r, HEAD + 2 * i + 1] = points[a, i, 1]
        if seam_length > 0.0:
            x = pos[a, 0] + dx
            if x >= seam_length:
                x -= seam_length
            if x < 0.0:
                x += seam_length
            shift = x - pos[a, 0]
            out[r, 1] = x
            out[r, 2] += dy
            out[r, 3] += du
            for i in range(n_p):
                out[r, HEAD + 2 * i] += shift
                out[r, HEAD + 2 * i + 1] += dy
        elif dx != 0.0:
            out[r, 1] += dx
            for i in range(n_p):
                out[r, HEAD + 2 * i] += dx


@njit(cache=True)
def image_rows(rows, sel, dx, out, row0):
    """Copies of rows[sel] moved by dx in x (periodic images of received halo rows)."""
    w = rows.shape[1]
    for k in range(len(sel)):
        r = row0 + k
        s = sel[k]
        for c in range(w):
            out[r, c] = rows[s, c]
        out[r, 1] = rows[s, 1] + dx
        for c in range(HEAD, w, 2):
            out[r, c] = rows[s, c] + dx
