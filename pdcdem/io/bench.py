"""Benchmark of the collective writers (not a test): time per snapshot and per checkpoint,
mpio against virtual, for synthetic grains on several ranks.

    python -m pdcdem.io.bench [--sizes 10000 100000] [--ranks 2] [--frames 5]

or `snapshot_bench()` from Python (it launches the ranks itself, with the venv's launcher
recorded by ./run setup). The grains are synthetic (no Simulation): random positions in a
square cell, owned by the horizontal strip that holds them, so each rank's ids are scattered
over the whole id range as in a run, and every snapshot pays the same redistribution to id
blocks as a run does. A checkpoint adds forces and 4 tangential springs per grain. The time
of one output is the slowest rank's, from a barrier to the file being closed on every rank.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def _launcher() -> list[str]:
    if os.environ.get("PDCDEM_MPIEXEC"):
        return shlex.split(os.environ["PDCDEM_MPIEXEC"])
    recorded = Path(sys.prefix) / "pdcdem-mpiexec"  # written by ./run setup into the venv
    return shlex.split(recorded.read_text().strip()) if recorded.exists() else ["mpiexec"]


def snapshot_bench(sizes=(10_000, 100_000), ranks: int = 2, frames: int = 5, writers=None,
                   out_dir: Path | None = None, quiet: bool = False) -> list[dict]:
    """Run the writer benchmark on `ranks` MPI processes; returns one dict per (size, writer)
    with the median seconds per snapshot and per checkpoint, and prints a table."""
    from .collective import has_mpio
    writers = list(writers or (["mpio"] if has_mpio() else []) + ["virtual"])
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        result = Path(tmp) / "result.json"
        cmd = _launcher() + ["-n", str(ranks), sys.executable, "-m", "pdcdem.io.bench", "--worker",
                             "--sizes", *map(str, sizes), "--frames", str(frames), "--writers", *writers,
                             "--dir", tmp, "--json", str(result)]
        env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
        subprocess.run(cmd, check=True, env=env)
        rows = json.loads(result.read_text())
    if not quiet:
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"snapshot benchmark: {ranks} ranks, median of {frames} frames, load average {load:.1f}")
        print(f"{'grains':>8} {'writer':>8} {'snapshot [ms]':>14} {'MB/frame':>9} {'MB/s':>7} {'checkpoint [ms]':>16}")
        for r in rows:
            print(f"{r['grains']:>8} {r['writer']:>8} {1e3 * r['snapshot_s']:>14.1f} {r['frame_mb']:>9.2f} "
                  f"{r['frame_mb'] / r['snapshot_s']:>7.0f} {1e3 * r['checkpoint_s']:>16.1f}")
    return rows


def _worker(sizes, frames, writers, folder, json_path):
    from mpi4py import MPI

    from ..parallel.strips import Box, Strips
    from ..state import Grains
    from .checkpoint import write_checkpoint
    from .h5md import Output
    comm = MPI.COMM_WORLD
    rows = []
    for n in sizes:
        side = float(np.sqrt(n)) * 0.05  # ~0.13 solid fraction of R = 0.01 m grains
        box = Box(side, side, True, "walls")
        strips = Strips(comm, box, 0.05)
        rng = np.random.default_rng(1)
        pos = rng.random((n, 2)) * side
        mine = np.flatnonzero(strips.owner(pos[:, 1]) == strips.rank)
        k = len(mine)
        g = Grains.create(pos[mine], rng.normal(size=(k, 2)), np.full(k, 0.01), np.ones(k), np.ones(k),
                          gid=mine, slots=16)
        g.force[:] = rng.normal(size=(k, 2))
        g.h_n[:] = 4
        g.h_partner[:, :4] = rng.integers(0, n, (k, 4))
        g.h_xi[:, :4] = rng.normal(size=(k, 4))
        fields = {"gid": g.gid, "pos": g.pos, "vel": g.vel, "angle": g.angle, "spin": g.spin, "radius": g.radius}
        for writer in writers:
            path = Path(folder) / f"bench_{n}_{writer}.h5"
            out = Output(path, strips, comm, n, {"scene_name": "snapshot benchmark"}, box, writer)
            sim = SimpleNamespace(grains=g, strips=strips, comm=comm, step_count=0, t=0.0, dt=1e-4, build_step=0,
                                  scene=SimpleNamespace(to_toml=lambda: "[scene]\nname = \"bench\"\n"))
            snap, ckpt = [], []
            for frame in range(frames):
                comm.Barrier()
                t0 = time.perf_counter()
                out.snapshot(frame, 1e-4 * frame, fields)
                snap.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
                comm.Barrier()
                t0 = time.perf_counter()
                sim.step_count = frame
                write_checkpoint(path.with_name(path.stem + ".checkpoint.h5"), sim, out.kind, {}, path.name)
                ckpt.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
            rows.append({"grains": n, "writer": writer, "ranks": comm.size, "snapshot_s": float(np.median(snap)),
                         "checkpoint_s": float(np.median(ckpt)), "frame_mb": n * 8 * 8 / 1e6,
                         "first_snapshot_s": snap[0]})
    if comm.rank == 0:
        Path(json_path).write_text(json.dumps(rows))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m pdcdem.io.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--writers", nargs="+", default=None, choices=("mpio", "virtual"))
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--dir", help=argparse.SUPPRESS)
    p.add_argument("--json", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        _worker(args.sizes, args.frames, args.writers, args.dir, args.json)
    else:
        snapshot_bench(args.sizes, args.ranks, args.frames, args.writers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
