"""Benchmark: grain-steps per second of DEM and DCDEM in two regimes, side by side with LAMMPS
on the same grains, written to docs/bench.md. A measurement, never a test.

    python -m pdcdem bench                    the full page (it says how long it took)
    python -m pdcdem bench --quick            the whole pipeline on small cells (under a minute)
    python -m pdcdem bench --no-lammps -o -   print the page instead of writing docs/bench.md

Dilute: the paper's shear cell (357 grains in 1 m x 1 m, walls at -0.5/+0.5 m/s) and larger
periodic cells at the same area fraction (5712 grains in 4 m x 4 m, 57120 in 16 m x 10 m),
from the random packing's first collisions (0.04-0.09 contacts per grain).

Dense: a triangular lattice of R = 0.02 m disks at solid fraction 0.80 (5712 and 57120 grains)
in a Lees-Edwards cell sheared at 2 /s, with 0.05 m/s of seeded noise on the linear profile.
It is warmed once per size by a DEM run of exactly one seam period (L_x / (gamma_dot L_y):
the Lees-Edwards images are back in line, so the warmed grains are a state any run, pdcdem's
or LAMMPS's, can start from with no shift); every dense case, DEM, DCDEM and LAMMPS, starts
from that state (tangential springs empty). time.dt is t_c/15 rounded down to fit the period
a whole number of times. DCDEM runs with dcdem.candidate_radius = ds_plus_overlap (`ds`
loses the contact centre in this pack: docs/model.md).

Each case runs in its own process (`mpiexec -n RANKS python -m pdcdem.bench case ...`): warm
steps (numba cache loaded, springs formed), then REPEATS timed segments whose median is taken,
with the step time split by the Simulation timers; after each segment one untimed step
measures the contacts per grain and the contact pressure (contact log). Every case runs
ROUNDS times, the rounds one after the other, and its median round is reported. LAMMPS runs
the same grains with the same contact law, dt, cell and number of steps (pdcdem/io/lammps.py).
Before the rounds a small dense case (1428 grains) is run by both codes from the same warmed
state and from independent starts to check that they agree physically (check_agreement).

The HDF5 writers have their own benchmark, `snapshot_bench()` (pdcdem/io/bench.py), also
reachable from here.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

from .recorders.base import Periodic, Recorder

ROOT = Path(__file__).resolve().parents[1]
# name -> (grains.count, domain.length_x, domain.length_y): the area fraction of the paper's cell
CELLS = {357: (357, 1.0, 1.0), 5712: (5712, 4.0, 4.0), 57120: (57120, 16.0, 10.0)}
POINTS = (30, 90, 300)
# grain-steps per timed segment of the dilute rows, the same for every method and LAMMPS:
# each N's cases then time the same steps of the same flow (its first collisions thin out over
# the first thousands of steps); at 57k grains still ~100 steps (~9 list builds)
WORK = 6e6
SNAPSHOTS = 5  # written after the dilute timed segments to time the output
# m/s of random grain velocity on top of the linear shear profile (dilute): the first
# collisions within the warm steps instead of after ~1 s of shearing
FLUCTUATION = 0.2

# dense lattices: N -> (columns, rows); rows even, so the lattice is periodic in y too
LATTICES = {480: (24, 20), 1428: (42, 34), 5712: (84, 68), 57120: (255, 224)}
DENSE = (5712, 57120)
DENSE_QUICK = 480
CHECK = 1428  # the LAMMPS agreement check
DENSE_RADIUS, DENSE_FRACTION, DENSE_SHEAR, DENSE_NOISE = 0.02, 0.80, 2.0, 0.05
DENSE_CANDIDATE = "ds_plus_overlap"
# grain-steps per dense timed segment: DEM and LAMMPS (5712: 420 steps, 57120: 42), DCDEM
# (half: its step costs several DEM steps; at 57120 grains a quarter, 10 steps, left the
# 2-rank rows at the mercy of one slow step); at least MIN_DENSE_STEPS
DENSE_WORK = {"dem": 2.4e6, "dcdem": 1.2e6}
MIN_DENSE_STEPS = 10
CHECK_STEPS, CHECK_EVERY, CHECK_EARLY = 40000, 10, 100
# the LAMMPS agreement check (check_agreement): CHECK_STARTS independent starts per friction
# (the warmed state plus seeded velocity noise) of CHECK_STEPS steps each in both codes, the
# first sixth of each dropped (the warmed state's transient). The unit of the error bar is one
# start's mean: in this small frictional pack the pressure swings by a factor of two over
# episodes of ~10^4 steps (integrated correlation time ~1500 steps), so block errors inside one
# run of a few thousand steps were 2-3x too small (docs/bench.md, "Do the two codes agree?")
CHECK_STARTS, CHECK_SEED = 4, 1000
# the verdict: a difference is resolved beyond CHECK_T combined standard errors (the two-sided
# 95% quantile of Student's t at the ~6 degrees of freedom of two 4-start means); "agree" also
# needs the resolution CHECK_T sigma within CHECK_RESOLUTION, else the check cannot tell
CHECK_T, CHECK_RESOLUTION = 2.45, 0.10
# the same law in both codes (pdcdem with LAMMPS's slip reset and its half-step velocities,
# which are semi-implicit Euler's): one trajectory, the first CHECK_EARLY steps within CHECK_SAME.
# Not closer: the two start differently (LAMMPS half-kicks from set-up forces whose shear history
# is not advanced, semi-implicit Euler kicks fully), dt^2 F/2m apart, and at mu = 0 nothing damps
# that (up to 0.6% in the pressure over the first 50 steps at N = 1428, 2e-5 at mu = 0.5)
CHECK_SAME_LAW = ("contact.slip_reset=force", "time.integrator=semi_implicit_euler")
CHECK_SAME = 0.01
# the floor of one DCDEM point pair (dcdem_pair_forces' inner loops): flops of the distance
# test, the partner's chord normal (a sqrt and a division), the symmetric overlap, alpha (x^4
# by fused multiply-adds), the point velocities, the normal and tangential forces with the Coulomb cap and the
# ledger's weighted terms; bytes read and written (partner point and its two neighbours, five
# per-partner scratch values written and read back), all from L1 at these sizes
PAIR_FLOPS, PAIR_BYTES = 100, 130
# the paper's 2-grain oblique impact (its scene, with the impact recorder and energy ledger, no
# file output), run IMPACT_RUNS times in one process after one untimed run; issue 18 asked for
# it 3x faster than at commit d3eb7f2 (before the compiled step loop): these us per step, CPU
# time, the same runs of the same scene on that commit on this machine (2026-12-25, load 0.4)
IMPACT_RUNS = 5
IMPACT_BEFORE = {"dem": 342.0, "dcdem": 387.0}
FLOPS_PER_CYCLE = 2  # a scalar core with two FP pipes, no SIMD (numba does not vectorise this loop)


def _scene_overrides(n: int, method: str, points: int | None) -> list[str]:
    count, lx, ly = CELLS[n]
    sets = [f"scene.method={method}", f"grains.count={count}", f"domain.length_x={lx}",
            f"domain.length_y={ly}", f"initial.fluctuation={FLUCTUATION}", "output.progress=false",
            "time.t_end=1000.0"]
    if points:
        sets.append(f"dcdem.points={points}")
    return sets


def _dense_overrides(n: int, method: str, points: int | None, dt: float, extra=()) -> list[str]:
    lx, ly = lattice_box(n)
    sets = [f"scene.method={method}", f"grains.count={n}", f"grains.radius={DENSE_RADIUS}", f"domain.length_x={lx!r}",
            f"domain.length_y={ly!r}", f"domain.shear_rate={DENSE_SHEAR}", f"time.dt={dt!r}", "output.progress=false",
            "output.profiles=false", "time.t_end=1000.0"]
    if points:
        sets += [f"dcdem.points={points}", f"dcdem.candidate_radius={DENSE_CANDIDATE}"]
    return sets + list(extra)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def snapshot_bench(*args, **kwargs):
    """The collective writers' benchmark: see pdcdem.io.bench.snapshot_bench."""
    from .io.bench import snapshot_bench as bench
    return bench(*args, **kwargs)


# ---------------------------------------------------------------- the dense state
def lattice_spacing() -> float:
    """Centre spacing of the triangular lattice at DENSE_FRACTION (pi/sqrt(12) at contact)."""
    return 2.0 * DENSE_RADIUS * math.sqrt(math.pi / (2.0 * math.sqrt(3.0)) / DENSE_FRACTION)


def lattice_box(n: int) -> tuple[float, float]:
    cols, rows = LATTICES[n]
    a = lattice_spacing()
    return cols * a, rows * a * math.sqrt(3.0) / 2.0


def dense_lattice(n: int, seed: int = 1):
    """(pos, vel, radius) of the dense lattice of n grains (LATTICES): rows of `cols` grains,
    every other row offset by half a spacing; the linear Lees-Edwards profile
    gamma_dot (y - L_y/2) plus DENSE_NOISE m/s of seeded normal noise per component."""
    cols, rows = LATTICES[n]
    a = lattice_spacing()
    lx, ly = lattice_box(n)
    j, i = np.divmod(np.arange(cols * rows), cols)
    pos = np.stack([(i + 0.5 * (j % 2) + 0.25) * a, (j + 0.5) * (ly / rows)], axis=1)
    vel = np.zeros_like(pos)
    vel[:, 0] = DENSE_SHEAR * (pos[:, 1] - 0.5 * ly)
    vel += np.random.default_rng(seed).normal(0.0, DENSE_NOISE, vel.shape)
    return pos, vel, np.full(len(pos), DENSE_RADIUS)


def warm_schedule(n: int) -> tuple[float, int]:
    """(dt, steps) of the warm-up: one seam period L_x / (gamma_dot L_y) in a whole number of
    steps of at most t_c / steps_per_collision (the scene's default, 15)."""
    from . import scene as scn
    from .initial import grain_mass
    from .simulation import contact_time
    s = scn.load("lees_edwards_shear", _dense_overrides(n, "dem", None, 1.0))
    m = float(grain_mass(s, np.array([DENSE_RADIUS]))[0][0])
    dt0 = contact_time(s["contact.k_n"], s["contact.e_n"], m / 2) / s["time.steps_per_collision"]
    lx, ly = lattice_box(n)
    period = lx / (DENSE_SHEAR * ly)
    steps = math.ceil(period / dt0)
    return period / steps, steps


def prepare_main(argv) -> int:
    """`python -m pdcdem.bench prepare --n N --out FILE.npz` (under mpiexec): the warmed dense
    state of N grains, the DEM run of one seam period from the lattice."""
    p = argparse.ArgumentParser(prog="python -m pdcdem.bench prepare")
    p.add_argument("--n", type=int, required=True, choices=sorted(LATTICES))
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    from mpi4py import MPI

    from . import scene as scn
    from .physics.bundles import ST_CONTACTS
    from .simulation import InitialState, Simulation
    n = args.n
    dt, steps = warm_schedule(n)
    s = scn.load("lees_edwards_shear", _dense_overrides(n, "dem", None, dt))
    pos, vel, radius = dense_lattice(n)
    t0 = time.perf_counter()
    sim = Simulation(s, MPI.COMM_WORLD, initial=InitialState(pos, vel, radius))
    sim.run(steps, progress=False)
    z = float(sim.stats[ST_CONTACTS]) / n
    rows = sim.global_rows()
    shift = sim.box.le_shift(sim.t)
    if rows is not None:
        lx, ly = lattice_box(n)
        residual = min(abs(shift), abs(lx - abs(shift)))
        if residual > 1e-9 * lx:
            raise RuntimeError(f"prepare: the seam is {residual:.3g} m out of line after {steps} steps")
        pos, vel = rows["pos"].copy(), rows["vel"].copy()
        # grains past the seam since the last build: one cell down (or up), the images'
        # shift (a whole L_x) dropped, the velocity jump applied, as the next build would
        up, down = pos[:, 1] >= ly, pos[:, 1] < 0.0
        pos[up, 1] -= ly
        vel[up, 0] -= DENSE_SHEAR * ly
        pos[down, 1] += ly
        vel[down, 0] += DENSE_SHEAR * ly
        pos[:, 0] = np.mod(pos[:, 0], lx)
        pos[pos[:, 0] >= lx, 0] = 0.0
        np.savez(args.out, pos=pos, vel=vel, angle=rows["angle"], spin=rows["spin"], radius=rows["radius"],
                 dt=dt, steps=steps, ranks=MPI.COMM_WORLD.size, contacts_per_grain=z,
                 seconds=time.perf_counter() - t0, length_x=lx, length_y=ly)
    return 0


def prepare(py: str, n: int, folder: Path, ranks: int | None = None) -> dict:
    """The warmed state of n grains in folder/dense_N.npz (made once per bench run), on 2 ranks
    from 5000 grains (the same bits on any number of ranks), else on 1."""
    path = folder / f"dense_{n}.npz"
    ranks = ranks or (2 if n >= 5000 else 1)
    if not path.exists():
        cmd = _mpiexec() + ["-n", str(ranks), py, "-m", "pdcdem.bench", "prepare", "--n", str(n), "--out", str(path)]
        r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=7200)
        if r.returncode or not path.exists():
            raise RuntimeError(f"dense warm-up failed ({' '.join(cmd)}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    with np.load(path) as f:
        return {"path": path, "dt": float(f["dt"]), "steps": int(f["steps"]), "n": n,
                "ranks": int(f["ranks"]) if "ranks" in f else 0,
                "contacts_per_grain": float(f["contacts_per_grain"]), "seconds": float(f["seconds"])}


# ---------------------------------------------------------------- one case (inside mpiexec)
def run_case(args) -> dict | None:
    """Runs on every rank; returns the result on rank 0."""
    import resource

    from mpi4py import MPI

    from . import scene as scn
    from .io.h5md import Output
    from .physics.bundles import ST_CONTACTS, ST_POINTS
    from .recorders import Snapshots
    from .simulation import InitialState, Simulation

    comm = MPI.COMM_WORLD
    s = scn.load(args.scene, args.set)
    initial = None
    if args.initial:
        with np.load(args.initial) as f:
            initial = InitialState(f["pos"], f["vel"], f["radius"], f["angle"], f["spin"])
    rss0 = _rss_bytes()
    t0 = time.perf_counter()
    sim = Simulation(s, comm, initial=initial)
    init = time.perf_counter() - t0
    n = int(sim.strips.sum([len(sim.grains)])[0])
    area = float(s["domain.length_x"] * s["domain.length_y"])
    series = []
    if args.probe_every:  # the agreement check: contacts and pressure along the run
        probe = sim.add_recorder(Probe(args.probe_every, n, area))
        sim.run(args.warm)
        series = probe.rows
        sim.remove_recorder(probe)
    else:
        sim.run(args.warm)
    segments, timers, contacts, pressure, points = [], [], [], [], []
    builds, looped = sim.rebuilds, sim.loop.steps
    for _ in range(args.repeats):
        sim.timers = dict.fromkeys(sim.timers, 0.0)
        comm.Barrier()
        t0 = time.perf_counter()
        sim.run(args.steps)
        wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        segments.append(wall)
        # the split of the slowest rank (the one with the most time in its timers): what the step waits for
        split = comm.allgather({k: v / args.steps for k, v in sim.timers.items()})
        timers.append(max(split, key=lambda t: sum(t.values())))
        # one untimed step with the contact log: contacts a grain has (each grain counts its
        # own) and the contact pressure
        probe = sim.add_recorder(Probe(1, n, area))
        sim.run(1)
        sim.remove_recorder(probe)
        _, z, p = probe.rows[-1]
        contacts.append(z)
        pressure.append(p)
        points.append(float(sim.stats[ST_POINTS]))
    builds = sim.rebuilds - builds  # neighbour-list builds in the timed segments (and probe steps)
    looped = sim.loop.steps > looped  # the segments ran in the compiled loop (one rank)
    pairs = None
    if sim.dcdem:  # the point pairs of the last step's forces, counted from its state
        local = count_point_pairs(sim)
        pairs = [float(x) for x in sim.strips.sum(list(local))] + [float(sim.stats[ST_CONTACTS])]
    split = None
    if looped:
        split = split_segment(sim, args.steps)
        timers = [loop_split(t, split) for t in timers]
    peak = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss0, op=MPI.SUM)
    output = float("nan")
    if args.snapshots:
        with tempfile.TemporaryDirectory() if comm.rank == 0 else _Null() as tmp:
            tmp = comm.bcast(tmp, root=0)
            out = Output.of(sim, Path(tmp) / "bench.h5")
            sim.add_recorder(Snapshots(out, 0.5 * sim.dt))  # a snapshot every step from here on
            sim.run(args.snapshots - 1)
            comm.Barrier()
            output = out.seconds / args.snapshots
    if comm.rank:
        return None
    k = int(np.argsort(segments)[len(segments) // 2])  # the median segment, with its timers
    res = {"n": n, "ranks": comm.size, "method": s["scene.method"],
           "points": s["dcdem.points"] if s.is_dcdem else None, "dt": sim.dt, "steps": args.steps,
           "warm": args.warm, "segments": segments, "median": segments[k], "timers": timers[k],
           "contacts_per_grain": contacts[k], "pressure": pressure[k], "init": init, "rss_per_grain": peak / n,
           "output_per_snapshot": output, "skin": sim.skin, "series": series,
           "steps_per_build": args.repeats * (args.steps + 1) / max(builds, 1), "step_path_split": split,
           "candidate_radius": s["dcdem.candidate_radius"] if s.is_dcdem else None}
    if pairs is not None:
        # (the kernel's count of the step counted: the split segment and the snapshots run on)
        res.update(contact_sides=pairs[5], points_in_contact=points[k],
                   point_pairs_found=pairs[0], point_pairs_evaluated=pairs[1], points_counted=pairs[2],
                   sides_counted=pairs[3], recall_reads=pairs[4])
    return res


def split_segment(sim, steps: int) -> dict:
    """The step path's timers per step over `steps` more steps of the same run
    (compiled_loop off for them): the split of a row whose timed segments ran in the loop,
    which times its steps as one part."""
    why, sim.loop.why_not = sim.loop.why_not, "the bench's split segment (the step path, timed by phase)"
    sim.timers = dict.fromkeys(sim.timers, 0.0)
    try:
        sim.run(steps)
    finally:
        sim.loop.why_not = why
    return {k: v / steps for k, v in sim.timers.items()}


def loop_split(timers: dict, split: dict) -> dict:
    """The timers of a segment in the compiled loop, split: its list builds (`neighbours`,
    `halo`) are timed in the loop itself, `contacts` is the step path's (the same force kernel,
    timed by phase in split_segment), and `integrate` the rest of the loop's compiled steps (kick,
    drift, halo refresh, guard, energy ledger); Python between the loop's calls stays `other`."""
    loop = timers.get("loop", 0.0)
    contacts = min(split.get("contacts", 0.0), loop)
    out = {k: v for k, v in timers.items() if k != "loop"}
    # the few steps of the segment on the step path (a recorder's) keep their integrate and
    # guard; their contacts are in `contacts` already (the step path's per step, every step)
    out.update(contacts=contacts, integrate=loop - contacts + timers.get("integrate", 0.0) + timers.get("guard", 0.0),
               guard=0.0)
    return out


class Probe(Recorder):
    """Recorder of the contacts per grain and the contact pressure
    P = -(1 / 2A) sum_rows f . r (compressive positive, force per length; analysis/stress.py's
    sign) at every `every`-th step, from the step's statistics and its contact log."""
    wants_contacts = True  # the force kernels keep the contact log at the steps it is due

    def __init__(self, every: int, n: int, area: float):
        super().__init__(Periodic(every))
        self.n, self.area, self.rows = n, area, []

    def record(self, sim):
        from .analysis.stress import C_RX, C_RY, row_forces
        from .physics.bundles import ST_CONTACTS
        log, overflow = sim.forces.contact_log(sim)
        f = row_forces(log)
        virial = float(np.sum(f[:, 0] * log[:, C_RX] + f[:, 1] * log[:, C_RY]))
        virial, bad = sim.strips.sum([virial, overflow])
        if bad:
            raise RuntimeError("bench probe: the contact log overflowed (raise contact.history_slots)")
        self.rows.append((sim.step_count, float(sim.stats[ST_CONTACTS]) / self.n, -virial / (2.0 * self.area)))


@njit(cache=True)
def _count_point_pairs(pos, angle, radius, owner, index, n_p, candidate, measure):
    """From one step's state, the DCDEM point pairs of every listed pair (a, b): found (point
    j of B within the candidate radius of point i of A), evaluated (of those, overlap > 0 and
    |n_i . n_j| > 0: dcdem_pair_forces computes their force), points i with an evaluated pair,
    grain sides with one (contacts as ST_CONTACTS counts them), and the slot reads of the
    springs' recall (for each point in contact, a scan of its grain's springs: sum over grains
    of points in contact x springs, halved for a hit at a random place)."""
    step = 2.0 * math.pi / n_p
    found = evaluated = pts = sides = 0
    per_grain = np.zeros(len(pos), np.int64)
    for s in range(len(index)):
        a, b = owner[s], index[s]
        dxab, dyab = pos[b, 0] - pos[a, 0], pos[b, 1] - pos[a, 1]
        d = math.sqrt(dxab * dxab + dyab * dyab)
        ds_a, ds_b = step * radius[a], step * radius[b]
        overlap = radius[a] + radius[b] - d
        reach = ds_a + (overlap if candidate == 1 and overlap > 0.0 else 0.0)
        if d >= radius[a] + radius[b] + reach:
            continue
        k0 = int(round((math.atan2(dyab, dxab) - angle[a]) / step))
        kw = min(n_p // 2, int(math.ceil(math.pi / 2 / step)) + 1)
        jw = min(n_p // 2, int(math.ceil(2.0 * reach / ds_b)) + 2)
        n_pair = 0
        for k in range(k0 - kw, k0 + kw + 1):
            phi = angle[a] + step * k
            nix, niy = math.cos(phi), math.sin(phi)
            rix, riy = pos[a, 0] + radius[a] * nix, pos[a, 1] + radius[a] * niy
            if (rix - pos[b, 0]) ** 2 + (riy - pos[b, 1]) ** 2 >= (radius[b] + reach) ** 2:
                continue
            j0 = int(round((math.atan2(riy - pos[b, 1], rix - pos[b, 0]) - angle[b]) / step))
            m = 0
            for j in range(j0 - jw, j0 + jw + 1):
                psi = angle[b] + step * j
                njx, njy = math.cos(psi), math.sin(psi)
                rjx, rjy = pos[b, 0] + radius[b] * njx, pos[b, 1] + radius[b] * njy
                if (rix - rjx) ** 2 + (riy - rjy) ** 2 >= reach * reach:
                    continue
                found += 1
                own = (rix - rjx) * nix + (riy - rjy) * niy
                partner = (rjx - rix) * njx + (rjy - riy) * njy
                dx = own if measure == 0 else partner if measure == 1 else 0.5 * (own + partner)
                if dx > 0.0 and abs(nix * njx + niy * njy) > 0.0:
                    m += 1
            evaluated += m
            if m:
                n_pair += 1
        if n_pair:
            pts += n_pair
            sides += 1
            per_grain[a] += n_pair
    reads = 0.0
    for a in range(len(pos)):
        reads += 0.5 * per_grain[a] * per_grain[a]
    return found, evaluated, pts, sides, reads


def count_point_pairs(sim) -> tuple:
    """This rank's (found, evaluated, points, sides, recall reads) of the last force step
    (_count_point_pairs; a count for the bench's cost table, not used by any result)."""
    if sim.lists is None:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    _, index, owner, _ = sim.lists
    asm = sim.asm
    return tuple(float(x) for x in _count_point_pairs(asm.pos, asm.angle, asm.radius, owner, index, sim.n_points,
                                                      sim.forces.candidate, sim.forces.measure))


class _Null:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


# ---------------------------------------------------------------- LAMMPS
def lammps_binary() -> list[str] | None:
    for name in ("lmp", "lmp_serial", "lmp_mpi"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def _law(s):
    """(k_n, k_t, mu, beta, C_t/C_n) of the scene's contact law as pdcdem runs it."""
    from .contact import damping_beta
    c = s.contact
    k_t = c.k_t if c.k_t is not None else c.k_n * 2 * (1 - c.poisson) / (2 - c.poisson)
    ct_ratio = c.damping_t_ratio if c.damping_t_ratio is not None else math.sqrt(k_t / c.k_n)
    return float(c.k_n), float(k_t), float(c.mu), float(damping_beta(c.e_n)), float(ct_ratio)


def lammps_inputs(folder: Path, n: int, steps: int, warm: int, repeats: int, dense: dict | None = None,
                  sample_every: int | None = None, extra=()) -> dict:
    """Data file and input script of pdcdem's DEM case with N grains from pdcdem's own initial
    state and contact law (so both codes integrate the same grains): the dilute shear cell
    (walls), or with `dense` (prepare()'s result) the warmed dense Lees-Edwards state."""
    from . import initial
    from . import scene as scn
    from .io import lammps
    from .simulation import contact_time

    if dense is None:
        s = scn.load("shear_cell", _scene_overrides(n, "dem", None))
        pos, vel, radius = initial.random_pack(s)
        spin = None
        mass, _ = initial.grain_mass(s, radius)
        light = np.sort(mass)[:2]
        dt = float(contact_time(s["contact.k_n"], s["contact.e_n"], light[0] * light[1] / (light[0] + light[1]))
                   / s["time.steps_per_collision"])
    else:
        s = scn.load("lees_edwards_shear", _dense_overrides(n, "dem", None, dense["dt"], extra))
        with np.load(dense["path"]) as f:
            pos, vel, radius, spin = f["pos"], f["vel"], f["radius"], f["spin"]
        mass, _ = initial.grain_mass(s, radius)
        dt = dense["dt"]
    m = float(mass[0])
    if not np.allclose(mass, m):
        raise ValueError("the LAMMPS side assumes equal grains")
    k_n, k_t, mu, beta, ct_ratio = _law(s)
    lx, ly = float(s["domain.length_x"]), float(s["domain.length_y"])
    r = float(radius[0])
    areal = float(s["grains.density"] * s["grains.thickness"])  # mass per area of a disk
    skin = 0.3 * r  # pdcdem's default neighbours.skin (0.3 R_min)
    common = dict(k_n=k_n, k_t=k_t, mu=mu, beta=beta, ct_ratio=ct_ratio, mass=m, areal_density=areal, dt=dt, skin=skin,
                  warm=warm, steps=steps, repeats=repeats, sample_every=sample_every)
    if dense is None:
        lammps.write_data(folder / "cell.data", pos, vel, radius, areal, lx, (-r, ly + r), title="pdcdem shear cell")
        script = lammps.deck(boundary="walls", walls=((0.0, s["domain.wall_velocity_bottom"]),
                                                       (ly, s["domain.wall_velocity_top"])), **common)
    else:
        lammps.write_data(folder / "cell.data", pos, vel, radius, areal, lx, (0.0, ly), tilt=0.0, spin=spin,
                          title="pdcdem dense Lees-Edwards state")
        script = lammps.deck(boundary="lees_edwards", shear_rate=float(s["domain.shear_rate"]), **common)
    (folder / "in.cell").write_text(script)
    return {"dt": dt, "n": n, "skin": skin}


def run_lammps(lmp: list[str], n: int, ranks: int, steps: int, warm: int, repeats: int, dense: dict | None = None,
               sample_every: int | None = None, extra=()) -> dict:
    from .io.lammps import parse_log
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        info = lammps_inputs(folder, n, steps, warm, repeats, dense, sample_every, extra)
        launcher = []
        if ranks > 1:  # Debian's lmp is built with Open MPI
            mpirun = shutil.which("mpirun.openmpi") or shutil.which("mpirun")
            launcher = [mpirun, "-n", str(ranks)]
        cmd = launcher + lmp + ["-in", "in.cell", "-log", "log.lammps", "-screen", "none"]
        env = dict(_env(), OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                   OMPI_MCA_rmaps_base_oversubscribe="1")
        r = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=7200)
        log = (folder / "log.lammps").read_text() if (folder / "log.lammps").exists() else ""
        if r.returncode:
            raise RuntimeError(f"LAMMPS failed ({' '.join(cmd)}): {r.stderr[-800:]}{log[-1500:]}")
    got = parse_log(log)
    loops = got["loops"]
    if len(loops) != repeats + 1 or len(got["thermo"]) != repeats + 1:
        raise RuntimeError(f"LAMMPS log has {len(loops)} loop times and {len(got['thermo'])} thermo blocks, "
                           f"expected {repeats + 1}")
    segs = loops[1:]
    k = int(np.argsort(segs)[len(segs) // 2])
    last = got["thermo"][1 + k][-1]  # (step, contacts per grain, pressure) at the median segment's end
    builds = got["builds"]
    return {"n": info["n"], "ranks": ranks, "steps": steps, "segments": segs, "median": segs[k],
            "steps_per_build": steps / max(builds[-1], 1) if builds else None, "version": got["version"],
            "dt": info["dt"], "skin": info["skin"], "contacts_per_grain": last[1], "pressure": last[2],
            "series": [row for block in got["thermo"] for row in block]}


# ---------------------------------------------------------------- start-up
def startup(py: str, cache: Path, method: str) -> float:
    """Wall time of `python -m pdcdem run shear_cell` for one step, with the numba cache in `cache`."""
    env = dict(os.environ, PDCDEM_CACHE_DIR=str(cache), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env.pop("NUMBA_CACHE_DIR", None)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([py, "-m", "pdcdem", "run", "shear_cell", "--set", f"scene.method={method}",
                        "--set", "time.t_end=1e-9", "--set", "output.progress=false", "-o", out],
                       env=env, check=True, capture_output=True, timeout=900)
        return time.perf_counter() - t0


def impact_main(argv) -> int:
    """`python -m pdcdem.bench impact --method M`: the oblique impact, IMPACT_RUNS timed runs
    (after one untimed), printed as JSON: steps, median wall and CPU seconds per run."""
    p = argparse.ArgumentParser(prog="python -m pdcdem.bench impact")
    p.add_argument("--method", choices=("dem", "dcdem"), required=True)
    p.add_argument("--runs", type=int, default=IMPACT_RUNS)
    args = p.parse_args(argv)
    from mpi4py import MPI
    from .recorders import ImpactRecorder
    from .scene import load
    from .simulation import Simulation
    walls, cpus, steps = [], [], 0
    for k in range(args.runs + 1):
        scene = load("oblique_impact", [f"scene.method={args.method}", "output.progress=false"])
        sim = Simulation(scene, MPI.COMM_SELF)
        sim.add_recorder(ImpactRecorder(scene["output.surface_force_time"]))
        c0, w0 = time.process_time(), time.perf_counter()
        sim.run(progress=False)
        if k:  # the first run loads the numba cache
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
        steps = sim.step_count
    print(json.dumps({"method": args.method, "steps": steps, "wall": statistics.median(walls),
                      "cpu": statistics.median(cpus)}), flush=True)
    return 0


def impact(py: str, method: str) -> dict:
    r = subprocess.run([py, "-m", "pdcdem.bench", "impact", "--method", method], env=_env(), capture_output=True,
                       text=True, timeout=900)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode or not lines:
        raise RuntimeError(f"bench impact failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return json.loads(lines[-1])


# ---------------------------------------------------------------- driver
def _mpiexec() -> list[str]:
    if os.environ.get("PDCDEM_MPIEXEC"):
        return os.environ["PDCDEM_MPIEXEC"].split()
    for rec in (Path(sys.prefix) / "pdcdem-mpiexec", ROOT / ".venv" / "pdcdem-mpiexec"):
        if rec.exists():
            return rec.read_text().split()
    return [shutil.which("mpiexec") or "mpiexec"]


def _env() -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def dense_steps(n: int, method: str) -> int:
    return max(MIN_DENSE_STEPS, int(DENSE_WORK[method] / n))


def measure(py: str, n: int, method: str, points: int | None, ranks: int, repeats: int, dense: dict | None = None,
            steps: int | None = None, warm: int | None = None, probe_every: int = 0, extra=()) -> dict:
    if dense is None:
        steps = steps or max(20, int(WORK / n))
        warm = warm if warm is not None else max(20, steps // 4)
        cmd = ["--scene", "shear_cell", "--snapshots", str(SNAPSHOTS)] + \
            [x for kv in _scene_overrides(n, method, points) for x in ("--set", kv)]
    else:
        steps = steps or dense_steps(n, method)
        warm = warm if warm is not None else max(10, steps // 2)
        cmd = ["--scene", "lees_edwards_shear", "--initial", str(dense["path"])] + \
            [x for kv in _dense_overrides(n, method, points, dense["dt"], extra) for x in ("--set", kv)]
    cmd = [py, "-m", "pdcdem.bench", "case", "--steps", str(steps), "--warm", str(warm), "--repeats", str(repeats),
           "--probe-every", str(probe_every)] + cmd
    if ranks > 1:
        cmd = _mpiexec() + ["-n", str(ranks)] + cmd
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=7200)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode or not lines:
        raise RuntimeError(f"bench case failed ({' '.join(cmd)}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    res = json.loads(lines[-1])
    res["regime"] = "dilute" if dense is None else "dense"
    return res


def scn_value(overrides: list[str], key: str):
    """The value of `key` in the lees_edwards_shear scene with these overrides."""
    from . import scene as scn
    return scn.load("lees_edwards_shear", overrides)[key]


def _check_start(state: dict, folder: Path, seed: int) -> dict:
    """The warmed state with DENSE_NOISE m/s of seeded normal noise on the velocities (seed 0: as
    warmed): an independent start for both codes, the same grains for both."""
    if not seed:
        return state
    path = folder / f"check_{state['n']}_{seed}.npz"
    with np.load(state["path"]) as f:
        d = dict(f)
    d["vel"] = d["vel"] + np.random.default_rng(seed).normal(0.0, DENSE_NOISE, d["vel"].shape)
    np.savez(path, **d)
    return dict(state, path=path)


def _series(rows, first: int, last: int) -> dict:
    """step -> (step, contacts per grain, pressure) for first < step <= last; a step written twice
    (LAMMPS's next `run` prints its set-up row again) keeps its first row, the one of the run."""
    out = {}
    for r in rows:
        if first < r[0] <= last:
            out.setdefault(int(r[0]), r)
    return out


def _mean_error(values: list[float]) -> tuple[float, float]:
    """The mean of independent values and its standard error."""
    return statistics.mean(values), statistics.stdev(values) / math.sqrt(len(values))


def check_agreement(py: str, lmp: list[str], n: int, folder: Path, steps: int, every: int, extra=()) -> dict:
    """Does LAMMPS's gran/hooke/history give pdcdem's dense-pack physics? Two parts, both codes
    from the warmed dense state of n grains, sampled every `every` steps, `extra` (scene
    overrides, e.g. contact.mu=0.0) in both:

    same law   pdcdem with CHECK_SAME_LAW (LAMMPS's slip reset and integrator) against LAMMPS
               for CHECK_EARLY steps: one trajectory, so the mean relative difference of the
               contacts per grain and the pressure, sample by sample, must be within CHECK_SAME
               (a test of the deck: mass, k_t, damping, dt, the sheared box).
    statistics pdcdem as a user runs it (its default law) against LAMMPS from CHECK_STARTS
               independent starts of `steps` steps each, the first sixth dropped: per code the
               mean of the starts' means with its standard error (the starts are independent;
               samples within a run are not). Also, as before, the default law's first
               CHECK_EARLY steps sample by sample (the trajectories part by chaos and law).
    The runs go two at a time (pdcdem and LAMMPS side by side)."""
    from concurrent.futures import ThreadPoolExecutor
    state = prepare(py, n, folder)
    starts = [_check_start(state, folder, CHECK_SEED + k) for k in range(CHECK_STARTS)]
    drop = steps // 6

    def ours(start, length, law=()):
        return measure(py, n, "dem", None, 1, 1, start, steps=10, warm=length, probe_every=every,
                       extra=tuple(extra) + tuple(law))["series"]

    def theirs(start, length):
        return run_lammps(lmp, n, 1, 10, length, 1, start, sample_every=every, extra=extra)["series"]

    with ThreadPoolExecutor(2) as pool:
        same = [pool.submit(ours, state, CHECK_EARLY, CHECK_SAME_LAW), pool.submit(theirs, state, CHECK_EARLY)]
        runs = [(pool.submit(ours, s, steps), pool.submit(theirs, s, steps)) for s in starts]
        same = [_series(f.result(), 0, CHECK_EARLY) for f in same]
        runs = [(_series(a.result(), 0, steps), _series(b.result(), 0, steps)) for a, b in runs]
    out = {"n": n, "steps": steps, "every": every, "early_steps": CHECK_EARLY, "starts": CHECK_STARTS,
           "dropped": drop, "mu": float(scn_value(_dense_overrides(n, "dem", None, state["dt"], extra), "contact.mu")),
           "same_law": list(CHECK_SAME_LAW), "same_tolerance": CHECK_SAME, "t": CHECK_T,
           "resolution_limit": CHECK_RESOLUTION}

    def early(a, b):
        both = sorted(set(a) & set(b) - {0})
        early = [k for k in both if k <= CHECK_EARLY]
        return len(early), [statistics.mean(b[k][q] / a[k][q] - 1 for k in early) if early else float("nan")
                            for q in (1, 2)]

    out["same_samples"], (out["same_contacts_per_grain"], out["same_pressure"]) = early(*same)
    out["early_samples"], (out["early_contacts_per_grain"], out["early_pressure"]) = early(*runs[0])
    for i, code in enumerate(("pdcdem", "lammps")):
        means = {q: [statistics.mean(r[k][j] for k in r if k > drop) for r in (run[i] for run in runs)]
                 for j, q in ((1, "contacts_per_grain"), (2, "pressure"))}
        out[code] = {"samples": sum(1 for r in (run[i] for run in runs) for k in r if k > drop)}
        for q, vals in means.items():
            out[code][q], out[code][q + "_error"] = _mean_error(vals)
            out[code][q + "_starts"] = vals
    return out


def _checks(run: dict) -> list[dict]:
    """The run's agreement checks (a list; one dict in runs of an earlier bench)."""
    ch = run.get("check")
    return [] if not ch else [ch] if isinstance(ch, dict) else list(ch)


def agreement_late(ch: dict) -> list[tuple]:
    """Per quantity (name, LAMMPS / pdcdem - 1, its standard error, state): state "differ" when
    the difference is beyond CHECK_T standard errors, else "agree" when CHECK_T sigma is within
    CHECK_RESOLUTION, else "unresolved" (the check is too short to tell)."""
    out = []
    t, limit = ch.get("t", CHECK_T), ch.get("resolution_limit", CHECK_RESOLUTION)
    for q in ("contacts_per_grain", "pressure"):
        a, b = ch["pdcdem"], ch["lammps"]
        diff = b[q] / a[q] - 1
        # the ratio's standard error from the two means' (first order)
        sigma = (b[q] / a[q]) * math.hypot(a[q + "_error"] / a[q], b[q + "_error"] / b[q])
        state = "differ" if abs(diff) > t * sigma else "agree" if t * sigma <= limit else "unresolved"
        out.append((q.replace("_", " "), diff, sigma, state))
    return out


def agreement_verdict(ch: dict) -> str:
    """One paragraph on check_agreement's result, its criteria fixed in the code (CHECK_*): the
    same law gives the same trajectory (within CHECK_SAME over CHECK_EARLY steps), and the
    default law's means over independent starts agree, differ or are unresolved
    (agreement_late)."""
    mu = f"mu = {ch['mu']:g}" if "mu" in ch else "the bench's friction"
    if "starts" not in ch:  # a run of an earlier bench: one run, block errors within it
        late = ", ".join(f"{name} {d:+.1%}" for name, d, _, _ in agreement_late(dict(ch, t=0.0)))
        return (f"{mu}: an earlier bench's check (one run of {ch['steps']} steps; its error bars ignored the "
                f"correlation of the samples): LAMMPS against pdcdem over the second half {late}; not a verdict.")
    tol = ch["same_tolerance"]
    same_ok = abs(ch["same_contacts_per_grain"]) <= tol and abs(ch["same_pressure"]) <= tol
    text = (f"{mu}, {ch['n']} grains: with the same law (pdcdem with {', '.join(f'`{x}`' for x in ch['same_law'])}) "
            f"the two codes {'run' if same_ok else '**do not run**'} the same trajectory (first {ch['early_steps']} "
            f"steps: contacts per grain {ch['same_contacts_per_grain']:+.2%}, pressure {ch['same_pressure']:+.2%}, "
            f"tolerance {tol:.1%}). pdcdem's default law against LAMMPS, means of {ch['starts']} independent starts "
            f"of {ch['steps']} steps: ")
    late = agreement_late(ch)
    text += ", ".join(f"{name} {d:+.1%} +- {s:.1%}" for name, d, s, _ in late)
    states = {x[3] for x in late}
    t = ch["t"]
    if "differ" in states:
        what = " and ".join(name for name, _, _, st in late if st == "differ")
        return text + f": **they differ** ({what} beyond {t:g} standard errors)."
    if "unresolved" in states:
        worst = max(t * s for _, _, s, _ in late)
        return text + (f": no difference resolved, but the check cannot resolve less than {worst:.0%} "
                       f"(above its {ch['resolution_limit']:.0%} limit: **not a verdict**).")
    worst = max(t * s for _, _, s, _ in late)
    return text + f": **they agree** within {worst:.1%} ({t:g} standard errors)."


def agreement_text(checks: list[dict]) -> list[str]:
    """The page's section on the agreement checks (render): how they ran, the table, the verdicts."""
    ch = checks[0]
    if "starts" not in ch:  # an earlier bench's run
        return [f"An earlier bench's check (one run of {ch['steps']} steps per friction):", ""] + \
            [f"- {agreement_verdict(c)}" for c in checks]
    out = [f"Both codes ran the dense pack of {ch['n']} grains (1 rank each, side by side), sampled every "
           f"{ch['every']} steps, with the bench's friction and without. LAMMPS runs `pair gran/hooke/history` with "
           "pdcdem's k_n, k_t, mu and dashpots, the same mass, dt and sheared box (`fix deform xy erate remap v`, "
           "its tilt started one step ahead: fix deform tilts the box after a step's forces, so without the lead "
           "the seam's images lag gamma_dot L_y dt, 0.03 R a step here, and LAMMPS counted 1% fewer contacts).", "",
           f"*Same law, same trajectory.* pdcdem with {', '.join(f'`{x}`' for x in ch['same_law'])} is LAMMPS's "
           "law: the spring of a sliding contact reset so that spring plus dashpot sit at the Coulomb limit (pdcdem's "
           "default resets the spring alone to it, docs/model.md §2), and LAMMPS's velocity Verlet feeds the forces "
           "the half-step velocities, which are semi-implicit Euler's (pdcdem's default predicts v(t+dt)). From the "
           f"warmed state the two then run one trajectory: the mean relative difference of LAMMPS's samples from "
           f"pdcdem's over the first {ch['early_steps']} steps must be within {ch['same_tolerance']:.1%}. pdcdem's "
           "default law differs from LAMMPS's in these two terms by design; docs/model.md §2 (\"The slip reset, and "
           "LAMMPS\") compares the laws term by term and measures the difference over long runs: a few percent in "
           "the pressure at mu = 0.5, within the statistics.", "",
           f"*Statistics.* pdcdem as a user runs it against LAMMPS, from {ch['starts']} independent starts (the "
           f"warmed state plus {DENSE_NOISE} m/s of seeded noise) of {ch['steps']} steps each, the first "
           f"{ch['dropped']} dropped. The error bar is the standard error of the {ch['starts']} starts' means: in "
           "this small frictional pack the pressure swings by a factor of two over episodes of ~10^4 steps "
           "(integrated correlation time ~1500 steps at mu = 0.5), so block errors inside one run of a few thousand "
           "steps are too small by 2-3x (an earlier version of this check reported -15% +- 6% from one run of "
           f"6000 steps). A difference counts when it is beyond {ch['t']:g} standard errors (Student's t, 95%, at the "
           f"~6 degrees of freedom); agreement needs that resolution within {ch['resolution_limit']:.0%}.", "",
           "| mu | same law: contacts per grain | same law: pressure | pdcdem: contacts per grain | LAMMPS | "
           "pdcdem: contact pressure | LAMMPS |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in checks:
        p, lm = c["pdcdem"], c["lammps"]
        out.append(f"| {c.get('mu', float('nan')):g} | {c['same_contacts_per_grain']:+.2%} | {c['same_pressure']:+.2%} | "
                   f"{p['contacts_per_grain']:.3f} +- {p['contacts_per_grain_error']:.3f} | "
                   f"{lm['contacts_per_grain']:.3f} +- {lm['contacts_per_grain_error']:.3f} | "
                   f"{p['pressure']:.4g} +- {p['pressure_error']:.2g} N/m | {lm['pressure']:.4g} +- "
                   f"{lm['pressure_error']:.2g} N/m |")
    out += [""] + [f"- {agreement_verdict(c)}" for c in checks]
    out += ["", "The default law's first steps, sample by sample (LAMMPS against pdcdem; the two laws part at the "
            "first sliding contact, the trajectories by chaos after): " + "; ".join(
                f"mu = {c['mu']:g}: contacts per grain {c['early_contacts_per_grain']:+.1%}, pressure "
                f"{c['early_pressure']:+.1%}" for c in checks) + "."]
    return out


def _median_rounds(results: list, key: tuple) -> list:
    """One result per case: the round with the median rate (with its segments and timers)."""
    cases = {}
    for r in results:
        cases.setdefault(tuple(r.get(k) for k in key), []).append(r)
    return [sorted(rs, key=_rate)[len(rs) // 2] for rs in cases.values()]


def _load() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def _rate(res: dict) -> float:
    return res["n"] * res["steps"] / res["median"]


def _step(res: dict) -> float:
    return res["median"] / res["steps"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pdcdem bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help=f"the whole pipeline, small: N = 357 (dilute) and {DENSE_QUICK} (dense), Np = 90, one repeat "
                        "and round, no start-up timing")
    p.add_argument("--repeats", type=int, default=3, help="timed segments per case and round (median reported)")
    p.add_argument("--rounds", type=int, default=3, help="runs of every case (the median round reported)")
    p.add_argument("--sizes", type=lambda t: [int(x) for x in t.split(",") if x], default=None,
                   help=f"dilute grain counts, from {', '.join(map(str, CELLS))} (empty: none)")
    p.add_argument("--dense-sizes", type=lambda t: [int(x) for x in t.split(",") if x], default=None,
                   help=f"dense grain counts, from {', '.join(map(str, LATTICES))} (empty: none)")
    p.add_argument("--ranks", type=lambda t: [int(x) for x in t.split(",")], default=[1, 2], help="rank counts (1,2)")
    p.add_argument("--no-lammps", action="store_true", help="skip the LAMMPS side even if lmp is installed")
    p.add_argument("-o", "--out", default=str(ROOT / "docs" / "bench.md"), help="page to write ('-': print)")
    p.add_argument("--json", help="also write the raw results here")
    p.add_argument("--from-json", help="write the page (and the README paragraph) from a run's --json, measuring nothing")
    args = p.parse_args(argv)
    if args.from_json:
        run = json.loads(Path(args.from_json).read_text())
        return _write(run, args.out, bool(run.get("quick")), print)
    sizes = args.sizes if args.sizes is not None else ([357] if args.quick else list(CELLS))
    dense_sizes = args.dense_sizes if args.dense_sizes is not None else ([DENSE_QUICK] if args.quick else list(DENSE))
    bad = [n for n in sizes if n not in CELLS] + [n for n in dense_sizes if n not in LATTICES]
    if bad:
        p.error(f"--sizes/--dense-sizes {bad}: choose from {', '.join(map(str, CELLS))} (dilute) and "
                f"{', '.join(map(str, LATTICES))} (dense)")
    if any(r not in (1, 2) for r in args.ranks):
        p.error(f"--ranks {args.ranks}: 1 and/or 2")
    repeats = 1 if args.quick else args.repeats
    rounds = 1 if args.quick else args.rounds
    points = (90,) if args.quick else POINTS
    py = sys.executable
    lmp = None if args.no_lammps else lammps_binary()
    started = time.strftime("%Y-%m-%d %H:%M")
    t_start = time.perf_counter()
    loads = [_load()]

    def say(text):
        print(text, flush=True)

    def quick(dense, method):
        """--quick: short dense segments (the pipeline, not the numbers)."""
        if not args.quick:
            return {}
        if dense is None:
            return {"steps": 200, "warm": 50}
        return {"steps": 50 if method == "dem" else 20, "warm": 10}

    if not lmp and not args.no_lammps:
        say("LAMMPS (lmp) not found: the page will have no LAMMPS column (./run bench installs Debian's lammps "
            "when it can; see docs/bench.md)")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        states = {}
        for n in dense_sizes:
            states[n] = prepare(py, n, folder)
            say(f"dense state N={n}: {states[n]['steps']} warm DEM steps (one seam period, dt = {states[n]['dt']:.4g} s) "
                f"in {states[n]['seconds']:.0f} s, {states[n]['contacts_per_grain']:.2f} contacts/grain")
        check = None
        if lmp and dense_sizes:
            n_check = DENSE_QUICK if args.quick else CHECK
            steps = 600 if args.quick else CHECK_STEPS
            check = [check_agreement(py, lmp, n_check, folder, steps, CHECK_EVERY, extra)
                     for extra in ((), ("contact.mu=0.0",))]
            for c in check:
                say("agreement: " + agreement_verdict(c))  # (the verdict names mu and N)
        loads.append(_load())

        # every case (pdcdem and LAMMPS) once per round, the rounds one after the other: a slow
        # spell of the machine (the same case's timing varies by up to ~30% between runs here)
        # then hits one round of many cases, and each case reports its median round
        results, lammps = [], []
        cases = [(n, None) for n in sizes] + [(n, states[n]) for n in dense_sizes]
        for k in range(rounds):
            for n, dense in cases:
                regime = "dilute" if dense is None else "dense"
                for ranks in args.ranks:
                    for method, np_ in [("dem", None)] + [("dcdem", q) for q in points]:
                        res = measure(py, n, method, np_, ranks, repeats, dense, **quick(dense, method))
                        results.append(res)
                        say(f"round {k + 1}: {regime} pdcdem {method:5s} Np={np_ or '-':>3} N={n:6d} ranks={ranks}: "
                            f"{_step(res) * 1e3:.3f} ms/step, {_rate(res):.4g} grain-steps/s "
                            f"({res['contacts_per_grain']:.2f} contacts/grain)")
                    if lmp:
                        if dense is None:
                            steps = quick(None, "dem").get("steps", max(20, int(WORK / n)))
                            res = run_lammps(lmp, n, ranks, steps, max(20, steps // 4), repeats)
                        else:
                            q = quick(dense, "dem") or {"steps": dense_steps(n, "dem")}
                            steps = q["steps"]
                            res = run_lammps(lmp, n, ranks, steps, q.get("warm", max(10, steps // 2)), repeats, dense)
                        res["regime"] = regime
                        lammps.append(res)
                        say(f"round {k + 1}: {regime} LAMMPS dem N={n:6d} ranks={ranks}: {_step(res) * 1e3:.3f} ms/step, "
                            f"{_rate(res):.4g} grain-steps/s ({res['contacts_per_grain']:.2f} contacts/grain)")
                loads.append(_load())
    results = _median_rounds(results, ("regime", "n", "method", "points", "ranks"))
    lammps = _median_rounds(lammps, ("regime", "n", "ranks"))
    impacts = {}
    if 357 in sizes and 1 in args.ranks:
        for m in ("dem", "dcdem"):
            impacts[m] = impact(py, m)
            say(f"oblique impact {m}: {impacts[m]['cpu'] / impacts[m]['steps'] * 1e6:.1f} us/step (CPU)")
    cold = warm = {}
    if not args.quick:
        with tempfile.TemporaryDirectory() as cache:
            cold = {m: startup(py, Path(cache) / m, m) for m in ("dem", "dcdem")}
            warm = {m: statistics.median(startup(py, Path(cache) / m, m) for _ in range(3)) for m in ("dem", "dcdem")}
        say(f"start-up: cold {cold}, warm {warm}")
    loads.append(_load())
    took = time.perf_counter() - t_start
    run = {"results": results, "lammps": lammps, "cold": cold, "warm": warm, "impact": impacts, "repeats": repeats, "rounds": rounds,
           "started": started, "loads": loads, "lmp": lmp, "check": check, "took": took, "quick": args.quick,
           "states": {str(n): {k: v for k, v in s.items() if k != "path"} for n, s in states.items()}}
    if args.json:
        Path(args.json).write_text(json.dumps(run, indent=1))
    return _write(run, args.out, args.quick, say)


def _write(run: dict, out: str, quick: bool, say) -> int:
    page = render(run)
    if out == "-":
        print(page)
        return 0
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(page)
    say(f"wrote {out} ({run['took'] / 60:.1f} min)")
    # the tracked page's full run also sets the README's speed paragraph
    if Path(out).resolve() == (ROOT / "docs" / "bench.md").resolve() and not quick:
        if update_readme(ROOT / "README.md", run):
            say("updated the speed paragraph of README.md")
    return 0


README_BEGIN, README_END = "<!-- bench: speed -->", "<!-- /bench: speed -->"


def _command(run: dict) -> str:
    """The bench command as the run was made (rounds and repeats other than the defaults named:
    the run's duration is for those)."""
    extra = "".join(f" --{k} {run[k]}" for k in ("rounds", "repeats") if not run.get("quick") and run.get(k, 3) != 3)
    return "./run bench" + (" --quick" if run.get("quick") else "") + extra


def readme_paragraph(run: dict) -> str:
    """The README's speed paragraph, from the run: both regimes, at their contacts per grain."""
    f = _Find(run["results"], run["lammps"])
    parts = [f"How fast: [docs/bench.md](docs/bench.md) (`{_command(run)}`, {run['took'] / 60:.0f} min; taken "
             f"{run['started']}" + (", machine shared with other jobs" if _shared(run["loads"]) else "") + ")."]
    for regime in ("dilute", "dense"):
        sizes = f.sizes(regime)
        if not sizes:
            continue
        zs = [r["contacts_per_grain"] for r in run["results"] if r.get("regime") == regime and r["method"] == "dem"]
        z = f"{_span(zs)} contacts per grain"
        if regime == "dilute":
            head = f"In the paper's dilute shear cell ({z}, from the random packing's first collisions): "
        else:
            head = (f"In a dense sheared pack (solid fraction {DENSE_FRACTION}, Lees-Edwards at {DENSE_SHEAR:g} /s, {z}), ")
        bits = []
        for n in sizes:
            d1, d2, l1 = f(regime, n, "dem", None, 1), f(regime, n, "dem", None, 2), f.lmp(regime, n, 1)
            c = f(regime, n, "dcdem", 90, 1)
            if d1 is None:
                continue
            name = f"N = {n}" + (" (the paper's size)" if regime == "dilute" and n == 357 else "")
            b = f"{name}: DEM at {_rate(d1) / _rate(l1):.2f}x LAMMPS's speed on one rank" if l1 else \
                f"{name}: DEM {_step(d1) * 1e3:.3g} ms a step"
            if c:
                b += f", DCDEM (Np = 90) {_step(c) / _step(d1):.1f} DEM steps"
            if d2:
                b += f", two ranks at {_rate(d2) / _rate(d1) / 2:.0%} parallel efficiency"
            bits.append(b)
        parts.append(head + "; ".join(bits) + ".")
    slower = [n for reg in ("dilute", "dense") for n in f.sizes(reg)
              if (a := f(reg, n, "dem", None, 1)) and (b := f(reg, n, "dem", None, 2)) and _rate(b) <= _rate(a)]
    if slower:
        parts.append(f"Where two ranks are slower than one (here up to {max(slower)} grains), use one rank.")
    return " ".join(parts)


def update_readme(path: Path, run: dict) -> bool:
    """Replace the text between README_BEGIN and README_END with readme_paragraph(run)."""
    text = path.read_text()
    if README_BEGIN not in text or README_END not in text:
        return False
    a, b = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    path.write_text(text[:a] + "\n" + readme_paragraph(run) + "\n" + text[b:])
    return True


def _shared(loads) -> bool:
    # the bench's own ranks keep the 1-minute load near 1-2 between phases: only more than
    # the cores (other jobs) counts as a shared machine
    return any(float(x.split()[0]) > (os.cpu_count() or 1) for x in loads)


# ---------------------------------------------------------------- the page
class _Find:
    def __init__(self, results, lammps):
        self.results, self.lammps = results, lammps

    def __call__(self, regime, n, method, points, ranks):
        for r in self.results:
            if (r.get("regime"), r["n"], r["method"], r["points"], r["ranks"]) == (regime, n, method, points, ranks):
                return r
        return None

    def lmp(self, regime, n, ranks):
        for r in self.lammps:
            if (r.get("regime"), r["n"], r["ranks"]) == (regime, n, ranks):
                return r
        return None

    def sizes(self, regime):
        return sorted({r["n"] for r in self.results if r.get("regime") == regime})

    def points(self):
        return sorted({r["points"] for r in self.results if r["points"]})


def _clock_ghz() -> float:
    try:
        m = re.search(r"cpu MHz\s*:\s*([0-9.]+)", Path("/proc/cpuinfo").read_text())
        return float(m.group(1)) / 1e3 if m else float("nan")
    except OSError:
        return float("nan")


def pair_floor_ns(ghz: float | None = None) -> float:
    """The floor of one evaluated point pair [ns]: PAIR_FLOPS at FLOPS_PER_CYCLE a cycle."""
    ghz = _clock_ghz() if ghz is None else ghz
    return PAIR_FLOPS / (FLOPS_PER_CYCLE * ghz)


def _fit_costs(rows: list[dict]) -> tuple[float, float] | None:
    """Least squares of the contact kernels' time per step = c_pair x contacting sides +
    c_point x point pairs evaluated over the DCDEM rows of one N, with neither cost negative
    (a term the unconstrained fit makes negative is dropped and the other fitted alone):
    (c_pair, c_point) [s]."""
    rows = [r for r in rows if r.get("point_pairs_evaluated")]
    if len(rows) < 2:
        return None
    a = np.array([[r["contact_sides"], r["point_pairs_evaluated"]] for r in rows])
    b = np.array([r["timers"].get("contacts", 0.0) for r in rows])
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    if sol.min() < 0.0:
        k = int(np.argmax(sol))
        sol = np.zeros(2)
        sol[k] = max(float(a[:, k] @ b) / float(a[:, k] @ a[:, k]), 0.0)
    return float(sol[0]), float(sol[1])


def _span(values) -> str:
    lo, hi = f"{min(values):.2f}", f"{max(values):.2f}"
    return lo if lo == hi else f"{lo}-{hi}"


def summary(run: dict) -> list[str]:
    """The plain summary the page opens with, computed from the run."""
    f = _Find(run["results"], run["lammps"])
    out = []

    def one_rank_below(regime):
        """The smallest N where 2 ranks beat 1 (DEM), with the largest N where they do not."""
        slower = [n for n in f.sizes(regime) if (a := f(regime, n, "dem", None, 1)) and (b := f(regime, n, "dem", None, 2))
                  and _rate(b) <= _rate(a)]
        faster = [n for n in f.sizes(regime) if (a := f(regime, n, "dem", None, 1)) and (b := f(regime, n, "dem", None, 2))
                  and _rate(b) > _rate(a)]
        return slower, faster

    for regime, what in (("dilute", "the paper's dilute shear cell"), ("dense", "the dense sheared pack")):
        sizes = f.sizes(regime)
        if not sizes:
            continue
        zs = [r["contacts_per_grain"] for r in run["results"] if r.get("regime") == regime and r["method"] == "dem"]
        parts = [f"**{what.capitalize()}** ({', '.join(map(str, sizes))} grains, {_span(zs)} contacts per grain):"]
        lm = [(n, _rate(d) / _rate(l)) for n in sizes if (d := f(regime, n, "dem", None, 1)) and (l := f.lmp(regime, n, 1))]
        if lm:
            parts.append("pdcdem's DEM runs at " + ", ".join(f"{x:.2f}x" for _, x in lm) + " LAMMPS's speed on one rank ("
                         + ", ".join(f"N = {n}" for n, _ in lm) + ");")
        dc = [(n, _step(c) / _step(d)) for n in sizes if (d := f(regime, n, "dem", None, 1))
              and (c := f(regime, n, "dcdem", 90, 1))]
        if dc:
            parts.append("a DCDEM step with 90 surface points costs " + ", ".join(f"{x:.1f}" for _, x in dc)
                         + " DEM steps;")
        slower, faster = one_rank_below(regime)
        if slower and faster and max(slower) < min(faster):
            parts.append(f"two ranks are slower than one up to {max(slower)} grains and faster from {min(faster)}: "
                         f"below ~{min(faster)} grains use one rank.")
        elif slower and not faster:
            parts.append(f"two ranks are slower than one at every size measured (up to {max(slower)}): use one rank.")
        elif faster and not slower:
            parts.append(f"two ranks beat one at every size measured (from {min(faster)}).")
        big = max(sizes)
        a, b = f(regime, big, "dem", None, 1), f(regime, big, "dem", None, 2)
        if a and b:
            parts.append(f"At {big} grains two ranks run DEM at {_rate(b) / _rate(a) / 2:.0%} parallel efficiency.")
        out.append(" ".join(parts))
    for ch in _checks(run):
        out.append(agreement_verdict(ch))
    met = [row for row in targets(run)[2:]]
    missed = [row.split(" | ")[0].strip("| ") for row in met if row.rstrip().endswith("| no |")]
    if met:
        out.append(f"Targets: {len(met) - len(missed)} of {len(met)} met" + (f"; missed: {'; '.join(missed)}." if missed
                                                                              else "."))
    return out


def render(run: dict) -> str:
    import platform

    import numba
    import numpy

    results, lammps, lmp = run["results"], run["lammps"], run["lmp"]
    f = _Find(results, lammps)
    points = f.points()
    cpu = "?"
    if os.path.exists("/proc/cpuinfo"):
        m = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text())
        cpu = m.group(1).strip() if m else cpu
    loads = run["loads"]
    shared = _shared(loads)
    out = ["# Benchmark", "", "## Summary", ""]
    out += [f"- {line}" for line in summary(run)]
    out += ["", ("- **The machine was shared while this ran** (other jobs raised the load above the cores), so the "
                 "numbers are pessimistic and noisier than on an idle machine." if shared else
                 "- The machine was otherwise idle while this ran."),
            f"- `{_command(run)}` took {run['took'] / 60:.0f} min" + (" (`--quick`: small cells, one round; not the "
                                                                  "page's numbers)" if run.get("quick") else "") + ".",
            "", "The rest of the page is the developer detail.", "",
            "Generated by `./run bench` (`python -m pdcdem bench`, pdcdem/bench.py); not a test. "
            f"Taken {run['started']} on {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, "
            f"numpy {numpy.__version__}, numba {numba.__version__}"
            + (f", LAMMPS {lammps[0]['version']} ({lmp[0]})" if lammps else ", LAMMPS not run") + ".", "",
            f"Load average (1, 5, 15 min) before and between the phases: {'; '.join(loads)}.", "",
            "Method: each case is its own process (`mpiexec -n RANKS python -m pdcdem.bench case`). It builds the "
            "scene, runs warm steps (not timed), then "
            f"{run['repeats']} timed segment(s); the median segment is taken, with the step time of the slowest "
            f"rank split by `Simulation.timers`. Every case (LAMMPS's too) runs in {run['rounds']} round(s), one after "
            "the other, and the round with the median rate is reported: the same case's timing varies by up to "
            "~30% between runs on this machine. After each timed segment one untimed step reads the contacts per "
            "grain (each grain counts its own contacts) and the contact pressure (P = -(1/2A) sum f.r over the "
            "contact log, compressive positive, N/m); LAMMPS's come from `compute contact/atom` and `compute "
            "pressure NULL virial` at the end of its segment.", "",
            f"Dilute rows: the shear-cell family from the random packing, segments of {WORK:.0e} grain-steps (the same "
            "steps for every method and LAMMPS at a given N), so the contact counts are those of the first "
            "collisions, not a steady state.", "",
            f"Dense rows: a triangular lattice of R = {DENSE_RADIUS} m disks at solid fraction {DENSE_FRACTION} in a "
            f"Lees-Edwards cell sheared at {DENSE_SHEAR:g} /s, k_n = 0.5 MN/m, e_n = 0.8, mu = 0.5, "
            f"{DENSE_NOISE} m/s of seeded noise on the linear profile, warmed once per size by DEM for one seam "
            "period (the images back in line), then every case, DEM, DCDEM and LAMMPS, starts from that warmed "
            f"state. DCDEM runs with `dcdem.candidate_radius = {DENSE_CANDIDATE}`. Segments of "
            f"{DENSE_WORK['dem']:.1e} grain-steps (DEM, LAMMPS) and {DENSE_WORK['dcdem']:.1e} (DCDEM), at least "
            f"{MIN_DENSE_STEPS} steps.", ""]
    for n, s in sorted(run.get("states", {}).items(), key=lambda x: int(x[0])):
        out.append(f"- dense state N = {n}: {s['steps']} warm DEM steps of dt = {s['dt']:.5g} s in {s['seconds']:.0f} s "
                   f"(2 ranks), {s['contacts_per_grain']:.2f} contacts per grain at their end.")
    for regime, title in (("dilute", "Dilute: the shear-cell family (walls)"),
                          ("dense", "Dense: solid fraction 0.80, Lees-Edwards, 2 /s")):
        sizes = f.sizes(regime)
        if not sizes:
            continue
        out += ["", f"## {title}: ms per step (grain-steps per second)", "",
                "| N | ranks | contacts/grain | DEM | " + " | ".join(f"DCDEM Np={q}" for q in points)
                + " | LAMMPS DEM | LAMMPS contacts/grain | pdcdem/LAMMPS |",
                "| --- | --- | --- | --- | " + " | ".join("---" for _ in points) + " | --- | --- | --- |"]
        for n in sizes:
            for ranks in (1, 2):
                d = f(regime, n, "dem", None, ranks)
                if d is None:
                    continue
                cell = lambda r: f"{_step(r) * 1e3:.3g} ({_rate(r):.3g})" if r else "-"  # noqa: E731
                cells = [cell(d)] + [cell(f(regime, n, "dcdem", q, ranks)) for q in points]
                lm = f.lmp(regime, n, ranks)
                ratio = f"{_rate(d) / _rate(lm):.2f}" if lm else "-"
                z_lm = f"{lm['contacts_per_grain']:.2f}" if lm else "-"
                out.append(f"| {n} | {ranks} | {d['contacts_per_grain']:.2f} | " + " | ".join(cells)
                           + f" | {cell(lm)} | {z_lm} | {ratio} |")
        if regime == "dense":
            out += ["", "Contacts per grain of the DCDEM rows (a DCDEM contact: a pair with a surface point in "
                    "contact) and the contact pressure of every row, 1 rank:", "",
                    "| N | DEM | " + " | ".join(f"DCDEM Np={q}" for q in points) + " | LAMMPS |",
                    "| --- | --- | " + " | ".join("---" for _ in points) + " | --- |"]
            for n in sizes:
                rows = [f(regime, n, "dem", None, 1)] + [f(regime, n, "dcdem", q, 1) for q in points] + \
                    [f.lmp(regime, n, 1)]
                out.append(f"| {n} | " + " | ".join(f"{r['contacts_per_grain']:.2f}, {r['pressure']:.4g} N/m" if r else "-"
                                                    for r in rows) + " |")
    out += dcdem_costs(run, f)
    checks = _checks(run)
    if checks:
        out += ["", "## Do the two codes agree?", ""] + agreement_text(checks)
    head = ["| regime | N | method | step | neighbours | contacts | integrate | halo | guard | other | steps/build "
            "| output per snapshot | RSS/grain |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    known = ("neighbours", "contacts", "integrate", "halo", "guard")
    for ranks in (1, 2):
        rows = []
        for regime in ("dilute", "dense"):
            for n in f.sizes(regime):
                for method, q in [("dem", None)] + [("dcdem", q) for q in points]:
                    r = f(regime, n, method, q, ranks)
                    if r is None:
                        continue
                    step = _step(r) * 1e3
                    t = {k: v * 1e3 for k, v in r["timers"].items()}
                    other = step - sum(t.get(k, 0.0) for k in known)
                    name = ("DEM" if method == "dem" else f"DCDEM Np={q}") + ("*" if r.get("step_path_split") else "")
                    snap = r.get("output_per_snapshot", float("nan"))
                    rows.append(f"| {regime} | {n} | {name} | {step:.3f} | " + " | ".join(f"{t.get(k, 0.0):.3f}" for k in known)
                                + f" | {other:.3f} | {r.get('steps_per_build', float('nan')):.1f} "
                                f"| {'-' if snap != snap else f'{snap * 1e3:.1f} ms'} "
                                f"| {r['rss_per_grain'] / 1024:.1f} KiB |")
        if rows:
            out += ["", f"## Where the step time goes, {ranks} rank{'s' * (ranks > 1)} (ms per step, slowest rank)", ""]
            out += head + rows
    out += ["", "`neighbours`: building the Verlet lists and the arrays of owned and halo grains the kernels read, "
            "only at list builds (once every `steps/build` steps), averaged over all steps; `halo`: "
            "refreshing the halo copies (on 2 ranks with the wait for the other rank) and, at builds, folding "
            "the grains into the cell, migration, the spatial sort (every 1000 steps) and the halo build; "
            "`guard` is the per-step check (its sums are taken in the integration pass; on 2 ranks this column is "
            "its one reduction, with the wait for the other rank). "
            "`other`: recorders (energy ledger), Python glue between the timed parts. "
            "Rows marked * ran their timed segments in the compiled step loop (one rank), which times its steps as "
            "one part: their list builds (`neighbours`, `halo`) are timed in the loop as on the step path (DEM "
            "without Lees-Edwards: only the builds that sort, every 1000 steps; the loop makes the others itself, "
            "in `integrate`), "
            "`contacts` is the step path's, per step, from one more segment of the same length right after the "
            "timed ones with the loop switched off (the same force kernel on the next steps of the same flow, with "
            "its Python call from forces.py, a few us a step: an upper bound at small N), and `integrate` is the "
            "rest of the loop's time (kick, drift, halo refresh, guard, energy ledger, in the loop). The rate is "
            "the loop's own. On one rank the halo of a scene without Lees-Edwards is built in the same kernel as "
            "the lists (`neighbours`). `output per snapshot` (dilute "
            "rows): one H5MD frame of all grains (collective write, after the timed segments). `RSS/grain`: peak "
            "resident memory growth of all ranks from building the simulation to the end of the run, over N (at "
            "small N mostly the fixed cost of the interpreter, numba and MPI; read it at the largest N)."]
    seam = [f"{DENSE_SHEAR * lattice_box(int(n))[1] * s['dt'] * 1e3:.2g} mm at N = {n}"
            for n, s in sorted(run.get("states", {}).items(), key=lambda x: int(x[0]))]
    if seam:
        out[-1] += (" In the dense cell the Lees-Edwards shift moves the seam's images by gamma_dot L_y dt a step ("
                    + ", ".join(seam) + f") against a skin of {0.3 * DENSE_RADIUS * 1e3:.0f} mm, hence the frequent "
                    "list builds (LAMMPS's too).")
    if run.get("impact"):
        out += ["", "## The paper's 2-grain impact", ""] + impact_table(run)
    if run.get("warm"):
        out += ["", "## Start-up", "",
                "`python -m pdcdem run shear_cell` for one step, wall time of the whole process (1 rank):", "",
                "| method | cold numba cache | warm numba cache (median of 3) |", "| --- | --- | --- |"]
        for m in run["cold"]:
            out.append(f"| {m.upper()} | {run['cold'][m]:.1f} s | {run['warm'][m]:.2f} s |")
    spread = {k: max((max(r["segments"]) / min(r["segments"]) for r in run["results"]
                      if r["ranks"] == k and len(r.get("segments") or ()) > 1), default=1.0) for k in (1, 2)}
    out += ["", "## Targets", "",
            "Each target is judged on the median segment of the median round. A 2-rank efficiency also gives, "
            "in brackets, the ratio of the fastest segments of the two cases: a run is only ever slowed by what "
            "else the machine runs, and a 2-rank case, on more cores, is hit most (in this run the "
            f"slowest segment of a case took up to {spread[2]:.2f}x its fastest on 2 ranks, {spread[1]:.2f}x "
            "on 1). The bracket leaves out slowdowns that hit single segments; a case slowed throughout "
            "reads low in both.", ""] + targets(run)
    out += ["", "## Where the gap is", ""] + limits(run, f)
    if lammps:
        out += ["", "## The LAMMPS side", "",
                "Written by pdcdem/io/lammps.py (`write_data`, `deck`) from pdcdem's own initial state: `units si`, "
                "`dimension 2`, `atom_style sphere`, disks with `set density/disc` (rho x thickness: the same mass "
                "rho t pi R^2) and `fix nve/sphere disc` (J = m R^2/2), `fix enforce2d`, `pair_style "
                "gran/hooke/history` with pdcdem's k_n, k_t = k_n 2(1-nu)/(2-nu), mu and dashpots (LAMMPS damps with "
                "m_eff gamma, so gamma_n = beta sqrt(k_n/m_eff) from e_n, with m_eff = m/2 between grains and m at a "
                "wall, gamma_t = (C_t/C_n) gamma_n), the same dt and the same steps, `comm_modify vel yes`. Dilute: "
                "`boundary p f p` and two `fix wall/gran hooke/history` planes moving with `shear x`. Dense: a "
                "triclinic box (`0 0 0 xy xz yz` in the data file), `boundary p p p`, `fix deform 1 xy erate "
                "gamma_dot remap v` (the image one cell up is shifted by the tilt and moves at gamma_dot L_y, as "
                "pdcdem's seam; LAMMPS flips the box at half a cell of tilt). Both keep Verlet lists with the same "
                "skin (0.3 R) and rebuild them when a grain has moved half of it. Time is LAMMPS's `Loop time` of "
                "each timed `run`, median over the segments. LAMMPS is run as `lmp -in FILE` on one rank and "
                "`mpirun.openmpi -n 2 lmp -in FILE` on two (Debian's lmp is built with Open MPI; pdcdem stays on "
                "MPICH).",
                "", "`./run bench` installs Debian's `lammps` when it runs as root with apt-get and lmp is missing "
                "(and sets the `mpi` and `mpirun` alternatives back to MPICH if the package switched them); "
                "elsewhere it prints how (`sudo apt-get install lammps`, or a LAMMPS with the GRANULAR package on "
                "PATH as `lmp`)."]
    return "\n".join(out) + "\n"


def dcdem_costs(run: dict, f: _Find) -> list[str]:
    """Per DCDEM row: the contact kernels' time per contacting pair and per point pair
    evaluated, against the floor of a point pair, and where the rest goes."""
    rows = [r for r in run["results"] if r.get("point_pairs_evaluated")]
    if not rows:
        return []
    ghz = _clock_ghz()
    floor = pair_floor_ns(ghz)
    out = ["", "## DCDEM: the cost per contact and per point pair (1 rank)", "",
           f"Counts at the last timed step (the state's point pairs counted by `_count_point_pairs`, which reproduces "
           "the kernel's own counts of contacts and points in contact): contacting pairs "
           "as each grain sees them (a pair counts once per grain: each computes its own force), points in contact, "
           "point pairs found (partner points within the candidate radius), point pairs evaluated (of those, "
           "the ones with an overlap: their force law "
           f"runs). Floor of a point pair: ~{PAIR_FLOPS} flops and ~{PAIR_BYTES} bytes (from L1), at "
           f"{FLOPS_PER_CYCLE} flops a cycle of this {ghz:.2f} GHz core: {floor:.0f} ns. `fit`: the contact "
           "kernels' time per step fitted over the dense rows of one N as c_pair x pairs + c_point x point pairs "
           "(not the dilute rows: their kernel time is mostly the pre-filter over listed pairs that do not touch, "
           "which neither term counts).", "",
           "| regime | N | Np | contacts kernel | contacting pairs | points in contact | point pairs found "
           "| point pairs evaluated | per pair | per point pair | floor share | recall slot reads |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in sorted(rows, key=lambda r: (r["regime"], r["n"], r["points"])):
        if r["ranks"] != 1:
            continue
        t = r["timers"].get("contacts", 0.0)
        pp = r["point_pairs_evaluated"]
        out.append(f"| {r['regime']} | {r['n']} | {r['points']} | {t * 1e3:.3f} ms | {r['contact_sides']:.0f} | "
                   f"{r['points_in_contact']:.0f} | {r['point_pairs_found']:.0f} | {pp:.0f} | {t / max(r['contact_sides'], 1) * 1e9:.0f} ns | "
                   f"{t / max(pp, 1) * 1e9:.0f} ns | {pp * floor * 1e-9 / t if t else 0:.0%} | {r['recall_reads']:.0f} |")
    fits = []
    for regime in ("dense",):
        for n in f.sizes(regime):
            fit = _fit_costs([r for r in rows if r["regime"] == regime and r["n"] == n and r["ranks"] == 1])
            if fit:
                fits.append(f"{regime} N = {n}: c_pair = {fit[0] * 1e9:.0f} ns, c_point = {fit[1] * 1e9:.0f} ns")
    if fits:
        out += ["", "Fit: " + "; ".join(fits) + "."]
    out += ["", f"Where the rest goes: the floor share is what the point pairs would cost at {floor:.0f} ns each; the "
            "rest is per contacting pair and per point: the pre-filter over every listed pair (a distance test), "
            "for a pair that may touch a square root and an atan2 for the bounds of A's arc and B's window (only "
            "where a point pair can overlap: docs/model.md, section 12), placing the surface points of both arcs "
            "(two products per point), the search of B's window for each point of A (a distance per point of it, "
            "and for a partner within the candidate radius a bound on its overlap, so that chord normals are "
            "computed for the point pairs evaluated, not for all those found), the recall of its spring (a "
            "linear scan of the grain's springs: `recall slot reads` per step) and its store, and per pair the "
            "weighted sums, the springs' share-out and the energy terms. The point-pair loop itself (the floor) "
            "is a minor part wherever the floor share is small: DCDEM's cost is then per "
            "pair and per point, not per point pair."]
    return out


def impact_table(run: dict) -> list[str]:
    """The 2-grain impact's section: how it was timed, and per method its run and step times."""
    out = [f"`oblique_impact` (the paper's oblique impact, 2 grains) through the API with its impact recorder "
            f"and energy ledger, no file output: the median of {IMPACT_RUNS} runs in one process after an "
            "untimed one (`python -m pdcdem.bench impact --method M`). `before`: the same case at commit "
            "d3eb7f2, before the compiled step loop (issue 18's starting point), on this machine.", "",
            "| method | steps | whole impact (wall) | us per step (wall) | us per step (CPU) | before (CPU) |",
            "| --- | --- | --- | --- | --- | --- |"]
    for m, r in run["impact"].items():
        before = IMPACT_BEFORE.get(m) or float("nan")
        out.append(f"| {m.upper()} | {r['steps']} | {r['wall'] * 1e3:.1f} ms | {r['wall'] / r['steps'] * 1e6:.1f} "
                   f"| {r['cpu'] / r['steps'] * 1e6:.1f} | {before:.1f} |")
    return out


def targets(run: dict) -> list[str]:
    f = _Find(run["results"], run["lammps"])
    rows = ["| target | where we stand | met |", "| --- | --- | --- |"]
    for regime in ("dilute", "dense"):
        for n in f.sizes(regime):
            if regime == "dilute" and n < 5712:
                continue
            d, lm = f(regime, n, "dem", None, 1), f.lmp(regime, n, 1)
            if d and lm:
                ratio = _rate(d) / _rate(lm)
                rows.append(f"| DEM at least as fast as LAMMPS on 1 rank, {regime} N = {n} | pdcdem/LAMMPS = {ratio:.2f} "
                            f"({'gap: ' + format(1 / ratio, '.2f') + 'x slower' if ratio < 1 else 'faster'}) "
                            f"| {'yes' if ratio >= 1 else 'no'} |")
    d, lm, c = f("dilute", 357, "dem", None, 1), f.lmp("dilute", 357, 1), f("dilute", 357, "dcdem", 90, 1)
    if d and lm:  # issue 18: the paper's own size
        ratio = _rate(d) / _rate(lm)
        rows.append(f"| DEM at least as fast as LAMMPS on 1 rank, dilute N = 357 (the paper's cell) | pdcdem/LAMMPS = "
                    f"{ratio:.2f} ({_step(d) * 1e6:.1f} vs {_step(lm) * 1e6:.1f} us a step) | {'yes' if ratio >= 1 else 'no'} |")
    if d and c:
        x = _step(c) / _step(d)
        rows.append(f"| DCDEM Np = 90 step <= 2x DEM step, dilute N = 357 (1 rank) | {x:.2f}x | {'yes' if x <= 2 else 'no'} |")
    for m, r in (run.get("impact") or {}).items():
        before = IMPACT_BEFORE.get(m)
        if before:
            x = before / (r["cpu"] / r["steps"] * 1e6)
            rows.append(f"| 2-grain impact >= 3x faster than at d3eb7f2 ({m.upper()}, CPU per step) | {x:.1f}x "
                        f"| {'yes' if x >= 3 else 'no'} |")
    for regime in ("dilute", "dense"):
        for n in f.sizes(regime):
            if regime == "dilute" and n == 357:
                continue  # (its own, tighter, target above)
            d, c = f(regime, n, "dem", None, 1), f(regime, n, "dcdem", 90, 1)
            if d and c:
                x = _step(c) / _step(d)
                rows.append(f"| DCDEM Np = 90 step <= 4x DEM step, {regime} N = {n} (1 rank) | {x:.1f}x "
                            f"| {'yes' if x <= 4 else 'no'} |")
    for regime in ("dilute", "dense"):
        sizes = f.sizes(regime)
        if not sizes or max(sizes) < 57120:
            continue
        n = max(sizes)
        for method, q in [("dem", None)] + [("dcdem", q) for q in f.points()]:
            one, two = f(regime, n, method, q, 1), f(regime, n, method, q, 2)
            if one and two:
                eff = _rate(two) / _rate(one) / 2
                name = "DEM" if method == "dem" else f"DCDEM Np={q}"
                fastest = ""
                if one.get("segments") and two.get("segments"):  # (what interference cannot slow)
                    fastest = f" (fastest segments: {min(one['segments']) / min(two['segments']) / 2:.0%})"
                rows.append(f"| 2-rank efficiency >= 85% at {regime} N = {n}, {name} | {eff:.0%}{fastest} "
                            f"| {'yes' if eff >= 0.85 else 'no'} |")
    for regime in ("dense",):
        for n in f.sizes(regime):
            d = f(regime, n, "dem", None, 1)
            if d:
                rows.append(f"| dense rows at >= 1.5 contacts per grain, N = {n} | {d['contacts_per_grain']:.2f} "
                            f"| {'yes' if d['contacts_per_grain'] >= 1.5 else 'no'} |")
    for m, w in (run.get("warm") or {}).items():
        rows.append(f"| warm start-up < 3 s ({m.upper()}) | {w:.2f} s | {'yes' if w < 3 else 'no'} |")
    return rows


def limits(run: dict, f: _Find) -> list[str]:
    """What the measured split says about the largest cell of each regime (text around measured numbers)."""
    lines = []
    for regime in ("dilute", "dense"):
        sizes = f.sizes(regime)
        if not sizes:
            continue
        n = max(sizes)
        d = f(regime, n, "dem", None, 1)
        if d is None:
            continue
        step = _step(d)
        share = {k: v / step for k, v in d["timers"].items()}
        lines.append(f"{regime.capitalize()}, DEM at N = {n} on 1 rank: {step * 1e3:.2f} ms a step, of which the list "
                     f"builds {share.get('neighbours', 0):.0%}, the contact kernels {share.get('contacts', 0):.0%}, "
                     f"integration {share.get('integrate', 0):.0%}, halo refresh and folding {share.get('halo', 0):.0%}, "
                     f"the guard {share.get('guard', 0):.0%}; a list build every {d.get('steps_per_build', float('nan')):.1f} "
                     "steps.")
        lm = f.lmp(regime, n, 1)
        if lm:
            lines.append(f"LAMMPS takes {_step(lm) * 1e3:.2f} ms a step for the same grains, with a list build every "
                         f"{lm.get('steps_per_build') or float('nan'):.1f} steps (the same skin).")
        c = f(regime, n, "dcdem", 90, 1)
        if c:
            cs = _step(c)
            lines.append(f"DCDEM Np = 90 at N = {n}: {cs * 1e3:.2f} ms a step ({cs / step:.1f}x DEM); contact kernels "
                         f"{c['timers'].get('contacts', 0) / cs:.0%}, halo {c['timers'].get('halo', 0) / cs:.0%}, list "
                         f"builds with the assembly of owned and halo arrays {c['timers'].get('neighbours', 0) / cs:.0%}.")
        two = f(regime, n, "dem", None, 2)
        if two:
            s2 = _step(two)
            lines.append(f"On 2 ranks (DEM, N = {n}) the halo part is {two['timers'].get('halo', 0) / s2:.0%} and the "
                         f"guard's reduction {two['timers'].get('guard', 0) / s2:.0%} of the step (slowest rank; the "
                         "guard time includes waiting for the other rank).")
        lines.append("")
    return lines


def _case_main(argv) -> int:
    p = argparse.ArgumentParser(prog="python -m pdcdem.bench case")
    p.add_argument("--scene", default="shear_cell")
    p.add_argument("--initial", help="an .npz of pos, vel, radius, angle, spin to start from (prepare)")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--warm", type=int, required=True)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--snapshots", type=int, default=0, help="snapshots to time after the segments (0: none)")
    p.add_argument("--probe-every", type=int, default=0, help="sample contacts and pressure in the warm steps")
    p.add_argument("--set", action="append", default=[])
    res = run_case(p.parse_args(argv))
    if res is not None:
        print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "impact":
        sys.exit(impact_main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "case":
        sys.exit(_case_main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "prepare":
        sys.exit(prepare_main(sys.argv[2:]))
    sys.exit(main(sys.argv[1:]))
