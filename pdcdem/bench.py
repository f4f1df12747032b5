"""Benchmark: grain-steps per second of DEM and DCDEM on the shear-cell family, side by side
with LAMMPS on the same DEM scene, written to docs/bench.md. A measurement, never a test.

    python -m pdcdem bench                    the full table (about 6 min on 2 cores)
    python -m pdcdem bench --quick            N = 357 and 5712, one repeat and round (a minute)
    python -m pdcdem bench --no-lammps -o -   print the page instead of writing docs/bench.md

Cells: the paper's shear cell (357 grains in 1 m x 1 m, walls at -0.5/+0.5 m/s) and larger
periodic cells at the same area fraction (5712 grains in 4 m x 4 m, 57120 in 16 m x 10 m).
Each case runs in its own process (`mpiexec -n RANKS python -m pdcdem.bench case ...`): warm
steps (numba cache loaded, first contacts formed), then REPEATS timed segments whose median is
taken, with the step time split by the Simulation timers; every case runs ROUNDS times, the
rounds one after the other, and its median round is reported; after them a few snapshots are
written to time the output. The LAMMPS run starts from the same grains (positions, velocities,
radii, masses) with the same contact law, dt, walls and number of steps.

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

ROOT = Path(__file__).resolve().parents[1]
# name -> (grains.count, domain.length_x, domain.length_y): the area fraction of the paper's cell
CELLS = {357: (357, 1.0, 1.0), 5712: (5712, 4.0, 4.0), 57120: (57120, 16.0, 10.0)}
POINTS = (30, 90, 300)
# grain-steps per timed segment, the same for every method and LAMMPS: each N's cases then
# time the same steps of the same flow (the packing's first collisions thin out over the first
# thousands of steps, so a shorter DCDEM window, as before, was timed in a busier stretch than
# DEM's and LAMMPS's and the DCDEM/DEM ratios compared different flows); at 57k grains still
# ~100 steps (~9 list builds; a segment of 2 or 3 builds swung the median by ~15%)
WORK = 6e6
SNAPSHOTS = 5  # written after the timed segments to time the output
# m/s of random grain velocity on top of the linear shear profile: the first collisions within
# the warm steps instead of after ~1 s of shearing (the packing starts with no contact)
FLUCTUATION = 0.2


def _scene_overrides(n: int, method: str, points: int | None) -> list[str]:
    count, lx, ly = CELLS[n]
    sets = [f"scene.method={method}", f"grains.count={count}", f"domain.length_x={lx}",
            f"domain.length_y={ly}", f"initial.fluctuation={FLUCTUATION}", "output.progress=false",
            "time.t_end=1000.0"]
    if points:
        sets.append(f"dcdem.points={points}")
    return sets


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def snapshot_bench(*args, **kwargs):
    """The collective writers' benchmark: see pdcdem.io.bench.snapshot_bench."""
    from .io.bench import snapshot_bench as bench
    return bench(*args, **kwargs)


# ---------------------------------------------------------------- one case (inside mpiexec)
def run_case(args) -> dict | None:
    """Runs on every rank; returns the result on rank 0."""
    import resource

    import numpy as np
    from mpi4py import MPI

    from . import scene as scn
    from .io.h5md import Output
    from .physics.bundles import ST_CONTACTS
    from .recorders import Snapshots
    from .simulation import Simulation

    comm = MPI.COMM_WORLD
    s = scn.load("shear_cell", args.set)
    rss0 = _rss_bytes()
    t0 = time.perf_counter()
    sim = Simulation(s, comm)
    init = time.perf_counter() - t0
    sim.run(args.warm)
    segments, timers, contacts = [], [], []
    builds = sim.rebuilds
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
        # contacts a grain has at the end of the segment (each grain counts its own)
        contacts.append(sim.stats[ST_CONTACTS] / sim.strips.sum([len(sim.grains)])[0])
    builds = sim.rebuilds - builds  # neighbour-list builds in the timed segments
    peak = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss0, op=MPI.SUM)
    with tempfile.TemporaryDirectory() if comm.rank == 0 else _Null() as tmp:
        tmp = comm.bcast(tmp, root=0)
        out = Output.of(sim, Path(tmp) / "bench.h5")
        sim.add_recorder(Snapshots(out, 0.5 * sim.dt))  # a snapshot every step from here on
        sim.run(SNAPSHOTS - 1)
        comm.Barrier()
    n = int(sim.strips.sum([len(sim.grains)])[0])
    if comm.rank:
        return None
    k = int(np.argsort(segments)[len(segments) // 2])  # the median segment, with its timers
    return {"n": n, "ranks": comm.size, "method": s["scene.method"],
            "points": s["dcdem.points"] if s.is_dcdem else None, "dt": sim.dt, "steps": args.steps,
            "warm": args.warm, "segments": segments, "median": segments[k], "timers": timers[k],
            "contacts_per_grain": contacts[k], "init": init, "rss_per_grain": peak / n,
            "output_per_snapshot": out.seconds / SNAPSHOTS, "skin": sim.skin,
            "steps_per_build": args.repeats * args.steps / max(builds, 1)}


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


def lammps_inputs(folder: Path, n: int, steps: int, warm: int, repeats: int) -> dict:
    """Data file and input script of the DEM shear cell with N grains, from pdcdem's own
    initial state and contact law (so both codes integrate the same grains)."""
    import numpy as np

    from . import initial
    from . import scene as scn
    from .contact import damping_beta
    from .simulation import contact_time

    s = scn.load("shear_cell", _scene_overrides(n, "dem", None))
    pos, vel, radius = initial.random_pack(s)
    mass, _ = initial.grain_mass(s, radius)
    c = s.contact
    k_t = c.k_t if c.k_t is not None else c.k_n * 2 * (1 - c.poisson) / (2 - c.poisson)
    ct_ratio = c.damping_t_ratio if c.damping_t_ratio is not None else math.sqrt(k_t / c.k_n)
    light = np.sort(mass)[:2]
    m_pair = light[0] * light[1] / (light[0] + light[1])
    dt = contact_time(c.k_n, c.e_n, m_pair) / s["time.steps_per_collision"]
    beta = damping_beta(c.e_n)
    # LAMMPS damps with m_eff * gamma: pdcdem's C_n = beta sqrt(m_eff k_n), so gamma_n =
    # beta sqrt(k_n / m_eff), with m_eff = m/2 for a pair of equal grains and m at a wall
    m = float(mass[0])
    if not np.allclose(mass, m):
        raise ValueError("the LAMMPS side assumes equal grains")
    gn_pair, gn_wall = float(beta * math.sqrt(c.k_n / (m / 2))), float(beta * math.sqrt(c.k_n / m))
    ct_ratio, dt = float(ct_ratio), float(dt)
    lx, ly = float(s["domain.length_x"]), float(s["domain.length_y"])
    r = float(radius[0])
    areal = float(s["grains.density"] * s["grains.thickness"])  # mass per area of a disk
    lines = ["pdcdem shear cell (generated by pdcdem/bench.py)", "", f"{n} atoms", "1 atom types", "",
             f"0.0 {lx!r} xlo xhi", f"{-r!r} {ly + r!r} ylo yhi", f"{-r!r} {r!r} zlo zhi", "", "Atoms # sphere", ""]
    f = lambda x: repr(float(x))  # noqa: E731 (full precision, plain float syntax)
    lines += [f"{i + 1} 1 {f(2 * radius[i])} {f(areal)} {f(pos[i, 0])} {f(pos[i, 1])} 0.0" for i in range(n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {f(vel[i, 0])} {f(vel[i, 1])} 0.0 0.0 0.0 0.0" for i in range(n)]
    (folder / "cell.data").write_text("\n".join(lines) + "\n")
    vb, vt = s["domain.wall_velocity_bottom"], s["domain.wall_velocity_top"]
    law = f"{float(c.k_n)!r} {float(k_t)!r} {{gn}} {{gt}} {float(c.mu)!r} 1"
    script = f"""# DEM shear cell as pdcdem runs it: linear spring-dashpot (gran/hooke/history), disks
units si
dimension 2
atom_style sphere
boundary p f p
comm_modify vel yes
read_data cell.data
set type 1 density/disc {areal!r}
pair_style gran/hooke/history {law.format(gn=repr(gn_pair), gt=repr(ct_ratio * gn_pair))}
pair_coeff * *
neighbor {0.25 * r!r} bin
neigh_modify delay 0 every 1 check yes
fix wall_bottom all wall/gran hooke/history {law.format(gn=repr(gn_wall), gt=repr(ct_ratio * gn_wall))} yplane 0.0 NULL shear x {vb!r}
fix wall_top all wall/gran hooke/history {law.format(gn=repr(gn_wall), gt=repr(ct_ratio * gn_wall))} yplane NULL {ly!r} shear x {vt!r}
fix integrate all nve/sphere disc
fix plane all enforce2d
timestep {dt!r}
thermo {max(steps, 1)}
run {warm}
""" + "".join(f"run {steps}\n" for _ in range(repeats))
    (folder / "in.cell").write_text(script)
    return {"dt": dt, "n": n}


def run_lammps(lmp: list[str], n: int, ranks: int, steps: int, warm: int, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        info = lammps_inputs(folder, n, steps, warm, repeats)
        env = dict(os.environ, OMP_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
                   OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
        launcher = []
        if ranks > 1:  # Debian's lmp is built with Open MPI
            mpirun = shutil.which("mpirun.openmpi") or shutil.which("mpirun")
            launcher = [mpirun, "-np", str(ranks)]
        cmd = launcher + lmp + ["-in", "in.cell", "-log", "log.lammps", "-screen", "none"]
        r = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=3600)
        log = (folder / "log.lammps").read_text() if (folder / "log.lammps").exists() else ""
        if r.returncode:
            raise RuntimeError(f"LAMMPS failed ({' '.join(cmd)}): {r.stderr[-800:]}{log[-1500:]}")
        loops = [float(x) for x in re.findall(r"Loop time of ([0-9.eE+-]+) on", log)]
        if len(loops) != repeats + 1:
            raise RuntimeError(f"LAMMPS log has {len(loops)} loop times, expected {repeats + 1}")
        version = re.search(r"LAMMPS \(([^)]*)\)", log)
        builds = [int(x) for x in re.findall(r"Neighbor list builds = (\d+)", log)]
        segs = loops[1:]
        return {"n": info["n"], "ranks": ranks, "steps": steps, "segments": segs,
                "steps_per_build": steps / max(builds[-1], 1) if builds else None,
                "median": statistics.median(segs), "version": version.group(1) if version else "?",
                "dt": info["dt"]}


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


# ---------------------------------------------------------------- driver
def _mpiexec() -> list[str]:
    if os.environ.get("PDCDEM_MPIEXEC"):
        return os.environ["PDCDEM_MPIEXEC"].split()
    rec = ROOT / ".venv" / "pdcdem-mpiexec"
    if rec.exists():
        return rec.read_text().split()
    return [shutil.which("mpiexec") or "mpiexec"]


def measure(py: str, n: int, method: str, points: int | None, ranks: int, repeats: int) -> dict:
    steps = max(20, int(WORK / n))
    warm = max(20, steps // 4)
    cmd = [py, "-m", "pdcdem.bench", "case", "--steps", str(steps), "--warm", str(warm),
           "--repeats", str(repeats)]
    for kv in _scene_overrides(n, method, points):
        cmd += ["--set", kv]
    if ranks > 1:
        cmd = _mpiexec() + ["-n", str(ranks)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=7200)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode or not lines:
        raise RuntimeError(f"bench case failed ({' '.join(cmd)}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return json.loads(lines[-1])


def _median_rounds(results: list, key: tuple) -> list:
    """One result per case: the round with the median rate (with its segments and timers)."""
    cases = {}
    for r in results:
        cases.setdefault(tuple(r[k] for k in key), []).append(r)
    return [sorted(rs, key=_rate)[len(rs) // 2] for rs in cases.values()]


def _load() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def _rate(res: dict) -> float:
    return res["n"] * res["steps"] / res["median"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pdcdem bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="N = 357 and 5712, Np = 90 only, one repeat")
    p.add_argument("--repeats", type=int, default=3, help="timed segments per case and round (median reported)")
    p.add_argument("--rounds", type=int, default=3, help="runs of every case (the median round reported)")
    p.add_argument("--sizes", type=lambda t: [int(x) for x in t.split(",")], default=None,
                   help=f"grain counts, from {', '.join(map(str, CELLS))}")
    p.add_argument("--no-lammps", action="store_true", help="skip the LAMMPS side even if lmp is installed")
    p.add_argument("-o", "--out", default=str(ROOT / "docs" / "bench.md"), help="page to write ('-': print)")
    args = p.parse_args(argv)
    sizes = args.sizes or ([357, 5712] if args.quick else list(CELLS))
    bad = [n for n in sizes if n not in CELLS]
    if bad:
        p.error(f"--sizes {bad}: choose from {', '.join(map(str, CELLS))}")
    repeats = 1 if args.quick else args.repeats
    rounds = 1 if args.quick else args.rounds
    points = (90,) if args.quick else POINTS
    py = sys.executable
    lmp = None if args.no_lammps else lammps_binary()
    started = time.strftime("%Y-%m-%d %H:%M")
    loads = [_load()]

    def say(text):
        print(text, flush=True)

    # every case (pdcdem and LAMMPS) once per round, the rounds one after the other: a slow
    # spell of the machine (the same case's timing varies by up to ~30% between runs here)
    # then hits one round of many cases, and each case reports its median round
    results, lammps = [], []
    for k in range(rounds):
        for n in sizes:
            for ranks in (1, 2):
                for method, np_ in [("dem", None)] + [("dcdem", q) for q in points]:
                    res = measure(py, n, method, np_, ranks, repeats)
                    results.append(res)
                    say(f"round {k + 1}: pdcdem {method:5s} Np={np_ or '-':>3} N={n:6d} ranks={ranks}: "
                        f"{_rate(res):.4g} grain-steps/s ({res['contacts_per_grain']:.2f} contacts/grain)")
                if lmp:
                    steps = max(20, int(WORK / n))
                    res = run_lammps(lmp, n, ranks, steps, max(20, steps // 4), repeats)
                    lammps.append(res)
                    say(f"round {k + 1}: LAMMPS dem N={n:6d} ranks={ranks}: {_rate(res):.4g} grain-steps/s")
            loads.append(_load())
    results = _median_rounds(results, ("n", "method", "points", "ranks"))
    lammps = _median_rounds(lammps, ("n", "ranks"))
    with tempfile.TemporaryDirectory() as cache:
        cold = {m: startup(py, Path(cache) / m, m) for m in ("dem", "dcdem")}
        warm = {m: statistics.median(startup(py, Path(cache) / m, m) for _ in range(3)) for m in ("dem", "dcdem")}
    say(f"start-up: cold {cold}, warm {warm}")
    loads.append(_load())
    page = render(results, lammps, cold, warm, repeats, rounds, started, loads, lmp)
    if args.out == "-":
        print(page)
    else:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(page)
        say(f"wrote {args.out}")
    return 0


def render(results, lammps, cold, warm, repeats, rounds, started, loads, lmp) -> str:
    import platform

    import numba
    import numpy

    def find(n, method, points, ranks):
        for r in results:
            if (r["n"], r["method"], r["points"], r["ranks"]) == (n, method, points, ranks):
                return r
        return None

    def lfind(n, ranks):
        for r in lammps:
            if (r["n"], r["ranks"]) == (n, ranks):
                return r
        return None

    sizes = sorted({r["n"] for r in results})
    points = sorted({r["points"] for r in results if r["points"]})
    cpu = "?"
    if os.path.exists("/proc/cpuinfo"):
        m = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text())
        cpu = m.group(1).strip() if m else cpu
    # the bench's own ranks keep the 1-minute load near 1-2 between phases: only more than
    # the cores (other jobs) counts as a shared machine
    shared = any(float(x.split()[0]) > (os.cpu_count() or 1) for x in loads)
    out = ["# Benchmark", "",
           "Generated by `./run bench` (`python -m pdcdem bench`, pdcdem/bench.py); not a test. "
           f"Taken {started} on {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, "
           f"numpy {numpy.__version__}, numba {numba.__version__}"
           + (f", LAMMPS {lammps[0]['version']} ({lmp[0]})" if lammps else ", LAMMPS not run") + ".", "",
           f"Load average (1, 5, 15 min) before and between the phases: {'; '.join(loads)}. "
           + ("**The machine was shared while this ran** (other jobs raised the load), so the numbers "
              "are pessimistic and noisier than on an idle machine." if shared else "The machine was otherwise idle."),
           "", "Method: each case is its own process (`mpiexec -n RANKS python -m pdcdem.bench case`). It builds the "
           "scene, runs warm steps (not timed), then "
           f"{repeats} timed segment(s) of {WORK:.0e} grain-steps (the same steps for every method and for "
           "LAMMPS at a given N, so that every ratio compares the same stretch of the same flow); the median "
           "segment is taken, with the step time of the slowest "
           f"rank split by `Simulation.timers`. Every case (LAMMPS's too) runs in {rounds} round(s), one after "
           "the other, and the round with the median rate is reported: the same case's timing varies by up to "
           "~30% between runs on this machine. Grains start from the random packing with the linear shear "
           "profile, so the contact counts below are those of the first collisions, not the steady state.",
           "", "## Grain-steps per second", "",
           "| N | cell | ranks | DEM | " + " | ".join(f"DCDEM Np={q}" for q in points) + " | LAMMPS DEM | pdcdem/LAMMPS |",
           "| --- | --- | --- | --- | " + " | ".join("---" for _ in points) + " | --- | --- |"]
    for n in sizes:
        _, lx, ly = CELLS[n]
        for ranks in (1, 2):
            d = find(n, "dem", None, ranks)
            if d is None:
                continue
            cells = [f"{_rate(d):.3g}"] + [f"{_rate(c):.3g}" if (c := find(n, 'dcdem', q, ranks)) else "-" for q in points]
            lm = lfind(n, ranks)
            ratio = f"{_rate(d) / _rate(lm):.2f}" if lm else "-"
            out.append(f"| {n} | {lx:g} m x {ly:g} m | {ranks} | " + " | ".join(cells)
                       + f" | {f'{_rate(lm):.3g}' if lm else '-'} | {ratio} |")
    head = ["| N | method | step | neighbours | contacts | integrate | halo | guard | other | steps/build "
            "| output per snapshot | contacts/grain | RSS/grain |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    known = ("neighbours", "contacts", "integrate", "halo", "guard")
    for ranks in (1, 2):
        out += ["", f"## Where the step time goes, {ranks} rank{'s' * (ranks > 1)} (ms per step, slowest rank)", ""] + head
        for n in sizes:
            for method, q in [("dem", None)] + [("dcdem", q) for q in points]:
                r = find(n, method, q, ranks)
                if r is None:
                    continue
                step = r["median"] / r["steps"] * 1e3
                t = {k: v * 1e3 for k, v in r["timers"].items()}
                other = step - sum(t.get(k, 0.0) for k in known)
                name = "DEM" if method == "dem" else f"DCDEM Np={q}"
                out.append(f"| {n} | {name} | {step:.3f} | " + " | ".join(f"{t.get(k, 0.0):.3f}" for k in known)
                           + f" | {other:.3f} | {r.get('steps_per_build', float('nan')):.1f} "
                           f"| {r['output_per_snapshot'] * 1e3:.1f} ms | {r['contacts_per_grain']:.2f} "
                           f"| {r['rss_per_grain'] / 1024:.1f} KiB |")
    out += ["", "`neighbours`: building the Verlet lists and the arrays of owned and halo grains the kernels read, "
            "only at list builds (once every `steps/build` steps), averaged over all steps; `halo`: "
            "refreshing the halo copies (on 2 ranks with the wait for the other rank) and, at builds, folding "
            "the grains into the cell, migration, the spatial sort (every 1000 steps) and the halo build; "
            "`guard` is the per-step check (its sums are taken in the integration pass; on 2 ranks this column is "
            "its one reduction, with the wait for the other rank). "
            "`other`: recorders (energy ledger), Python glue between the timed parts. `output per snapshot`: one "
            "H5MD frame of all grains (collective write, after the timed segments); at the scene's one snapshot per "
            "simulated second it is paid once every ~4250 steps. `RSS/grain`: peak resident memory growth of all "
            "ranks from building the simulation to the end of the run, over N (at small N it is mostly the fixed cost "
            "of the interpreter, numba and MPI; read it at the largest N).", "",
            "## Start-up", "",
            "`python -m pdcdem run shear_cell` for one step, wall time of the whole process (1 rank):", "",
            "| method | cold numba cache | warm numba cache (median of 3) |", "| --- | --- | --- |"]
    for m in cold:
        out.append(f"| {m.upper()} | {cold[m]:.1f} s | {warm[m]:.2f} s |")
    out += ["", "## Targets", ""] + targets(results, lammps, warm, find, lfind)
    out += ["", "## Where the gap is", ""] + limits(results, lammps, find, lfind)
    if lammps:
        out += ["", "## The LAMMPS side", "",
                "Written by `lammps_inputs()` from pdcdem's own initial state: `units si`, `dimension 2`, "
                "`atom_style sphere`, `boundary p f p`, disks with `set density/disc` (rho x thickness) and "
                "`fix nve/sphere disc` (J = m R^2/2), `fix enforce2d`, `pair_style gran/hooke/history` with "
                "pdcdem's k_n, k_t, mu and dashpots (LAMMPS damps with m_eff gamma, so gamma_n = beta sqrt(k_n/m_eff) "
                "with m_eff = m/2 between grains and m at a wall, gamma_t = (C_t/C_n) gamma_n), two `fix wall/gran "
                "hooke/history` planes moving with `shear x`, the same dt and the same steps. LAMMPS keeps a Verlet "
                "list with a skin (0.25 R, rebuilt when needed), pdcdem too (`neighbours.skin`, default 0.3 R_min, "
                "rebuilt when a grain has moved half of it). Time is "
                "LAMMPS's `Loop time` of each timed `run`, median over the segments."]
    return "\n".join(out) + "\n"


def targets(results, lammps, warm, find, lfind) -> list[str]:
    rows = ["| target | where we stand | met |", "| --- | --- | --- |"]
    for n in sorted({r["n"] for r in results if r["n"] >= 5712}):
        d, lm = find(n, "dem", None, 1), lfind(n, 1)
        if d and lm:
            ratio = _rate(d) / _rate(lm)
            rows.append(f"| DEM at least as fast as LAMMPS on 1 rank, N = {n} | pdcdem/LAMMPS = {ratio:.2f} "
                        f"({'gap: ' + format(1 / ratio, '.2f') + 'x slower' if ratio < 1 else 'faster'}) | {'yes' if ratio >= 1 else 'no'} |")
    for n in sorted({r["n"] for r in results}):
        d, c = find(n, "dem", None, 1), find(n, "dcdem", 90, 1)
        if d and c:
            f = (c["median"] / c["steps"]) / (d["median"] / d["steps"])
            rows.append(f"| DCDEM Np = 90 step <= 4x DEM step, N = {n} (1 rank) | {f:.1f}x | {'yes' if f <= 4 else 'no'} |")
    for method, q in [("dem", None)] + [("dcdem", q) for q in sorted({r["points"] for r in results if r["points"]})]:
        one, two = find(max(CELLS), method, q, 1), find(max(CELLS), method, q, 2)
        if one and two:
            eff = _rate(two) / _rate(one) / 2
            name = "DEM" if method == "dem" else f"DCDEM Np={q}"
            rows.append(f"| 2-rank efficiency >= 85% at N = {max(CELLS)}, {name} | {eff:.0%} | {'yes' if eff >= 0.85 else 'no'} |")
    for m, w in warm.items():
        rows.append(f"| warm start-up < 3 s ({m.upper()}) | {w:.2f} s | {'yes' if w < 3 else 'no'} |")
    return rows


def limits(results, lammps, find, lfind) -> list[str]:
    """What the measured split says about the largest cell (text around measured numbers)."""
    n = max(r["n"] for r in results)
    d = find(n, "dem", None, 1)
    if d is None:
        return []
    step = d["median"] / d["steps"]
    share = {k: v / step for k, v in d["timers"].items()}
    lines = [f"DEM at N = {n} on 1 rank: {step * 1e3:.2f} ms a step, of which the list builds "
             f"{share.get('neighbours', 0):.0%}, the contact kernels {share.get('contacts', 0):.0%}, integration "
             f"{share.get('integrate', 0):.0%}, halo refresh and folding {share.get('halo', 0):.0%}, the "
             f"guard {share.get('guard', 0):.0%}."]
    lm = lfind(n, 1)
    if lm:
        lines.append(f"LAMMPS takes {lm['median'] / lm['steps'] * 1e3:.2f} ms a step for the same grains. Both "
                     "keep Verlet lists with a skin and rebuild them when a grain has moved half the skin: "
                     f"LAMMPS every {lm.get('steps_per_build') or float('nan'):.0f} steps on average (skin "
                     f"0.25 R), pdcdem every {d.get('steps_per_build', float('nan')):.0f} (skin "
                     f"{d.get('skin', float('nan')) * 1e3:.3g} mm).")
    c = find(n, "dcdem", 90, 1)
    if c:
        cs = c["median"] / c["steps"]
        lines.append(f"DCDEM Np = 90 at N = {n}: {cs * 1e3:.2f} ms a step ({cs / step:.1f}x DEM); contact kernels "
                     f"{c['timers'].get('contacts', 0) / cs:.0%} (with placing the surface points of the grains "
                     f"that meet a partner or a wall), halo {c['timers'].get('halo', 0) / cs:.0%}, "
                     f"list builds with the assembly of owned and halo arrays {c['timers'].get('neighbours', 0) / cs:.0%}.")
    two = find(n, "dem", None, 2)
    if two:
        lines.append(f"On 2 ranks (DEM, N = {n}) the halo part is {two['timers'].get('halo', 0) / (two['median'] / two['steps']):.0%} "
                     f"and the guard's reduction {two['timers'].get('guard', 0) / (two['median'] / two['steps']):.0%} "
                     "of the step (slowest rank; the guard time includes waiting for the other rank).")
    return lines


def _case_main(argv) -> int:
    p = argparse.ArgumentParser(prog="python -m pdcdem.bench case")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--warm", type=int, required=True)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--set", action="append", default=[])
    res = run_case(p.parse_args(argv))
    if res is not None:
        print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "case":
        sys.exit(_case_main(sys.argv[2:]))
    sys.exit(main(sys.argv[1:]))
