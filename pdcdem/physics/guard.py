"""The per-step guard's reduction buffers, its non-finite check and the kinetic energy.

The guard (Simulation._guard) reduces, in one collective each step, a sum (the contact
kernels' stats slots), a max (the flags it stops on) and the energy ledger's exact
accumulator (physics/ledger.py). The non-finite check is one sum of the grains' state and
forces, finite only if every component is, taken inside the velocity Verlet correction's
pass; the exact kinetic energy (~3 ns a grain) only on the steps the ledger reads it. A
separate pass over the grains for either cost 7% of a 57k-grain DEM step.
"""
from numba import njit

from .dem import ST_LOST_CENTRE, ST_MAX_OVERLAP, ST_MAX_POINTS, ST_OVERFLOW
from .ledger import EN_KINETIC, exact_add

# to_max: the flags, and the squared displacement since the list build after the next drift
GF_OVERLAP, GF_OVERFLOW, GF_NONFINITE, GF_MAX_POINTS, GF_LOST_CENTRE, GF_STOP, GF_MOVED = range(7)
GUARD_FLAGS = 7


@njit(cache=True)
def grain_sums(n, pos, vel, spin, force, torque, mass, pos_ref, kick, dt):
    """(sum of every position, velocity, spin, force and torque component of the owned
    grains, largest squared displacement from pos_ref after the next step's drift). The sum
    is finite only if all are (the non-finite check); the displacement decides the next
    step's list rebuild, so that test rides on this step's reduction. integrate.kick_correct
    takes both in its pass, so a velocity Verlet step needs no pass of its own."""
    total = 0.0
    moved = 0.0
    for a in range(n):
        total += state_sum(a, pos, vel, spin, force, torque)
        moved = max(moved, next_displacement2(a, pos, vel, force, mass, pos_ref, kick, dt))
    return total, moved


@njit(inline="always")
def next_displacement2(a, pos, vel, force, mass, pos_ref, kick, dt):
    """|x - x_ref|^2 of grain a after the next step's kick (by `kick` seconds of the present
    force) and drift (dt), with the same operations as integrate.predict / kick_drift, so
    the same bits as the positions that step will give."""
    dx = pos[a, 0] + dt * (vel[a, 0] + kick * force[a, 0] / mass[a]) - pos_ref[a, 0]
    dy = pos[a, 1] + dt * (vel[a, 1] + kick * force[a, 1] / mass[a]) - pos_ref[a, 1]
    return dx * dx + dy * dy


@njit(inline="always")
def state_sum(a, pos, vel, spin, force, torque):
    return pos[a, 0] + pos[a, 1] + vel[a, 0] + vel[a, 1] + spin[a] + force[a, 0] + force[a, 1] + torque[a]


@njit(cache=True)
def kinetic_energy(n, vel, spin, mass, inertia, energy):
    """The owned grains' kinetic energy into the ledger accumulator (exact: physics/ledger.py),
    on the steps the ledger reads it."""
    for a in range(n):
        exact_add(energy, EN_KINETIC, 0.5 * (mass[a] * (vel[a, 0] * vel[a, 0] + vel[a, 1] * vel[a, 1])
                                            + inertia[a] * spin[a] * spin[a]))


@njit(cache=True)
def guard_buffers(stats, total, moved, stop, to_sum, to_max):
    """to_sum = stats; to_max = the GF_* flags (total, moved: grain_sums; stop: this rank's request)."""
    for k in range(stats.shape[0]):
        to_sum[k] = stats[k]
    to_max[GF_OVERLAP] = stats[ST_MAX_OVERLAP]
    to_max[GF_OVERFLOW] = stats[ST_OVERFLOW]
    to_max[GF_NONFINITE] = 0.0 if (total - total) == 0.0 else 1.0  # NaN or inf
    to_max[GF_MAX_POINTS] = stats[ST_MAX_POINTS]
    to_max[GF_LOST_CENTRE] = stats[ST_LOST_CENTRE]
    to_max[GF_STOP] = stop
    to_max[GF_MOVED] = moved
