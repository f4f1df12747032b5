"""The scaling model's inputs, measured on the ranks of one launch (docs/scaling.md).

    mpiexec -n P python -m pdcdem.parallel.scaling --method dem --density 357 --length-x 4 --length-y 4 \\
        --steps 400 --json out.json
    mpiexec -n P python -m pdcdem.parallel.scaling ... --height-per-rank 1.0   (weak: L_y = P x 1.0 m)
    srun -n P python -m pdcdem.parallel.scaling --grains-per-rank 10000 --json runs.jsonl (jobs/weak_scaling.sbatch)

A cell of the shear cell's grains (R = 0.02 m, its contact law), between walls, `--density`
grains per m^2 (357: the paper's dilute cell; 600: a dense random pack), runs --warm steps
(not timed), then --steps timed steps. Written on rank 0 as one JSON record: per rank the wall
and CPU time per step, the Simulation's timers (neighbours, contacts, integrate, halo, guard),
the owned grains, the halo rows received from the neighbour strips and made as periodic x
images, the messages and bytes of one halo refresh; then the guard's reduction (bytes, time
per call over many calls) and a ping-pong between ranks 0 and 1 (latency, bandwidth) of this
machine's MPI through mpi4py. A measurement, not a test: times depend on the machine and its
load (the record holds the load average).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np
from mpi4py import MPI

from .rows import STATE_WIDTH

BYTES = 8  # float64 rows


def halo_counts(sim) -> dict:
    """This rank's halo as the last list build fixed it: rows received from the neighbour
    strips, rows made as periodic x images, and the messages and bytes one refresh sends to
    other ranks (a one-rank ring sends to itself: no message)."""
    plan = sim.plan
    received = sum(len(buf) for _, source, _, buf in plan.recvs if source != sim.strips.rank)
    sent_rows = sum(len(sel) for _, dest, _, sel, _, _ in plan.sends if dest != sim.strips.rank)
    messages = len(plan.messages)  # one per peer rank (both links of a ring of two in one)
    return {"halo_rows": int(received), "image_rows": int(len(plan.image_src)), "sent_rows": int(sent_rows),
            "messages": int(messages), "bytes": int(sent_rows * STATE_WIDTH * BYTES)}


def guard_cost(sim, calls: int) -> tuple[int, float]:
    """(bytes each rank contributes, seconds per call) of the guard's per-step reduction."""
    strips = sim.strips
    buf = sim.guard.buf.copy()
    n_sum = len(sim.stats)
    strips.comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(calls):
        strips.guard_reduction(buf.copy(), n_sum)
    return int(buf.nbytes), (time.perf_counter() - t0) / calls


def self_exchange(comm, rows: int, calls: int = 200) -> float:
    """Seconds per halo-refresh-like exchange of a rank with itself (two Isend/Irecv pairs of
    `rows` state rows and a Waitall): the Python/mpi4py cost of an exchange, without a network
    or a peer to wait for."""
    send = np.zeros((max(1, rows), STATE_WIDTH))
    recv = [np.empty_like(send), np.empty_like(send)]
    me = comm.rank
    t0 = time.perf_counter()
    for _ in range(calls):
        requests = [comm.Irecv(recv[k], source=me, tag=40 + k) for k in range(2)]
        requests += [comm.Isend(send, dest=me, tag=40 + k) for k in range(2)]
        MPI.Request.Waitall(requests)
    return (time.perf_counter() - t0) / calls


def ping_pong(comm, sizes=(8, 4096, 65536, 1 << 20), rounds=50) -> list[tuple[int, float]]:
    """(bytes, one-way seconds) between ranks 0 and 1 with mpi4py buffer Send/Recv (median
    of rounds); the other ranks wait."""
    out = []
    for n in sizes:
        buf = np.zeros(max(1, n // BYTES))
        times = []
        comm.Barrier()
        for _ in range(rounds):
            t0 = time.perf_counter()
            if comm.rank == 0:
                comm.Send(buf, dest=1, tag=7)
                comm.Recv(buf, source=1, tag=7)
            elif comm.rank == 1:
                comm.Recv(buf, source=0, tag=7)
                comm.Send(buf, dest=0, tag=7)
            times.append((time.perf_counter() - t0) / 2)
        out.append((int(buf.nbytes), float(np.median(times))))
    return out


def scene_for(args, size: int):
    from .. import scene as scn
    if args.grains_per_rank:  # weak: strips of G grains each, as wide as high unless --length-x
        args.length_x = args.length_x or math.sqrt(args.grains_per_rank / args.density)
        args.height_per_rank = args.grains_per_rank / (args.density * args.length_x)
    args.length_x = args.length_x or 4.0
    length_y = args.height_per_rank * size if args.height_per_rank else args.length_y
    count = int(round(args.density * args.length_x * length_y))
    keys = [f"scene.method={args.method}", f"grains.count={count}", f"domain.length_x={args.length_x}",
            f"domain.length_y={length_y}", "time.t_end=1000", "output.progress=false", "initial.fluctuation=0.2"]
    if args.method == "dcdem":
        keys.append(f"dcdem.points={args.points}")
    return scn.load("shear_cell", keys + list(args.overrides))


def measure(args, comm=None) -> dict | None:
    """Collective: the record (on rank 0; None elsewhere)."""
    from ..simulation import Simulation
    comm = comm or MPI.COMM_WORLD
    s = scene_for(args, comm.size)
    sim = Simulation(s, comm)
    sim.run(args.warm)
    builds0 = sim.rebuilds
    # rounds of steps/rounds steps; each quantity per step is the least over the rounds (the
    # round least disturbed by other work on the machine)
    per_step = {}
    steps = max(1, args.steps // args.rounds)
    for _ in range(args.rounds):
        timers0 = dict(sim.timers)
        comm.Barrier()
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run(steps)
        got = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
               **{k: sim.timers[k] - timers0[k] for k in sim.timers}}
        for k, v in got.items():
            per_step[k] = min(per_step.get(k, math.inf), v / steps)
    mine = {"grains": len(sim.grains), **per_step,
            **halo_counts(sim), "height": float(sim.strips.edges[sim.strips.rank + 1] - sim.strips.edges[sim.strips.rank])}
    ranks = comm.gather(mine, root=0)
    guard_bytes, guard_seconds = guard_cost(sim, args.guard_calls)
    guard_seconds = comm.allreduce(guard_seconds, op=MPI.MAX)
    pp = ping_pong(comm) if comm.size > 1 else []
    mean_rows = max(1, int(np.mean([r["sent_rows"] for r in ranks]) / 2)) if comm.rank == 0 else 1
    own = self_exchange(comm, comm.bcast(mean_rows))
    own = comm.allreduce(own, op=MPI.MIN)
    if comm.rank != 0:
        return None
    return {"method": args.method, "points": args.points if args.method == "dcdem" else 0, "density": args.density,
            "length_x": args.length_x, "length_y": s["domain.length_y"], "n": int(sum(r["grains"] for r in ranks)),
            "ranks": comm.size, "steps": steps * args.rounds, "rounds": args.rounds, "builds": sim.rebuilds - builds0, "reach": sim.strips.reach,
            "dt": sim.dt, "per_rank": ranks, "guard_bytes": guard_bytes, "guard_seconds": guard_seconds,
            "ping_pong": pp, "self_exchange": own, "weak": bool(args.height_per_rank or args.grains_per_rank), "load": list(os.getloadavg()), "cpus": os.cpu_count(),
            "mpi": MPI.Get_library_version().splitlines()[0].strip()}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pdcdem.parallel.scaling", description=__doc__.split("\n\n")[0])
    p.add_argument("--method", choices=("dem", "dcdem"), default="dem")
    p.add_argument("--points", type=int, default=30, help="DCDEM surface points Np")
    p.add_argument("--density", type=float, default=357.0, help="grains per m^2 (357: the paper's cell)")
    p.add_argument("--length-x", type=float, default=None, help="default 4 m (--grains-per-rank: a square strip)")
    p.add_argument("--length-y", type=float, default=4.0)
    p.add_argument("--height-per-rank", type=float, default=None,
                   help="weak scaling: L_y = ranks x this (N grows with the ranks)")
    p.add_argument("--grains-per-rank", type=float, default=None,
                   help="weak scaling with this many grains per rank (sets --height-per-rank)")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--warm", type=int, default=100)
    p.add_argument("--rounds", type=int, default=3, help="timed rounds (the least time per step is kept)")
    p.add_argument("--guard-calls", type=int, default=200)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", default=None, help="append the record to this file (one JSON object a line)")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    record = measure(args)
    if record is not None:
        line = json.dumps(record)
        if args.json:
            with open(args.json, "a") as f:
                f.write(line + "\n")
        else:
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
