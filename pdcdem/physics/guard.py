"""The per-step guard's buffer and its non-finite check.

The guard (Simulation._guard) reduces, in one collective each step on more than one rank,
a sum (the contact kernels' stats slots) and a max (the flags it stops on, and the largest
displacement since the list build that the next drift will give, for the rebuild test). The
non-finite check is one sum of the grains' state and forces, finite only if every component
is, taken inside the velocity Verlet correction's pass: a separate pass over the grains cost
7% of a 57k-grain DEM step. The energy ledger keeps its own sums (physics/ledger.py: fold).
"""
from numba import njit

from .bundles import ST_LOST_CENTRE, ST_MAX_OVERLAP, ST_MAX_POINTS, ST_OVERFLOW, STATS_SIZE

# the flags (maxed over ranks): the squared displacement since the list build after the next
# drift, and whether any flag calls for the guard's attention (GF_ALARM)
GF_OVERLAP, GF_OVERFLOW, GF_NONFINITE, GF_MAX_POINTS, GF_LOST_CENTRE, GF_STOP, GF_MOVED, GF_ALARM = range(8)
GUARD_FLAGS = 8


@njit(cache=True)
def guard_pass(n, pos, vel, spin, force, torque, kick_m, pos_ref, dt, stats, stop, limit, warned, buf):
    """The guard's pass over the owned grains, filling its buffer (fill_buffer): the sum of
    every position, velocity, spin, force and torque component, finite only if all are (the
    non-finite check), and the largest squared displacement from pos_ref after the next
    step's kick (kick_m: its h/m per grain, integrate.kick_factors) and drift (its rebuild
    test rides on this step's reduction). Returns (alarm, displacement).
    integrate.kick_correct takes the same sums in its pass, so a velocity Verlet step needs
    no pass of its own."""
    total = 0.0
    moved = 0.0
    for a in range(n):
        total += state_sum(a, pos, vel, spin, force, torque)
        moved = max(moved, next_displacement2(a, pos, vel, force, kick_m[a], pos_ref, dt))
    return fill_buffer(stats, total, moved, stop, limit, warned, buf), moved


@njit(inline="always")
def next_displacement2(a, pos, vel, force, km, pos_ref, dt):
    """|x - x_ref|^2 of grain a after the next step's kick (km = kick time / mass, times the
    present force) and drift (dt), with the same operations as integrate.predict and
    kick_drift, so the same bits as the positions that step will give."""
    dx = pos[a, 0] + dt * (vel[a, 0] + km * force[a, 0]) - pos_ref[a, 0]
    dy = pos[a, 1] + dt * (vel[a, 1] + km * force[a, 1]) - pos_ref[a, 1]
    return dx * dx + dy * dy


@njit(cache=True)
def next_sheared2(n, pos, vel, force, kick_m, pos_ref, dt, strain, y_mid):
    """neighbours.sheared_displacement, squared, of the positions the next step's kick (kick_m:
    its h/m per grain) and drift will give, with next_displacement2's operations for them:
    the Lees-Edwards rebuild test then rides on this step's reduction instead of a collective
    of its own (strain: gamma_dot (t_next - t_build), the flow at rest at y_mid)."""
    m = 0.0
    for a in range(n):
        km = kick_m[a]
        x = pos[a, 0] + dt * (vel[a, 0] + km * force[a, 0])
        y = pos[a, 1] + dt * (vel[a, 1] + km * force[a, 1])
        dx = x - pos_ref[a, 0] - strain * (pos_ref[a, 1] - y_mid)
        dy = y - pos_ref[a, 1]
        m = max(m, dx * dx + dy * dy)
    return m


@njit(inline="always")
def state_sum(a, pos, vel, spin, force, torque):
    return pos[a, 0] + pos[a, 1] + vel[a, 0] + vel[a, 1] + spin[a] + force[a, 0] + force[a, 1] + torque[a]


@njit(inline="always")
def fill_buffer(stats, total, moved, stop, limit, warned, buf):
    """buf = [stats (summed over ranks), the GF_* flags (maxed)] (total, moved: guard_pass;
    stop: this rank's request; limit: guards.max_overlap_fraction; warned: the lost-centre
    warning was given). Returns 1 if a flag calls for the guard's attention on this rank.
    Inside the step's last pass: a kernel call of its own was half the guard's cost at 357
    grains."""
    for k in range(STATS_SIZE):
        buf[k] = stats[k]
    flags = buf[STATS_SIZE:]
    flags[GF_OVERLAP] = stats[ST_MAX_OVERLAP]
    flags[GF_OVERFLOW] = stats[ST_OVERFLOW]
    flags[GF_NONFINITE] = 0.0 if (total - total) == 0.0 else 1.0  # NaN or inf
    flags[GF_MAX_POINTS] = stats[ST_MAX_POINTS]
    flags[GF_LOST_CENTRE] = stats[ST_LOST_CENTRE]
    flags[GF_STOP] = stop
    flags[GF_MOVED] = moved
    alarm = (flags[GF_NONFINITE] > 0.0 or flags[GF_OVERFLOW] > 0.0 or flags[GF_OVERLAP] > limit or stop > 0.0
             or (flags[GF_LOST_CENTRE] > 0.0 and not warned))
    flags[GF_ALARM] = 1.0 if alarm else 0.0
    return 1 if alarm else 0
