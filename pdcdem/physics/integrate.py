"""Time integration of rigid grains, one pass over the grains per stage.

Velocity Verlet = predict (kick dt/2, drift dt, kick dt/2 with the old forces: a prediction
of v(t+dt) for the dashpots), forces, kick_correct(dt/2).
Semi-implicit Euler (the paper's update) = forces, kick_drift (kick dt, drift dt).
One pass over the grains per stage, and one division per grain for each of the mass and
the moment of inertia (h/m times F, not h F/m per component): the passes are bound by their
divisions. guard.next_displacement2 predicts the next drift with the same operations.
"""
from numba import njit

from .guard import fill_buffer, next_displacement2, state_sum


@njit(cache=True)
def predict(n, pos, angle, vel, spin, force, torque, mass, inertia, h, dt):
    """v += h F/m; x += dt v; v += h F/m (and the same for spin and angle), h = dt/2."""
    for a in range(n):
        hm = h / mass[a]
        dvx = hm * force[a, 0]
        dvy = hm * force[a, 1]
        dw = (h / inertia[a]) * torque[a]
        vx = vel[a, 0] + dvx
        vy = vel[a, 1] + dvy
        w = spin[a] + dw
        pos[a, 0] += dt * vx
        pos[a, 1] += dt * vy
        angle[a] += dt * w
        vel[a, 0] = vx + dvx
        vel[a, 1] = vy + dvy
        spin[a] = w + dw


@njit(cache=True)
def kick_drift(n, pos, angle, vel, spin, force, torque, mass, inertia, dt):
    """v += dt F/m, then x += dt v (semi-implicit Euler)."""
    for a in range(n):
        km = dt / mass[a]
        vel[a, 0] += km * force[a, 0]
        vel[a, 1] += km * force[a, 1]
        spin[a] += (dt / inertia[a]) * torque[a]
        pos[a, 0] += dt * vel[a, 0]
        pos[a, 1] += dt * vel[a, 1]
        angle[a] += dt * spin[a]


@njit(cache=True)
def kick_correct(n, vel, spin, force, torque, force_old, torque_old, mass, inertia, h, pos, pos_ref, dt,
                 stats, stop, limit, warned, buf):
    """Replace a predicted kick made with the old forces by one with the new forces, and take
    the guard's sums of the final state in the same pass (physics/guard.py: guard_pass, whose
    arguments and result it shares)."""
    total = 0.0
    moved = 0.0
    for a in range(n):
        hm = h / mass[a]
        vel[a, 0] += hm * (force[a, 0] - force_old[a, 0])
        vel[a, 1] += hm * (force[a, 1] - force_old[a, 1])
        spin[a] += (h / inertia[a]) * (torque[a] - torque_old[a])
        total += state_sum(a, pos, vel, spin, force, torque)
        moved = max(moved, next_displacement2(a, pos, vel, force, hm, pos_ref, dt))
    return fill_buffer(stats, total, moved, stop, limit, warned, buf), moved
