"""The Lees-Edwards barostat's per-step update (operations/barostat.py, docs/model.md "Lees-Edwards
at controlled pressure") as pure kernels on arrays, so that the step path (Barostat.drift,
Barostat.after_forces) and the compiled step loop (physics/steploop.py) run the same
operations on the same state.

`state`: LENGTH_Y, V, V_SLOW (the cell height, its rate and slow mean), C_YY, P_YY, PRESSURE
(the last forces' contact virial and stresses), CHANGE (the height's change in this step's
drift, for the rescale's work), MARGIN (the rebuild test's allowance for the rescale), and
SHIFT_AT, T_AT (the current box's unwrapped Lees-Edwards shift at T_AT: Box.shift_at, t_at).
`const`: DT, TARGET, LENGTH_X, MASS, DAMPING, SLOW_RATE, V_CAP, SKIN, SHEAR_RATE, and the box
of the last list build (BUILT_LENGTH_Y).
"""
import numpy as np
from numba import njit

from .ledger import BINS, EN_SEAM_FOLD, exact_add, read_back

LENGTH_Y, V, V_SLOW, C_YY, P_YY, PRESSURE, CHANGE, MARGIN, SHIFT_AT, T_AT = range(10)
STATE_SIZE = 10
DT, TARGET, LENGTH_X, MASS, DAMPING, SLOW_RATE, V_CAP, SKIN, SHEAR_RATE, BUILT_LENGTH_Y = range(10)
CONST_SIZE = 10


@njit(cache=True)
def barostat_drift(state, const, pos, n, t_next):
    """With the grains' drift: L_y by dt V, the n grains' y by the same factor, the box from the
    new height on at t_next (Box.with_height: its shift continuous there), and the rebuild
    test's margin (this rescale moved a grain by at most |s - 1| |y|, y within the cell plus
    the half skin it may stray; a seam copy moved in y by the change of L_y since the build)."""
    old = state[LENGTH_Y]
    length_y = old + const[DT] * state[V]
    state[LENGTH_Y] = length_y
    scale = length_y / old
    for a in range(n):
        pos[a, 1] *= scale
    state[SHIFT_AT] = state[SHIFT_AT] + const[SHEAR_RATE] * old * (t_next - state[T_AT])
    state[T_AT] = t_next
    state[CHANGE] = length_y - old
    reach = old + const[SKIN]
    state[MARGIN] = 2.0 * abs(scale - 1.0) * reach + abs(length_y - const[BUILT_LENGTH_Y])


@njit(cache=True)
def stress_sums(log, n, pos, vel, mass, shear_rate, length_y, acc):
    """The cell's stress sums, exactly: the contact virial -r_y f_y and -r_x f_x of every log
    row (the force on the row's grain w (-F_n n + F_t t), t = (-n_y, n_x), acting at r from its
    centre), and the kinetic m v_y^2 and m (v_x - gamma_dot (y - L_y/2))^2 of the n owned grains."""
    for k in range(log.shape[0]):
        w, fn, ft, nx, ny = log[k, 8], log[k, 6], log[k, 7], log[k, 4], log[k, 5]
        fx = w * (-fn * nx - ft * ny)
        fy = w * (-fn * ny + ft * nx)
        exact_add(acc, 0, -log[k, 3] * fy)
        exact_add(acc, 1, -log[k, 2] * fx)
    for a in range(n):
        u = vel[a, 0] - shear_rate * (pos[a, 1] - 0.5 * length_y)
        exact_add(acc, 2, mass[a] * vel[a, 1] * vel[a, 1])
        exact_add(acc, 3, mass[a] * u * u)


@njit(cache=True)
def take_stress(state, const, total):
    """The stresses from the exact sums `total` (all ranks'): the contact virial C_yy, P_yy and
    the mean pressure. Returns the C_yy of the forces before (for the rescale's work)."""
    out = np.zeros(4)
    read_back(total, out)
    area = const[LENGTH_X] * state[LENGTH_Y]
    c_before = state[C_YY]
    state[C_YY] = out[0]
    state[P_YY] = (out[0] + out[2]) / area
    state[PRESSURE] = 0.5 * (out[0] + out[2] + out[1] + out[3]) / area
    return c_before


@njit(cache=True)
def barostat_kick(state, const, c_before, energy, book_work):
    """After the stress: the rescale's work on the springs, -C_yy dL_y / L_y (the trapezoid of
    the step's two virials), into the seam's ledger row (book_work: on one rank of all), then
    the height's rate M dV/dt = (P_yy - P) L_x - c (V - V_slow), capped, and its slow mean."""
    change = state[CHANGE]
    state[CHANGE] = 0.0
    if change != 0.0 and book_work:
        work = -0.5 * (c_before + state[C_YY]) * change / (state[LENGTH_Y] - 0.5 * change)
        exact_add(energy, EN_SEAM_FOLD, work)
    force = (state[P_YY] - const[TARGET]) * const[LENGTH_X]
    v = state[V] + const[DT] * (force - const[DAMPING] * (state[V] - state[V_SLOW])) / const[MASS]
    v = min(max(v, -const[V_CAP]), const[V_CAP])
    state[V] = v
    state[V_SLOW] = state[V_SLOW] + const[SLOW_RATE] * (v - state[V_SLOW])


@njit(cache=True)
def stress_of_log(state, const, log, count, n, pos, vel, mass):
    """One rank's whole measure: the sums of the contact log's first `count` rows and of the n
    grains, read back (Strips.exact_sum on one rank is a copy). Returns C_yy before."""
    acc = np.zeros((4, BINS), np.int64)
    stress_sums(log[:count], n, pos, vel, mass, const[SHEAR_RATE], state[LENGTH_Y], acc)
    return take_stress(state, const, acc)
