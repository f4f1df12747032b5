"""Tangential-spring history: per grain, a short list of (partner, point, xi) slots.

DEM keeps one slot per grain pair (point = -1); DCDEM one per (grain A, point i, partner B).
A partner is the other grain's global id, or WALL_BOTTOM/WALL_TOP. Each grain owns its
slots, so they migrate with it. Kernels read the old lists and write new ones: a contact
not seen this step is dropped, which is how histories are removed at separation. Only the
first `count` slots of a grain hold springs; the others may hold stale values.
"""
import numpy as np
from numba import njit

from ..contact.law import tangential_energy
from .ledger import EN_SPRINGS_DROPPED, exact_add

WALL_BOTTOM = -1
WALL_TOP = -2


def empty(n, slots):
    """(count, partner, point, xi, weight) arrays for n grains (bundles.History)."""
    return (np.zeros(n, np.int32), np.full((n, slots), -9, np.int64),
            np.zeros((n, slots), np.int32), np.zeros((n, slots)), np.zeros((n, slots)))


EMPTY_FILL = (0, -9, 0, 0.0, 0.0)  # empty()'s values, field by field


@njit(inline="always")
def recall(old, a, partner, point):
    """The stretch xi of grain a's spring with (partner, point) last step, 0 if none."""
    for s in range(old.count[a]):
        if old.partner[a, s] == partner and old.point[a, s] == point:
            return old.xi[a, s]
    return 0.0


@njit(inline="always")
def recall_slot(old, a, partner, point):
    """The slot of grain a's spring with (partner, point) in the old lists, -1 if none (recall)."""
    return find_slot(old.count, old.partner, old.point, a, partner, point)


@njit(inline="always")
def find_slot(count, partners, points, a, partner, point):
    """recall_slot on the History's arrays (a kernel that takes them out of the bundle once,
    before its loops, spares the reference counting of taking them out in the loop)."""
    for s in range(count[a]):
        if partners[a, s] == partner and points[a, s] == point:
            return s
    return -1


@njit(inline="always")
def store(new, a, partner, point, xi, weight):
    """Append a slot; returns False when the grain's slots are full. weight: the spring's share
    of its contact's energy in the ledger (1 for DEM; alpha_i / sum alpha for a DCDEM point)."""
    return append_slot(new.count, new.partner, new.point, new.xi, new.weight, a, partner, point, xi, weight) >= 0


@njit(inline="always")
def append_slot(count, partners, points, xis, weights, a, partner, point, xi, weight):
    """store on the History's arrays (as find_slot); returns the slot written, -1 when the
    grain's slots are full."""
    s = count[a]
    if s >= partners.shape[1]:
        return -1
    partners[a, s] = partner
    points[a, s] = point
    xis[a, s] = xi
    weights[a, s] = weight
    count[a] = s + 1
    return s


@njit(inline="always")
def share_out(new, a, first, total):
    """Divide the weights of grain a's slots from `first` on (one contact's, just stored)
    by `total`, the contact's sum of alpha: each becomes alpha_i / sum alpha."""
    for s in range(first, new.count[a]):
        new.weight[a, s] /= total


@njit(inline="always")
def holds(new, a, partner, point):
    """Whether grain a's new list has a spring with (partner, point)."""
    for r in range(new.count[a]):
        if new.partner[a, r] == partner and new.point[a, r] == point:
            return True
    return False


@njit(inline="always")
def note_dropped(a, old, new, walls, law, energy):
    """Energy ledger: the stored energy of grain a's springs in the old lists that its new
    list no longer holds (contacts that ended this step, their energy lost with them), into
    energy[EN_SPRINGS_DROPPED]; the wall springs if `walls`, else the grain-pair springs.
    Each spring's energy as the ledger booked it: times its weight (its share of its contact's
    alpha-weighted mean in DCDEM), half for a grain partner (a pair's energy is booked half
    from each side), all of it for a wall.
    Called by the kernel that has just written a's new slots of that kind (the exact sum
    does not depend on the order), which spares a pass of its own over every grain."""
    for s in range(old.count[a]):
        partner, point = old.partner[a, s], old.point[a, s]
        if (partner < 0) != walls:
            continue
        if not holds(new, a, partner, point):
            share = 1.0 if walls else 0.5
            exact_add(energy, EN_SPRINGS_DROPPED, share * old.weight[a, s] * tangential_energy(law, old.xi[a, s]))


@njit(inline="always")
def note_dropped_kept(a, old, new, kept, law, energy):
    """note_dropped for grain a's grain-pair springs, given `kept`: bit s set when the kernel
    stored a new slot with old slot s's (partner, point) (s < 64). A set bit proves the spring
    kept; only the others are looked for in the new list, so a grain whose springs all
    continue costs one pass over its old slots instead of old x new comparisons."""
    for s in range(old.count[a]):
        partner, point = old.partner[a, s], old.point[a, s]
        if partner < 0 or (s < 64 and (kept >> s) & 1):
            continue
        if not holds(new, a, partner, point):
            exact_add(energy, EN_SPRINGS_DROPPED, 0.5 * old.weight[a, s] * tangential_energy(law, old.xi[a, s]))
