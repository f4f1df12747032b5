"""Time integration of rigid grains: kick (velocities from forces) and drift (positions).

Velocity Verlet = kick(dt/2), drift(dt), kick(dt/2) with the old forces (a prediction of
v(t+dt) for the dashpots), forces, kick_correct(dt/2).
Semi-implicit Euler (the paper's update) = forces, kick(dt), drift(dt).
"""
from numba import njit

from .guard import state_sum


@njit(cache=True)
def kick(n, vel, spin, force, torque, mass, inertia, h):
    for a in range(n):
        vel[a, 0] += h * force[a, 0] / mass[a]
        vel[a, 1] += h * force[a, 1] / mass[a]
        spin[a] += h * torque[a] / inertia[a]


@njit(cache=True)
def drift(n, pos, angle, vel, spin, h):
    for a in range(n):
        pos[a, 0] += h * vel[a, 0]
        pos[a, 1] += h * vel[a, 1]
        angle[a] += h * spin[a]


@njit(cache=True)
def kick_correct(n, vel, spin, force, torque, force_old, torque_old, mass, inertia, h, pos):
    """Replace a predicted kick made with the old forces by one with the new forces; returns
    the guard's non-finite check sum of the final state (physics/guard.py: grain_sums)."""
    total = 0.0
    for a in range(n):
        vel[a, 0] += h * (force[a, 0] - force_old[a, 0]) / mass[a]
        vel[a, 1] += h * (force[a, 1] - force_old[a, 1]) / mass[a]
        spin[a] += h * (torque[a] - torque_old[a]) / inertia[a]
        total += state_sum(a, pos, vel, spin, force, torque)
    return total
