"""Energy ledger terms of one step, summed exactly so the books do not depend on the ranks.

A float sum depends on its order, and the order of the owned grains (and so of the terms)
differs between a 1-rank and a 2-rank run. Every term therefore goes into an integer
accumulator, one row per ledger term: the double x = m 2^e (m a 53-bit integer) is added
as 32-bit pieces to int64 bins of fixed binary weight 2^(32 b + E_LOW). Integer addition
is exact and associative, so the bins, their sum over ranks (an integer reduction) and the
double read back from them are the same bits however the terms were split and ordered.
A bin takes 2^31 additions before it can overflow: far more than the terms of one step.
The books add each step's bins to running sums on each rank (`fold`, normalised each time,
so they never overflow) and reduce over the ranks only at the rows they keep.
"""
import math

import numpy as np
from numba import njit

# rows of the accumulator. A step's terms, from the contact kernels: spring energy [J] and
# normal dashpot power [W] now; energy the tangential forces took this step [J] in sticking
# contacts and in sliding ones, and minus the negative part of the latter; tangential spring
# energy lost with contacts that ended [J]; the power of each wall on the grains [W] (bottom,
# top; with Lees-Edwards, the power of the seam through the pairs across it, below and above).
# The kinetic energy [J] is summed when the books read it. EN_WALL_IN only in the running sums
# of `fold`: the sum over steps of |wall power|, wall by wall. EN_SEAM_FOLD(_TOP): the kinetic
# energy [J] the Lees-Edwards seam gave the grains folded through it this step (their x
# velocity jumps by -+gamma_dot L_y), at the bottom and the top; EN_SEAM_IN only in the running
# sums: the sum of its magnitudes. EN_GRAVITY_POWER: the power [W] of the body force
# (domain.gravity) on the owned grains, integrated over steps like the wall power.
EN_SPRING, EN_DASHPOT_POWER, EN_STICK_LOSS, EN_FRICTION_WORK, EN_FRICTION_GAIN, EN_SPRINGS_DROPPED, \
    EN_KINETIC, EN_WALL_POWER, EN_WALL_POWER_TOP, EN_WALL_IN, EN_SEAM_FOLD, EN_SEAM_FOLD_TOP, EN_SEAM_IN, \
    EN_GRAVITY_POWER = range(14)
ENERGY_TERMS = 14
# the rows the books sum (energies) or integrate (powers) over steps (recorders/energy.py)
SUMMED = (EN_DASHPOT_POWER, EN_STICK_LOSS, EN_FRICTION_WORK, EN_FRICTION_GAIN, EN_SPRINGS_DROPPED, EN_WALL_POWER,
          EN_WALL_POWER_TOP, EN_GRAVITY_POWER)
SEAM = (EN_SEAM_FOLD, EN_SEAM_FOLD_TOP)  # summed too, in Lees-Edwards cells only

E_LOW = -1152            # weight of bin 0: below the smallest subnormal, 2^-1074 = 2^(-1127 + 53)
BINS = 70                # up to 2^(32 * 70 - 1152) = 2^1088, above the largest double
_MASK = (1 << 32) - 1


def accumulator() -> np.ndarray:
    return np.zeros((ENERGY_TERMS, BINS), np.int64)


@njit(inline="always")
def exact_add(acc, row, x):
    """acc[row] += x, exactly. Non-finite x is left out (the guard stops on it anyway). The
    double's bits give m and e directly (frexp and ldexp are library calls, 3x slower)."""
    bits = np.float64(x).view(np.int64)
    e_raw = (bits >> 52) & 0x7FF
    if e_raw == 0x7FF:
        return
    m = bits & ((1 << 52) - 1)
    if e_raw != 0:
        m |= 1 << 52  # the implicit leading bit (subnormals: e_raw = 0, weight as e_raw = 1)
    elif m == 0:
        return
    k = max(e_raw, 1) - 1075 - E_LOW  # |x| = m 2^(k + E_LOW)
    b, r = k >> 5, k & 31
    lo = (m & _MASK) << r  # < 2^63: 32-bit pieces into bins b and b + 1
    hi = (m >> 32) << r    # < 2^52: into bins b + 1 and b + 2
    neg = bits >> 63       # -1 for a negative x, else 0: (v ^ neg) - neg is then -v, else v
    acc[row, b] += ((lo & _MASK) ^ neg) - neg
    acc[row, b + 1] += (((lo >> 32) + (hi & _MASK)) ^ neg) - neg
    acc[row, b + 2] += ((hi >> 32) ^ neg) - neg


@njit(inline="always")
def _normalise(acc, row):
    """Carry upwards until every bin but the top one is in [0, 2^32): the value's sign is
    then the top bin's."""
    for b in range(acc.shape[1] - 1):
        carry = acc[row, b] >> 32  # floor division
        acc[row, b] -= carry << 32
        acc[row, b + 1] += carry


@njit(cache=True)
def normalise(acc):
    """Every row in its one normal form (bins below the top in [0, 2^32)): the same bins for
    the same values, however they were summed (what a checkpoint stores)."""
    for row in range(acc.shape[0]):
        _normalise(acc, row)
    return acc


@njit(cache=True)
def read_back(acc, out):
    """out[row] = the double nearest the value of acc[row], which depends on the bins'
    values only (a negative value is read as minus its magnitude, so no bin weight beyond
    the value's own enters the sum; the rows are normalised in place, values unchanged)."""
    for row in range(acc.shape[0]):
        out[row] = _value(acc, row)


@njit(inline="always")
def _add_normalised(step, run, rows):
    """run[row] += step[row] for each row of `rows`, left normalised, for a normalised
    run[row]: the sum and its carries from the lowest non-zero bin of step[row] up to where
    the carry dies out beyond its highest. Below and beyond those the bins are those of the
    full add and _normalise (zero added, no carry), so the bins are the same; a step's terms
    fill a few bins of 70. (The rows in one call: an inlined call per row would count a
    reference to each array at each.)"""
    n = step.shape[1]
    for row in rows:
        lo = 0
        while lo < n and step[row, lo] == 0:
            lo += 1
        if lo == n:
            continue
        hi = n - 1
        while step[row, hi] == 0:
            hi -= 1
        carry = np.int64(0)
        died = False
        for b in range(lo, n - 1):
            if b > hi and carry == 0:
                died = True
                break
            v = run[row, b] + carry + (step[row, b] if b <= hi else 0)
            carry = v >> 32  # floor division, as _normalise
            run[row, b] = v - (carry << 32)
        if not died:
            run[row, n - 1] += carry + step[row, n - 1]


@njit(cache=True)
def fold(step, run, seam):
    """run += step for the SUMMED rows (and the SEAM rows if `seam`), and run[EN_WALL_IN] +=
    |wall power| of each wall this step (exact: a wall's contacts are all on one rank, the
    strip at that wall, so its power read back here has the same bits on any number of ranks;
    likewise each side of a Lees-Edwards seam). The run's rows are normalised after each add,
    so they hold any number of steps."""
    _add_normalised(step, run, SUMMED)
    for row in (EN_WALL_POWER, EN_WALL_POWER_TOP):
        power = _value(step, row)
        if power != 0.0:
            exact_add(run, EN_WALL_IN, abs(power))
    _normalise(run, EN_WALL_IN)
    if not seam:
        return
    for row in SEAM:  # each side's folds are on the one strip there
        _add_normalised(step, run, (row,))
        energy = _value(step, row)
        if energy != 0.0:
            exact_add(run, EN_SEAM_IN, abs(energy))
    _normalise(run, EN_SEAM_IN)


@njit(cache=True)
def seam_fold_energy(rows, mass, vx_old, vx_new, acc, row):
    """acc[row] += the kinetic energy the x velocity change vx_old -> vx_new gave the grains
    `rows` (exactly, as every ledger term)."""
    for i in rows:
        exact_add(acc, row, 0.5 * mass[i] * (vx_new[i] * vx_new[i] - vx_old[i] * vx_old[i]))


@njit(inline="always")
def _value(acc, row):
    """The double nearest acc[row] (normalises the row in place, its value unchanged)."""
    _normalise(acc, row)
    sign = 1.0
    top = acc.shape[1] - 1
    if acc[row, top] < 0:
        sign = -1.0
        for b in range(acc.shape[1]):
            acc[row, b] = -acc[row, b]
        _normalise(acc, row)
    total = 0.0
    for b in range(top, -1, -1):  # the largest weights first
        if acc[row, b] != 0:
            total += math.ldexp(float(acc[row, b]), 32 * b + E_LOW)
    if sign < 0.0:  # back to the signed value, so a row can be read again
        for b in range(acc.shape[1]):
            acc[row, b] = -acc[row, b]
    return sign * total


@njit(cache=True)
def kinetic_energy(n, vel, spin, mass, inertia, acc):
    """The grains' kinetic energy (translation and spin) into acc[EN_KINETIC], exactly. Grains
    of infinite mass are wall grains (operations/walls.py): part of a wall, not counted."""
    for a in range(n):
        if mass[a] == math.inf:
            continue
        exact_add(acc, EN_KINETIC, 0.5 * (mass[a] * (vel[a, 0] * vel[a, 0] + vel[a, 1] * vel[a, 1])
                                          + inertia[a] * spin[a] * spin[a]))


@njit(cache=True)
def body_force(n, vel, mass, g_x, g_y, force, acc):
    """force += m g on the first n grains, and the power of m g at their velocity now into
    acc[EN_GRAVITY_POWER], exactly (so the books have the same bits on any rank count)."""
    for a in range(n):
        if mass[a] == math.inf:  # a wall grain (operations/walls.py): it moves with its wall
            continue
        fx = mass[a] * g_x
        fy = mass[a] * g_y
        force[a, 0] += fx
        force[a, 1] += fy
        exact_add(acc, EN_GRAVITY_POWER, fx * vel[a, 0] + fy * vel[a, 1])


@njit(inline="always")
def note_energy(acc, share, spring, power, stick, slip):
    """One contact's ledger terms (a grain pair is seen from both sides: share 1/2 each).
    A DEM contact sticks or slides, so one of stick and slip is zero (adds nothing): the
    other, their sum, then goes to its row in one add, without a branch on which it is."""
    exact_add(acc, EN_SPRING, share * spring)
    exact_add(acc, EN_DASHPOT_POWER, share * power)
    if stick == 0.0 or slip == 0.0:
        exact_add(acc, EN_FRICTION_WORK if slip != 0.0 else EN_STICK_LOSS, share * (stick + slip))
    else:  # a DCDEM contact's weighted mean over its points, some sticking and some sliding
        exact_add(acc, EN_STICK_LOSS, share * stick)
        exact_add(acc, EN_FRICTION_WORK, share * slip)
    if slip < 0.0:
        exact_add(acc, EN_FRICTION_GAIN, -share * slip)
