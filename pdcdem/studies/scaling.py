"""Scaling of the strip decomposition: a latency-bandwidth model fed by measured inputs,
checked against runs on 1..4 ranks here, predicting 1e5-1e7 grains on 8-1024 ranks.

    python -m pdcdem study scaling [--quick] [-o docs/scaling.md]     (./run scaling)
    python -m pdcdem study scaling --from-raw RUNS.jsonl [...] -o FILE (the table of jobs/weak_scaling.sbatch)

Every measurement is a `python -m pdcdem.parallel.scaling` launch (pdcdem/parallel/scaling.py),
one JSON record each, kept next to the report (`scaling.jsonl`) so the report can be rewritten
without running (--from-raw).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from ..parallel.strips import largest_strip_count
from .runner import ROOT, StudyError, cpu_model, launcher

# A cluster interconnect, for the predictions (docs/scaling.md cites the figures): alpha = 1.5 us
# per message, a little above published MPI small-message latencies between two InfiniBand
# nodes (0.9-1.2 us), and beta = 0.8 x the link rate (HDR 200 Gb/s, EDR 100 Gb/s).
NETWORKS = {"HDR": (1.5e-6, 0.8 * 200e9 / 8), "EDR": (1.5e-6, 0.8 * 100e9 / 8)}
# The Python/mpi4py cost of one exchange (packing, the calls, the wait bookkeeping) is not the
# network's: it is measured here (`self_exchange`) and added per message.
STATE_BYTES = 6 * 8  # a halo state row (rows.STATE_WIDTH float64)
CASES = {  # label: (method, Np, grains per m^2): dilute is the paper's cell (phi = 0.45), packed the
    # densest a random pack places (phi = 0.53); denser states need a compressed pack (minutes)
    "DEM dilute": ("dem", 0, 357.0), "DEM packed": ("dem", 0, 420.0),
    "DCDEM Np=30 dilute": ("dcdem", 30, 357.0), "DCDEM Np=30 packed": ("dcdem", 30, 420.0)}
SIZES = (1e5, 1e6, 1e7)
RANKS = (8, 16, 32, 64, 128, 256, 512, 1024)


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_true", help="fewer steps and only DEM dilute on 3 and 4 ranks")
    p.add_argument("-o", "--out", type=Path, default=None, help="the report (default docs/scaling.md)")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--from-raw", type=Path, nargs="+", default=None, metavar="JSONL",
                   help="write the report from these records (scaling.jsonl, a job's runs.jsonl) without running")


# ---- the model
def model_step(c: float, n_area: float, reach: float, n: float, ranks: int, shape: tuple[float, float],
               net: tuple[float, float], overhead: dict, decomposition: str = "strips") -> dict | None:
    """Predicted seconds per step on `ranks` ranks of a cell of n grains, n_area per m^2,
    L_x x L_y = shape; c: seconds per grain-step of the kernels (owned and halo rows alike);
    net: (alpha s, beta B/s); overhead: measured per-message `o` and per-step fixed `t0` [s].
    strips: P strips of height L_y / P (None if thinner than the reach: refused); tiles: a
    sqrt(P) x sqrt(P) grid (P a square), halo on four sides and four corners."""
    lx, ly = shape
    alpha, beta = net
    if decomposition == "strips":
        h = ly / ranks
        if ranks > largest_strip_count(0.0, ly, reach):  # refused as Strips refuses it
            return None
        sides = 2 if ranks > 2 else (1 if ranks == 2 else 0)  # walls: the end strips have one neighbour
        halo = sides * n_area * reach * lx                    # rows received from the neighbour strips
        images = 2.0 * n_area * reach * (h + sides * reach)   # periodic x images of owned and halo rows
        messages = sides
        side_rows = n_area * reach * lx
    else:
        k = math.isqrt(ranks)
        if k * k != ranks:
            return None
        wx, wy = lx / k, ly / k
        if min(wx, wy) < reach:
            return None
        halo = n_area * reach * (2 * wx + 2 * wy + 4 * reach)  # four sides and four corners
        images = 0.0                                            # x periodicity is a neighbour tile
        messages = 8
        side_rows = n_area * reach * max(wx, wy)
    owned = n / ranks
    compute = c * (owned + halo + images)
    exchange = 0.0 if ranks == 1 else messages * (overhead["o"] + alpha) + side_rows * STATE_BYTES / beta
    steps = max(1, math.ceil(math.log2(ranks))) if ranks > 1 else 0
    guard = 0.0 if ranks == 1 else overhead["o"] + steps * alpha + ranks * overhead["guard_bytes"] / beta
    return {"step": compute + exchange + guard + overhead["t0"], "compute": compute, "exchange": exchange,
            "guard": guard, "halo_fraction": (halo + images) / owned, "owned": owned}


# ---- inputs from the records
def _by(records, method, density, ranks, weak=None):
    out = [r for r in records if r["method"] == method and r["density"] == density and r["ranks"] == ranks
           and (weak is None or bool(r.get("weak")) == weak)]
    return out[-1] if out else None


def fixed_cost(records, method: str, density: float) -> float:
    """The fixed CPU per step (t0): the intercept of CPU per step against rows over the 1-rank
    runs of one case at two sizes (the strong and the weak cell), else 0."""
    ones = [r for r in records if r["method"] == method and r["density"] == density and r["ranks"] == 1]
    points = sorted({(q["grains"] + q["image_rows"], q["cpu"]) for r in ones for q in r["per_rank"]})
    if len(points) < 2 or points[0][0] == points[-1][0]:
        return 0.0
    (n0, t0), (n1, t1) = points[0], points[-1]
    return max(0.0, t0 - n0 * (t1 - t0) / (n1 - n0))


def local_network(records) -> tuple[float, float]:
    """(latency s, bandwidth B/s) of this machine's MPI from the ping-pongs: the least
    small-message time, and the largest message over its time less that latency."""
    pps = [r["ping_pong"] for r in records if r.get("ping_pong")]
    if not pps:
        return 0.0, 1e18
    alpha = min(pp[0][1] for pp in pps)
    return alpha, max(n / t for pp in pps for n, t in pp if n >= 65536)


def inputs(records) -> dict:
    """The model's inputs per case, from the 1-rank runs (costs) and the multi-rank ones
    (per-message overhead: the self-exchange; the guard's bytes)."""
    out = {}
    multi = [r for r in records if r["ranks"] > 1]
    o = min((r["self_exchange"] for r in records if "self_exchange" in r), default=2e-5)
    guard_bytes = multi[0]["guard_bytes"] if multi else 120
    for label, (method, _, density) in CASES.items():
        one = _by(records, method, density, 1, weak=False) or _by(records, method, density, 1)
        if one is None:
            continue
        r0 = one["per_rank"][0]
        t0 = fixed_cost(records, method, density)
        rows = r0["grains"] + r0["image_rows"]
        out[label] = {"c": (r0["cpu"] - t0) / rows, "n_area": one["n"] / (one["length_x"] * one["length_y"]),
                      "reach": one["reach"], "t0": t0,
                      "o": o, "guard_bytes": guard_bytes, "n": one["n"]}
    return out


# ---- running the measurements
def _measure(ranks: int, method: str, points: int, density: float, steps: int, raw: Path, weak: bool):
    cmd = [sys.executable, "-m", "pdcdem.parallel.scaling", "--method", method, "--points", str(points),
           "--density", str(density), "--length-x", "4", "--steps", str(steps), "--warm", str(max(50, steps // 3)),
           "--json", str(raw)]
    cmd += ["--height-per-rank", "1.0"] if weak else ["--length-y", "4"]
    if ranks > 1:
        cmd = launcher() + ["-n", str(ranks)] + cmd
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800, cwd=ROOT)
    if p.returncode:
        raise StudyError(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return " ".join(cmd[cmd.index("-m") - 1:]).replace(sys.executable, "python")


def run_all(args, raw: Path) -> list[str]:
    raw.parent.mkdir(parents=True, exist_ok=True)
    raw.unlink(missing_ok=True)
    steps = 120 if args.quick else args.steps
    shown = []
    for label, (method, points, density) in CASES.items():
        for p in args.ranks:
            if args.quick and p > 2 and label != "DEM dilute":
                continue
            print(f"scaling: {label}, {p} rank(s), strong", flush=True)
            shown.append(_measure(p, method, points, density, steps, raw, weak=False))
    for p in args.ranks:
        print(f"scaling: DEM dilute, {p} rank(s), weak", flush=True)
        shown.append(_measure(p, "dem", 0, 357.0, steps, raw, weak=True))
    return shown


def _command(r) -> str:
    """The launch that made a record, from the record."""
    cell = (f"--height-per-rank {r['length_y'] / r['ranks']:.6g} --length-x {r['length_x']:.6g}" if r.get("weak")
            else f"--length-x {r['length_x']:.6g} --length-y {r['length_y']:.6g}")
    launch = f"mpiexec -n {r['ranks']} " if r["ranks"] > 1 else ""
    return (f"{launch}python -m pdcdem.parallel.scaling --method {r['method']} --points {r['points'] or 30} "
            f"--density {r['density']:g} {cell} --steps {r['steps']}")


def load(paths) -> list[dict]:
    records = []
    for path in paths:
        for line in Path(path).read_text().splitlines():
            if line.strip():
                records.append(json.loads(line))
    return records


# ---- the report
def _ms(x):
    return "—" if x is None else f"{1e3 * x:.3g}"


def _table(header, rows) -> list[str]:
    return ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |",
            *("| " + " | ".join(str(v) for v in row) + " |" for row in rows)]


def measured_table(records) -> list[str]:
    rows = []
    for r in sorted(records, key=lambda r: (bool(r.get("weak")), r["method"], r["density"], r["ranks"])):
        slow = max(r["per_rank"], key=lambda q: q["wall"])
        kern = max(q["neighbours"] + q["contacts"] + q["integrate"] for q in r["per_rank"])
        halo = [q["halo_rows"] for q in r["per_rank"]]
        name = f"{r['method'].upper()}" + (f" Np={r['points']}" if r["points"] else "")
        rows.append([("weak" if r.get("weak") else "strong"), name, f"{r['density']:g}", r["n"], r["ranks"],
                     f"{r['length_x']:.3g} x {r['length_y']:.3g}", _ms(slow["wall"]), _ms(kern), _ms(slow["halo"]),
                     _ms(slow["guard"]), f"{min(halo)}-{max(halo)}", max(q["messages"] for q in r["per_rank"]),
                     max(q["bytes"] for q in r["per_rank"]), f"{r['guard_bytes']} x {r['ranks']}",
                     _ms(r["guard_seconds"]) if r["ranks"] > 1 else "—", f"{r['load'][0]:.1f}"])
    return _table(["scaling", "method", "grains/m^2", "N", "ranks", "cell (m)", "step (ms)", "kernels (ms)",
                   "halo (ms)", "guard (ms)", "halo rows/rank", "messages/refresh", "bytes/refresh",
                   "guard bytes", "guard call (ms)", "load (1 min)"], rows)


def check_table(records, inp) -> list[str]:
    """Predicted against measured here: the halo rows (counts, exact up to the grains'
    randomness) and the step (this machine: the measured per-message overhead, no network)."""
    rows = []
    for r in sorted(records, key=lambda r: (bool(r.get("weak")), r["method"], r["density"], r["ranks"])):
        label = next((k for k, v in CASES.items() if v[0] == r["method"] and v[2] == r["density"]), None)
        if label not in inp:
            continue
        i = inp[label]
        local = local_network([r])  # this run's own ping-pong: the machine's state at the time
        pred = model_step(i["c"], i["n_area"], i["reach"], r["n"], r["ranks"], (r["length_x"], r["length_y"]),
                          local, i)
        halo = sorted(q["halo_rows"] for q in r["per_rank"])
        side = i["n_area"] * i["reach"] * r["length_x"]
        want = [side * (1 if k in (0, r["ranks"] - 1) else 2) for k in range(r["ranks"])] if r["ranks"] > 1 else [0]
        slow = max(q["wall"] for q in r["per_rank"])
        kern = max(q["neighbours"] + q["contacts"] + q["integrate"] for q in r["per_rank"])
        over = "yes" if r["ranks"] > (r.get("cpus") or 2) else "no"
        rows.append([("weak" if r.get("weak") else "strong"), label, r["n"], r["ranks"], over,
                     _ms(local[0]) if r["ranks"] > 1 else "—",
                     f"{min(want):.0f}-{max(want):.0f}", f"{halo[0]}-{halo[-1]}", _ms(pred["compute"]), _ms(kern),
                     _ms(pred["step"]), _ms(slow), f"{slow / pred['step']:.2f}"])
    return _table(["scaling", "case", "N", "ranks", "oversubscribed", "latency here (ms)", "halo rows/rank, model",
                   "measured", "kernels, model (ms)", "measured", "step, model (ms)", "measured", "measured/model"],
                  rows)


def prediction_tables(inp) -> list[str]:
    lines = []
    for label in ("DEM dilute", "DEM packed", "DCDEM Np=30 packed"):
        if label not in inp:
            continue
        i = inp[label]
        lines += ["", f"### Strong scaling, {label} ({i['n_area']:.0f} grains/m^2, reach {i['reach']:.4f} m, "
                      f"c = {1e9 * i['c']:.0f} ns per grain-step), HDR", "",
                  "Milliseconds per step and parallel efficiency E = T(1) / (P T(P)) in a square cell; "
                  "strips, and a sqrt(P) x sqrt(P) grid of tiles where P is a square. — : the strips would be "
                  "thinner than the reach (refused).", ""]
        header = ["N", "cell (m)", "max strips", "strips pay to (h = 2 reach)"] + [f"P = {p}" for p in RANKS]
        rows = []
        for n in SIZES:
            side = math.sqrt(n / i["n_area"])
            one = model_step(i["c"], i["n_area"], i["reach"], n, 1, (side, side), NETWORKS["HDR"], i)["step"]
            cells = []
            for p in RANKS:
                s = model_step(i["c"], i["n_area"], i["reach"], n, p, (side, side), NETWORKS["HDR"], i)
                t = model_step(i["c"], i["n_area"], i["reach"], n, p, (side, side), NETWORKS["HDR"], i, "tiles")
                txt = "—" if s is None else f"{_ms(s['step'])} ({one / (p * s['step']):.0%})"
                if t is not None:
                    txt += f"; tiles {_ms(t['step'])} ({one / (p * t['step']):.0%})"
                cells.append(txt)
            rows.append([f"{n:.0e}", f"{side:.0f} x {side:.0f}", int(side / i["reach"]),
                         int(side / (2 * i["reach"]))] + cells)
        lines += _table(header, rows)
    if "DEM dilute" in inp:
        i = inp["DEM dilute"]
        lines += ["", "### Weak scaling, DEM dilute: 1e4 grains per rank, strips of fixed height (L_y grows with P)", ""]
        rows = []
        g, lx = 1e4, math.sqrt(1e4 / i["n_area"])
        one = model_step(i["c"], i["n_area"], i["reach"], g, 1, (lx, lx), NETWORKS["HDR"], i)["step"]
        for net in NETWORKS:
            cells = []
            for p in RANKS:
                s = model_step(i["c"], i["n_area"], i["reach"], g * p, p, (lx, lx * p), NETWORKS[net], i)
                cells.append(f"{_ms(s['step'])} ({one / s['step']:.0%})")
            rows.append([net] + cells)
        lines += _table(["network"] + [f"P = {p}" for p in RANKS], rows)
    return lines


def report(records, shown, out: Path, command: str):
    inp = inputs(records)
    loads = [r["load"][0] for r in records]
    lines = ["# Scaling of the strip decomposition", "",
             f"Generated by `{command}` (pdcdem/studies/scaling.py; measurements by pdcdem/parallel/scaling.py) on "
             f"{time.strftime('%Y-%m-%d %H:%M')}, {cpu_model()}, {records[0]['cpus']} cores, {records[0]['mpi']}. "
             f"Load average (1 min) during the runs: {min(loads):.1f}-{max(loads):.1f}: the machine was shared "
             "with other work, so the times here are upper bounds and vary between runs; the counts (grains, "
             "halo rows, messages, bytes) do not depend on the load.", "", MODEL_TEXT, "",
             "## Inputs measured here", ""]
    rows = [[k, f"{v['n_area']:.0f}", f"{v['reach']:.4f}", f"{1e9 * v['c']:.0f}", f"{1e6 * v['t0']:.0f}",
             f"{1e6 * v['o']:.0f}", v["guard_bytes"]] for k, v in inp.items()]
    lines += _table(["case", "grains/m^2", "reach (m)", "c: ns per grain-step", "t0: fixed us per step",
                     "o: us per exchange (self-exchange, mpi4py)", "guard bytes per rank"], rows)
    lines += ["", "## The runs", "", *measured_table(records), "",
              "`step`: wall time per step of the slowest rank; `kernels`: its neighbour build, contacts and "
              "integration; `halo`: refreshing (and at builds making) the halo, with the wait for the neighbours; "
              "`guard`: the per-step reduction with the wait for the slowest rank. `guard call`: one "
              "reduction alone (many calls, after a barrier).", "",
              "## The model against these runs", "",
              "With the inputs above and this machine's MPI as the network: each run's own one-way 8-byte "
              "ping-pong between ranks 0 and 1 as alpha (`latency here`), its best large-message rate as beta. "
              "`kernels, model`: c times the slowest rank's rows, in CPU time; `measured`: that rank's wall time in "
              "the kernels. `step, model`: T(P) of the model.", "", *check_table(records, inp), "",
              "How to read it. The halo rows the model predicts (n r L_x per neighbour strip) are the ones "
              "measured, on every rank count: the counts do not depend on the machine. The times do: c is CPU "
              "time, and on one rank measured/model is the share of a core the run got (the load average says "
              "how many processes wanted the 2 cores). On 2 ranks and more every step waits for the other ranks "
              "twice (halo refresh, guard), and each wait costs a scheduler time slice when the cores are "
              "shared: the `guard call` column (one reduction alone) shows it, milliseconds instead of the "
              "microseconds of a quiet node, and a ping-pong taken in the same run may or may not have caught "
              "it. Beyond 2 ranks the ranks share the 2 cores even on an idle machine (oversubscribed). So the "
              "step times of this table check nothing beyond `the synchronisations cost what the scheduler "
              "gives`; on a quiet machine `./run scaling` (or `jobs/weak_scaling.sbatch` on a cluster) fills "
              "it with numbers the model can be held to.",
              "", "## Predictions", *prediction_tables(inp), "", *limits_text(inp), "", "## Commands", "",
              *[f"    {c}" for c in shown]]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")


MODEL_TEXT = """## The model

One step on P strips (docs/model.md §6 for the decomposition), each rank holding N/P grains of a
cell L_x x L_y at n grains per m^2, strip height h = L_y / P, halo reach r (interaction range
plus Verlet skin):

- **compute** = c (N/P + H + I): c is the CPU time per row and step of a 1-rank run (process
  time, less the fixed part t0), over the owned rows, the halo rows received from the
  neighbour strips H = 2 n r L_x (one side for the end strips between walls), and the periodic x
  images I = 2 n r (h + 2r). Halo rows are priced like owned ones (they are binned and take part
  in the pair loop; they are not integrated: an upper bound).
- **exchange** = m (o + alpha) + n r L_x b / beta: the halo refresh, m = 2 messages (one to each
  neighbour strip) of n r L_x rows of b = 48 bytes; o is the Python/mpi4py cost of one exchange
  (measured here as a rank's exchange with itself), alpha and beta the network's latency and
  bandwidth.
- **guard** = o + ceil(log2 P) alpha + P g / beta: the per-step collective (an Allgather of g = 120
  bytes per rank, summed in rank order so every rank has the same bits). Its bytes grow with P:
  at 1024 ranks 123 kB per step, 6 us on HDR, still below its latency term.
- **t0**: the fixed Python work of a step (recorders, the schedule): the intercept of CPU time
  per step against rows over two 1-rank cell sizes (DEM dilute; 0 where only one size ran).
- Migration and the halo build happen at list builds only (every 10-30 steps, docs/bench.md):
  two more messages per build, left out (a few per cent of the exchange term).

T(P) = compute + exchange + guard + t0; strong-scaling efficiency E = T(1) / (P T(P)), weak
E = T(1) / T(P) at N/P fixed.

**The interconnect** of the predictions: alpha = 1.5 us per message, beta = 0.8 x the link rate.
HDR InfiniBand adapters run at 200 Gb/s per port with "sub-600ns latency" (NVIDIA ConnectX-6
user manual, https://docs.nvidia.com/networking/display/ConnectX6EN/Introduction; EDR, ConnectX-5:
100 Gb/s). Through MPI, OSU `osu_latency` between two nodes has been published at 1.18-1.20 us for
0-8 byte messages and 114.6 us for 1 MiB (9.2 GB/s; Open MPI, OSU 5.3.2,
https://gist.github.com/hppritcha/6a3acd0c192fcfd082bd543fc98e6fe6), and at 0.93 us with MPICH
over UCX (https://gist.github.com/jfgrimm/3af692a5475bdd4ed836b5a18197a209). alpha = 1.5 us is
a little above those. It matters little here: o, the Python cost of one exchange, is larger."""

def limits_text(inp) -> list[str]:
    """Where strips stop paying, with the numbers of the DEM dilute inputs."""
    i = inp.get("DEM dilute") or next(iter(inp.values()))
    r, n_area = i["reach"], i["n_area"]
    sides = [(n, math.sqrt(n / n_area)) for n in SIZES]
    stop = ", ".join(f"{int(L / (2 * r))} and {int(L / r)} for {n:.0e}" for n, L in sides)
    # grains per rank at which the compute equals the fixed costs of a step on HDR (64 ranks)
    fixed = model_step(i["c"], n_area, r, 64 * 1e4, 64, (math.sqrt(64e4 / n_area),) * 2, NETWORKS["HDR"], i)
    fixed_s = fixed["exchange"] + fixed["guard"] + i["t0"]
    even = fixed_s / max(i["c"], 1e-12)
    return ["## Where strips stop paying, and what tiles would gain", "",
            f"- A strip's halo is two layers of height r across the whole cell width, whatever P: H / (N/P) = "
            "2 r / h. At h = 2 r the halo is as large as the strip's own grains and the compute term alone caps "
            "the efficiency at one half; pdcdem refuses h < r (a grain could reach past its neighbour strip), "
            "naming the largest rank count that works (`largest_strip_count`). For a square cell of side L the "
            f"strips stop paying at P = L / (2 r) and end at P = L / r: {stop} dilute grains (r = {r:.4f} m).",
            f"- Below that, the fixed costs of a step decide: t0 plus the exchange and the collective, "
            f"{1e6 * fixed_s:.0f} us per step at 64 ranks on HDR (mostly Python: o = {1e6 * i['o']:.0f} us per "
            f"exchange here), against c N / P of compute with c = {1e9 * i['c']:.0f} ns: a rank needs about "
            f"{even:.0f} grains before its compute outweighs them, and several times that for a good "
            "efficiency.",
            "- A sqrt(P) x sqrt(P) grid of tiles has a halo of about 4 r L / sqrt(P) rows for (L / sqrt(P))^2 owned "
            "ones: the halo fraction grows like sqrt(P) instead of like P, and the limit moves from P = L / r to "
            "P = (L / r)^2. It pays with 8 messages per refresh (4 with a two-phase exchange) instead of 2, which "
            "costs more than it saves while strips are tall (h >> r) and the compute dominates, and wins where "
            "strips approach h = 2 r (the tables above: the `tiles` entries at square P).",
            "- Not modelled: load imbalance (the balance moves the edges to even the work, "
            "`parallel.balance_every`), the energy ledger's exact sums (one more collective on the steps that "
            "write a ledger row), output (collective HDF5 writes, docs/bench.md), and contention of many ranks "
            "on one node's memory bandwidth.",
            "- Memory, measured on this machine (2 cores that are not SMT siblings, one shared 8 MB L3): a "
            "compute-bound numba loop runs as fast beside a second one as alone, but a random gather over a 64 MB"
            " array takes 0.62 s instead of 0.37 s. So what a 2-rank step loses against half a 1-rank step is in "
            "the parts that wait on memory, the pair kernels: at 57120 dense grains (one process, CPU time, load "
            "1.5-2.9) the DEM kernel took 14.6 ms with 16 spring slots per grain, 16.3 ms beside a memory-bound "
            "process, and 12.5 and 13.4 ms with 8 (the used slots in fewer cache lines; equal grains now default "
            "to their partner bound, docs/model.md §2: 6 in this periodic pack, 14.3 ms against 14.5 with 8 and "
            "16.7 with 16 in a later round); the DCDEM Np = 90 kernel 118-120 ms with its 96 slots and 107-113 "
            "with 24, 7-20% slower beside the memory-bound process."]


def main(args) -> int:
    out = args.out or ROOT / "docs" / "scaling.md"
    raw = out.with_suffix(".jsonl")
    command = "python -m pdcdem study scaling" + (" --quick" if args.quick else "")
    if args.from_raw:
        records = load(args.from_raw)
        shown = [_command(r) for r in records]
        command += " --from-raw " + " ".join(str(p) for p in args.from_raw)
    else:
        shown = run_all(args, raw)
        records = load([raw])
    if not records:
        raise StudyError("no measurement records")
    report(records, shown, out, command)
    print(f"scaling: wrote {out}", flush=True)
    return 0
