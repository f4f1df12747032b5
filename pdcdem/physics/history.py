"""Tangential-spring history: per grain, a short list of (partner, point, xi) slots.

DEM keeps one slot per grain pair (point = -1); DCDEM one per (grain A, point i, partner B).
A partner is the other grain's global id, or WALL_BOTTOM/WALL_TOP. Each grain owns its
slots, so they migrate with it. Kernels read the old lists and write new ones: a contact
not seen this step is dropped, which is how histories are removed at separation. Only the
first `count` slots of a grain hold springs; the others may hold stale values.
"""
import numpy as np
from numba import njit

from .ledger import EN_SPRINGS_DROPPED, exact_add

WALL_BOTTOM = -1
WALL_TOP = -2


def empty(n, slots):
    """(count, partner, point, xi) arrays for n grains."""
    return (np.zeros(n, np.int32), np.full((n, slots), -9, np.int64),
            np.zeros((n, slots), np.int32), np.zeros((n, slots)))


def clear(n_n):
    """Empty the lists written by `store`: every count to zero. The slots beyond a grain's
    count are never read (recall, store, the checkpoint and the ledger stop at the count), so
    the values an older step left there are not state; clearing them too cost ~5% of a DEM
    step at 57k grains (a cache miss per slot in use)."""
    n_n[:] = 0


@njit(inline="always")
def recall(h_n, h_partner, h_point, h_xi, a, partner, point):
    for s in range(h_n[a]):
        if h_partner[a, s] == partner and h_point[a, s] == point:
            return h_xi[a, s]
    return 0.0


@njit(inline="always")
def store(n_n, n_partner, n_point, n_xi, a, partner, point, xi):
    """Append a slot; returns False when the grain's slots are full."""
    s = n_n[a]
    if s >= n_partner.shape[1]:
        return False
    n_partner[a, s] = partner
    n_point[a, s] = point
    n_xi[a, s] = xi
    n_n[a] = s + 1
    return True


@njit(inline="always")
def note_dropped(a, h_n, h_partner, h_point, h_xi, n_n, n_partner, n_point, walls, k_t, energy):
    """Energy ledger: 1/2 k_t xi^2 of grain a's springs in the old lists that its new list no
    longer holds (contacts that ended this step, their stored energy lost with them), into
    energy[EN_SPRINGS_DROPPED]; the wall springs if `walls`, else the grain-pair springs.
    Half for a grain partner (both grains of a DEM pair hold a copy), all of it for a wall.
    Called by the kernel that has just written a's new slots of that kind (the exact sum
    does not depend on the order), which spares a pass of its own over every grain."""
    for s in range(h_n[a]):
        partner, point = h_partner[a, s], h_point[a, s]
        if (partner < 0) != walls:
            continue
        kept = False
        for r in range(n_n[a]):
            if n_partner[a, r] == partner and n_point[a, r] == point:
                kept = True
                break
        if not kept:
            share = 1.0 if walls else 0.5
            exact_add(energy, EN_SPRINGS_DROPPED, share * 0.5 * k_t * h_xi[a, s] * h_xi[a, s])
