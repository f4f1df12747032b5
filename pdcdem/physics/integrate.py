"""Time integration of rigid grains, one pass over the grains per stage.

Velocity Verlet = predict (kick dt/2, drift dt, kick dt/2 with the old forces: a prediction
of v(t+dt) for the dashpots), forces, kick_correct(dt/2).
Semi-implicit Euler (the paper's update) = forces, kick_drift (kick dt, drift dt).
A kick of h is h/m times F (and h/J times the torque), with h/m and h/J per grain taken once
per list build (`kick_factors`): the passes were bound by their divisions, and a division
per grain per pass was ~25% of their time at 5.7k grains. The factors are those same
quotients, so the trajectories are the bits of dividing every step.
guard.next_displacement2 predicts the next drift with the same operations.
"""
from numba import njit

from .guard import fill_buffer, next_displacement2, state_sum


def kick_factors(h, mass, inertia):
    """(h/m, h/J) per grain: what a kick of duration h multiplies force and torque by."""
    return h / mass, h / inertia


@njit(cache=True)
def predict(n, pos, angle, vel, spin, force, torque, h_m, h_j, dt):
    """v += h F/m; x += dt v; v += h F/m (and the same for spin and angle), h = dt/2; h_m,
    h_j: kick_factors(h)."""
    for a in range(n):
        hm = h_m[a]
        dvx = hm * force[a, 0]
        dvy = hm * force[a, 1]
        dw = h_j[a] * torque[a]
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
def kick_drift(n, pos, angle, vel, spin, force, torque, dt_m, dt_j, dt):
    """v += dt F/m, then x += dt v (semi-implicit Euler); dt_m, dt_j: kick_factors(dt)."""
    for a in range(n):
        km = dt_m[a]
        vel[a, 0] += km * force[a, 0]
        vel[a, 1] += km * force[a, 1]
        spin[a] += dt_j[a] * torque[a]
        pos[a, 0] += dt * vel[a, 0]
        pos[a, 1] += dt * vel[a, 1]
        angle[a] += dt * spin[a]


@njit(cache=True)
def kick_correct(n, vel, spin, force, torque, force_old, torque_old, h_m, h_j, pos, pos_ref, dt,
                 stats, stop, limit, warned, buf):
    """Replace a predicted kick made with the old forces by one with the new forces (h_m, h_j:
    kick_factors(dt/2)), and take the guard's sums of the final state in the same pass
    (physics/guard.py: guard_pass, whose arguments and result it shares)."""
    total = 0.0
    moved = 0.0
    for a in range(n):
        hm = h_m[a]
        vel[a, 0] += hm * (force[a, 0] - force_old[a, 0])
        vel[a, 1] += hm * (force[a, 1] - force_old[a, 1])
        spin[a] += h_j[a] * (torque[a] - torque_old[a])
        total += state_sum(a, pos, vel, spin, force, torque)
        moved = max(moved, next_displacement2(a, pos, vel, force, hm, pos_ref, dt))
    return fill_buffer(stats, total, moved, stop, limit, warned, buf), moved
