"""The walls' own per-step update (operations/walls.py, docs/model.md "Walls"): the
pressure-controlled top wall's symplectic Euler step and the rough walls' exact sums, as pure
kernels on arrays, so that the step path (Boundary.drift, Boundary.after_forces) and the
compiled step loop (physics/steploop.py) run the same operations on the same state.

The top wall's state is one array, `state` (Y, V, V_SLOW, Y_BUILD, MOVED: its height, its
y velocity, its slow mean velocity, its height at the last list build and how far it moved
since), its constants another, `const` (DT, LOAD = P L_x, MASS = m_w L_x, DAMPING = c,
SLOW_RATE = dt / tau, V_CAP). `lines` is the walls' (y_w, normal, v_x, v_y) table the wall
kernels read, `top` the rows of the grains glued to the top wall (rough walls).
"""
import numpy as np
from numba import njit

from .ledger import EN_WALL_POWER, exact_add, read_back

Y, V, V_SLOW, Y_BUILD, MOVED = range(5)
STATE_SIZE = 5
DT, LOAD, MASS, DAMPING, SLOW_RATE, V_CAP = range(6)
CONST_SIZE = 6
TOP = 1  # the walls' rows in `lines`: 0 bottom, 1 top


@njit(cache=True)
def top_wall_drift(state, const, lines, pos, top):
    """With the grains' drift: the top wall's y by dt v, its line and its grains with it
    (set, not drifted: they stay on its line to the bit), and its move since the build."""
    y = state[Y] + const[DT] * state[V]
    state[Y] = y
    lines[TOP, 0] = y
    state[MOVED] = abs(y - state[Y_BUILD])
    for i in range(len(top)):
        pos[top[i], 1] = y


@njit(cache=True)
def top_wall_kick(state, const, f_y, lines, vel, top):
    """Once the grains' total force f_y on the top wall is known: its y velocity
    M dv/dt = f_y - P L_x - c (v - v_slow), capped at v_cap, then the slow mean, the line's and
    its grains' velocity."""
    v = state[V] + const[DT] * (f_y - const[LOAD] - const[DAMPING] * (state[V] - state[V_SLOW])) / const[MASS]
    v = min(max(v, -const[V_CAP]), const[V_CAP])
    state[V] = v
    state[V_SLOW] = state[V_SLOW] + const[SLOW_RATE] * (v - state[V_SLOW])
    lines[TOP, 3] = v
    for i in range(len(top)):
        vel[top[i], 1] = v


@njit(cache=True)
def rough_sums(rows, wall, force, vel, wall_sum, energy):
    """The force on each wall grain (from the grains it touches) into its wall's exact sums,
    and the wall's power on the grains through it, -F . v, into the wall's ledger row."""
    for i in range(len(rows)):
        a, w = rows[i], wall[i]
        exact_add(wall_sum, 2 * w, force[a, 0])
        exact_add(wall_sum, 2 * w + 1, force[a, 1])
        exact_add(energy, EN_WALL_POWER + w, -force[a, 0] * vel[a, 0])
        exact_add(energy, EN_WALL_POWER + w, -force[a, 1] * vel[a, 1])


@njit(cache=True)
def wall_totals(wall_sum, out):
    """out (n_walls, 2) = the walls' exact sums read back, from a copy (the sums themselves are
    left as the kernels wrote them): one rank's total, Strips.exact_sum's copy."""
    flat = np.empty(out.size)
    read_back(wall_sum.copy(), flat)
    for i in range(out.shape[0]):
        out[i, 0] = flat[2 * i]
        out[i, 1] = flat[2 * i + 1]
