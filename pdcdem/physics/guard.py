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

# to_max: the flags
GF_OVERLAP, GF_OVERFLOW, GF_NONFINITE, GF_MAX_POINTS, GF_LOST_CENTRE, GF_STOP = range(6)
GUARD_FLAGS = 6


@njit(cache=True)
def grain_sums(n, pos, vel, spin, force, torque):
    """The sum of every position, velocity, spin, force and torque component of the owned
    grains: finite only if all are (the non-finite check; integrate.kick_correct takes the
    same sum in its pass, so a velocity Verlet step needs no pass of its own)."""
    total = 0.0
    for a in range(n):
        total += state_sum(a, pos, vel, spin, force, torque)
    return total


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
def guard_buffers(stats, total, stop, to_sum, to_max):
    """to_sum = stats; to_max = the GF_* flags (total: grain_sums; stop: this rank's request)."""
    for k in range(stats.shape[0]):
        to_sum[k] = stats[k]
    to_max[GF_OVERLAP] = stats[ST_MAX_OVERLAP]
    to_max[GF_OVERFLOW] = stats[ST_OVERFLOW]
    to_max[GF_NONFINITE] = 0.0 if (total - total) == 0.0 else 1.0  # NaN or inf
    to_max[GF_MAX_POINTS] = stats[ST_MAX_POINTS]
    to_max[GF_LOST_CENTRE] = stats[ST_LOST_CENTRE]
    to_max[GF_STOP] = stop
