"""Throughput of the strip decomposition: grain-steps per second and where the step time goes.

    mpiexec -n 2 python -m pdcdem.parallel.bench shear_cell --steps 2000 --set scene.method=dem

Runs SCENE for --warm steps (not timed: numba loads, contacts form), then --steps timed
steps, and prints on rank 0 the grain-steps/s and the share of the step time spent in the
halo (building it at list builds, refreshing it every step) and in migration (with load balance), and how much of
those two was spent blocked in MPI calls (waiting for messages, i.e. for the other rank), as
the slowest rank sees them. A measurement, not a test: numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from mpi4py import MPI


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m pdcdem.parallel.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("scene")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--warm", type=int, default=500)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    from .. import scene as scn
    from ..simulation import Simulation

    comm = MPI.COMM_WORLD
    s = scn.load(args.scene, ["output.progress=false", *args.overrides])
    sim = Simulation(s, comm)
    sim.run(args.warm)
    strips = sim.strips
    halo0, migrate0, wait0 = strips.halo_seconds, strips.migrate_seconds, strips.wait_seconds
    comm.Barrier()
    t0 = time.perf_counter()
    sim.run(args.steps)
    wall = time.perf_counter() - t0
    halo, migrate, wait = strips.halo_seconds - halo0, strips.migrate_seconds - migrate0, strips.wait_seconds - wait0
    n = int(strips.sum([len(sim.grains)])[0])
    worst = strips.max([halo, migrate, wall, wait])
    if comm.rank == 0:
        name = f"{s['scene.name']} {s['scene.method']}" + (f" Np={s['dcdem.points']}" if s.is_dcdem else "")
        print(f"{name}: {n} grains, {comm.size} rank(s), {args.steps} steps in {wall:.3f} s: "
              f"{n * args.steps / wall:.4g} grain-steps/s, {wall / args.steps * 1e3:.3f} ms/step; "
              f"of the step time: halo {worst[0] / worst[2]:.1%}, migration {worst[1] / worst[2]:.1%}, "
              f"blocked in their MPI calls {worst[3] / worst[2]:.1%} (slowest rank); "
              f"edges {np.array2string(strips.edges, precision=3)}")


if __name__ == "__main__":
    main()
