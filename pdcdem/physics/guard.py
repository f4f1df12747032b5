"""The per-step guard's reduction buffers, filled in one pass over the owned grains.

The guard (Simulation._guard) reduces, in one collective each step, a sum (the contact
kernels' stats slots), a max (the flags it stops on) and the energy ledger's exact
accumulator (physics/ledger.py). Filling them here, in compiled code, keeps the guard to a
kernel call and that collective: the non-finite check is free, since the sum of the kinetic
energies, powers and positions is finite only if every position, velocity, spin, force and
torque is (inf * 0 = NaN catches an infinite force on a grain at rest).
"""
from numba import njit

from .dem import ST_LOST_CENTRE, ST_MAX_OVERLAP, ST_MAX_POINTS, ST_OVERFLOW
from .ledger import EN_KINETIC, exact_add

# to_max: the flags
GF_OVERLAP, GF_OVERFLOW, GF_NONFINITE, GF_MAX_POINTS, GF_LOST_CENTRE, GF_STOP = range(6)
GUARD_FLAGS = 6


@njit(cache=True)
def guard_buffers(stats, n, pos, vel, spin, force, torque, mass, inertia, stop, energy, to_sum, to_max):
    """to_sum = stats; to_max = the GF_* flags (stop: this rank's request); the kinetic
    energy into the ledger accumulator. The power of the forces (sum F.v + T w) only feeds
    the non-finite check."""
    m = stats.shape[0]
    for k in range(m):
        to_sum[k] = stats[k]
    total = 0.0
    for a in range(n):
        ke = 0.5 * (mass[a] * (vel[a, 0] * vel[a, 0] + vel[a, 1] * vel[a, 1]) + inertia[a] * spin[a] * spin[a])
        power = force[a, 0] * vel[a, 0] + force[a, 1] * vel[a, 1] + torque[a] * spin[a]
        exact_add(energy, EN_KINETIC, ke)
        total += ke + power + pos[a, 0] + pos[a, 1]
    to_max[GF_OVERLAP] = stats[ST_MAX_OVERLAP]
    to_max[GF_OVERFLOW] = stats[ST_OVERFLOW]
    to_max[GF_NONFINITE] = 0.0 if (total - total) == 0.0 else 1.0  # NaN or inf
    to_max[GF_MAX_POINTS] = stats[ST_MAX_POINTS]
    to_max[GF_LOST_CENTRE] = stats[ST_LOST_CENTRE]
    to_max[GF_STOP] = stop
