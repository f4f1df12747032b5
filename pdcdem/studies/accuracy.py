"""Error against run time: work-precision diagrams of DEM and DCDEM (issue 6).

    python -m pdcdem study accuracy [--quick] [-o docs/accuracy] [--repeats N]

Every point of a sweep is a real run of the code, in this process, on one rank; its error is
measured against a reference answer and its wall time is the median of repeats taken in
interleaved rounds (all points once, then all again), so that load from other processes on a
shared machine spreads over the points instead of biasing a few.

Cases and references
- normal impact (scene normal_impact, e_n = 0.8, mu = 0): restitution, contact time, peak
  normal force against the analytic linear spring-dashpot solution, for both methods (a
  converged DEM run, 4000 steps per collision, equals it to ~1e-7: the report shows both).
- full sliding impact (scene oblique_impact, theta = 50 deg, mu = 0.1, e_n = 1, k_n = 8e10 N/m
  so that the rigid limit holds to ~3e-4): spin omega R = 2 mu (1+e) (m*/m) v_n and the
  translational tangential velocity change mu (1+e) v_n (the analytic rigid limit).
- shear cell (scene shear_cell, 357 grains): binned profiles (stream-wise velocity,
  granular temperature, solid fraction) averaged over the second half of the run, against a
  reference run with a 4x finer dt than the finest point. The flow is chaotic, so runs with
  different dt decorrelate and part of any difference is statistical: a twin of the reference
  (same dt, initial velocities perturbed by 1e-9 m/s) measures that floor.
Observed orders: least-squares slopes of log(error) against log(dt) over a stated range of
steps per collision, each method against its own converged run (for DCDEM this isolates the
time integration from the model's error against DEM). Twice: on the integer steps per
collision a user types, and on "generic" dt (steps per collision + 0.25, + 0.5, worst of the
three phases). They differ: with a dashpot the contact force jumps by C_n v_n at first
touch and at separation, inside a step, and the impulse error of that step is O(dt); with
an integer number of steps per contact time the phases of the two jumps coincide and their
errors cancel in the restitution, for any other dt they do not.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import os
import pickle
import platform
import socket
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .runner import ROOT, cpu_model

INTEGRATORS = ("velocity_verlet", "semi_implicit_euler")
SHORT = {"velocity_verlet": "VV", "semi_implicit_euler": "SIE"}
NOMINAL_ORDER = {"velocity_verlet": 2, "semi_implicit_euler": 1}


# ------------------------------------------------------------------ analytic references
def linear_impact(k_n: float, e_n: float, m_eff: float, v0: float) -> dict:
    """Exact linear spring-dashpot impact (docs/model.md 2): restitution, contact time and peak force
    F = k x + c x' of x = v0/w_d exp(-zeta w0 t) sin(w_d t), maximised numerically."""
    from ..contact import damping_beta
    beta = damping_beta(e_n)
    w0 = math.sqrt(k_n / m_eff)
    zeta = 0.5 * beta
    wd = w0 * math.sqrt(1.0 - zeta * zeta)
    c = beta * math.sqrt(m_eff * k_n)
    t_c = math.pi / wd

    def force(t):
        ex = np.exp(-zeta * w0 * t)
        x = v0 / wd * ex * np.sin(wd * t)
        v = v0 * ex * (np.cos(wd * t) - zeta * w0 / wd * np.sin(wd * t))
        return k_n * x + c * v

    t = np.linspace(0.0, t_c, 20001)
    k = int(np.argmax(force(t)))
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
    for _ in range(200):  # golden-section refinement of the maximum
        a, b = hi - 0.618034 * (hi - lo), lo + 0.618034 * (hi - lo)
        if force(a) > force(b):
            hi = b
        else:
            lo = a
    return {"restitution": e_n, "contact_time": t_c, "peak_force": float(force(0.5 * (lo + hi)))}


def rigid_sliding(mu: float, e: float, v_n: float) -> dict:
    """Equal disks (J = m R^2/2) in full sliding: spin omega R = 2 mu (1+e) (m*/m) v_n and the
    relative tangential velocity change mu (1+e) v_n."""
    return {"spin": 2 * mu * (1 + e) * 0.5 * v_n, "tangential_change": mu * (1 + e) * v_n}  # spin as omega R


# ------------------------------------------------------------------ runs
def _scene(name, **keys):
    from .. import scene as scn
    return scn.load(name).with_values(output__progress=False, **keys)


def _timed_run(sim) -> float:
    t0 = time.perf_counter()
    sim.run()
    return time.perf_counter() - t0


def _stopped(p, error, keys) -> float:
    """A point whose run a guard stopped (a dt beyond what the flow tolerates): kept, with the
    cause, as an error of nan (never on a front)."""
    if not p.values:
        p.values = {k: math.nan for k in keys}
        p.note = f"stopped by the guard: {error}"
        p.ledger = {"max_relative_error": math.nan, "relative_error": math.nan}
    return math.nan


def peak_of(trace: np.ndarray) -> float:
    """Maximum of a sampled smooth signal: the parabola through the largest sample and its
    neighbours (the raw maximum of samples is off by ~F (w dt)^2/8, which would hide the
    integrator's own error)."""
    k = int(np.argmax(trace))
    if 0 < k < len(trace) - 1:
        a, b, c = trace[k - 1], trace[k], trace[k + 1]
        den = a - 2 * b + c
        if den < 0:
            return float(b - 0.125 * (c - a) ** 2 / den)
    return float(trace[k])


@dataclass
class Point:
    """One configuration of a sweep: what it runs and what it measured."""
    case: str
    method: str
    integrator: str
    spc: float
    points: int = 0
    q: float = 0.0
    values: dict = field(default_factory=dict)
    ledger: dict = field(default_factory=dict)
    walls: list = field(default_factory=list)
    dt: float = math.nan
    steps: int = 0
    note: str = ""
    errors: dict = field(default_factory=dict)       # against the case's reference answer
    self_errors: dict = field(default_factory=dict)  # against the same method's converged run

    @property
    def label(self) -> str:
        tail = f" Np={self.points} q={self.q:g}" if self.method == "dcdem" else ""
        return f"{self.case} {self.method.upper()} {SHORT[self.integrator]} spc={self.spc:g}{tail}"

    @property
    def wall(self) -> float:
        walls = [w for w in self.walls if np.isfinite(w)]
        return statistics.median(walls) if walls else math.nan


IMPACT_NORMAL = dict(contact__e_n=0.8, contact__mu=0.0)
SLIDING = dict(contact__e_n=1.0, contact__mu=0.1, contact__k_n=8e10, initial__impact_angle=50.0)


def impact_keys(case: str, p: Point) -> tuple[str, dict]:
    keys = dict(IMPACT_NORMAL if case == "normal" else SLIDING)
    keys.update(scene__method=p.method, time__integrator=p.integrator, time__steps_per_collision=float(p.spc))
    if p.method == "dcdem":
        keys.update(dcdem__points=p.points, dcdem__weight_exponent=float(p.q))
    return ("normal_impact" if case == "normal" else "oblique_impact"), keys


def run_impact(case: str, p: Point) -> float:
    """Run one impact point once; fills p.values/p.ledger the first time; returns wall time."""
    from mpi4py import MPI

    from ..recorders import ImpactRecorder
    from ..simulation import Simulation, SimulationError, contact_time
    name, keys = impact_keys(case, p)
    s = _scene(name, **keys)
    r1, r2 = s["initial.radii"]
    m1, m2 = (s["grains.density"] * math.pi * r * r * s["grains.thickness"] for r in (r1, r2))
    t_c = contact_time(s["contact.k_n"], s["contact.e_n"], m1 * m2 / (m1 + m2))
    v_n = s["initial.normal_speed"]
    gap = s["initial.gap"] if case == "normal" else 0.25 * t_c * v_n  # short free flight before contact
    s = s.with_values(initial__gap=gap, time__t_end=gap / v_n + 1.3 * t_c)
    sim = Simulation(s, MPI.COMM_SELF)
    rec = ImpactRecorder(1e9)  # no surface-force snapshot
    sim.add_recorder(rec)
    try:
        wall = _timed_run(sim)
    except SimulationError as e:
        keys = ("restitution", "contact_time", "peak_force") if case == "normal" else ("spin", "tangential_change")
        return _stopped(p, e, keys)
    if not p.values:
        sm, tr = rec.summary, rec.traces()
        if case == "normal":
            p.values = {"restitution": sm["restitution"], "contact_time": sm["contact_duration"],
                        "peak_force": peak_of(tr["normal_force"])}
        else:
            p.values = {"spin": abs(sm["spin_1"]) * r1, "tangential_change": abs(sm["tangential_velocity_change"])}
        p.ledger = sim.ledger.summary()
        p.dt, p.steps = sim.dt, sim.step_count
    return wall


def run_shear(p: Point, t_end: float, perturb: float = 0.0) -> float:
    """Shear cell to t_end; profiles over the second half. perturb > 0: seeded velocity noise."""
    from mpi4py import MPI

    from ..recorders import Profiles
    from ..simulation import Simulation, SimulationError
    keys = dict(scene__method=p.method, time__integrator=p.integrator, time__steps_per_collision=float(p.spc),
                time__t_end=t_end, output__profile_every=0.01, output__profile_window=0.5 * t_end,
                initial__fluctuation=perturb)
    sim = Simulation(_scene("shear_cell", **keys), MPI.COMM_SELF)
    prof = Profiles(sim, None)
    sim.add_recorder(prof)
    try:
        wall = _timed_run(sim)
    except SimulationError as e:
        return _stopped(p, e, ("velocity_x", "temperature", "solid_fraction"))
    if not p.values:
        res = prof.written[-1][2]
        p.values = {q: np.asarray(res[q], float) for q in ("velocity_x", "temperature", "solid_fraction")}
        p.ledger = sim.ledger.summary()
        p.dt, p.steps = sim.dt, sim.step_count
    return wall


def profile_error(a: dict, ref: dict) -> dict:
    """Relative L2 distance of each profile from the reference's (bins where both are finite)."""
    out = {}
    for q, v in a.items():
        r = ref[q]
        if np.ndim(v) == 0:  # a stopped run
            out[q] = math.nan
            continue
        ok = np.isfinite(v) & np.isfinite(r)
        out[q] = float(np.linalg.norm(v[ok] - r[ok]) / np.linalg.norm(r[ok]))
    return out


def timed_rounds(points, runner, repeats: int, log):
    """Each point `repeats` times, round by round; a warm-up run first (numba compiles)."""
    if not points:
        return
    runner(Point(points[0].case, points[0].method, points[0].integrator, points[0].spc,
                 points[0].points, points[0].q))
    for k in range(repeats):
        t0 = time.perf_counter()
        for p in points:
            p.walls.append(runner(p))
        log(f"    round {k + 1}/{repeats}: {len(points)} runs in {time.perf_counter() - t0:.1f} s")


# ------------------------------------------------------------------ the study
@dataclass
class Plan:
    spc: tuple
    points: tuple
    q: tuple
    integrators: tuple
    repeats: int
    shear_spc: tuple
    shear_t: float
    shear_repeats: int
    long_t: float
    ref_spc: float = 4000.0
    order_dcdem: tuple = (150, 4.0)  # the DCDEM configuration whose dt convergence is measured
    phases: tuple = (0.25, 0.5)      # offsets of steps per collision for the generic-dt orders
    parts: tuple = ("impacts", "shear", "long")
    order_range: dict = field(default_factory=lambda: {"velocity_verlet": (20, 500), "semi_implicit_euler": (100, 1000)})


FULL = Plan(spc=(5, 10, 20, 50, 100, 200, 500, 1000), points=(30, 50, 90, 150, 300, 900), q=(2, 4, 8, 16),
            integrators=INTEGRATORS, repeats=5, shear_spc=(6, 10, 15, 30), shear_t=2.0, shear_repeats=2, long_t=20.0)
QUICK = Plan(spc=(5, 20, 100, 500), points=(50, 150), q=(4, 16), integrators=INTEGRATORS, repeats=3,
             shear_spc=(10, 30), shear_t=0.5, shear_repeats=1, long_t=2.0,
             order_range={"velocity_verlet": (20, 500), "semi_implicit_euler": (100, 500)})


def impact_points(case: str, plan: Plan) -> list[Point]:
    pts = [Point(case, "dem", i, s) for i in plan.integrators for s in plan.spc]
    pts += [Point(case, "dcdem", i, s, n, q) for i in plan.integrators for n in plan.points for q in plan.q
            for s in plan.spc]
    return pts


def observed_order(spc, err, lo, hi) -> float:
    """Least-squares slope of log(error) against log(dt ~ 1/spc) for lo <= spc <= hi."""
    spc, err = np.asarray(spc, float), np.abs(np.asarray(err, float))
    ok = (spc >= lo) & (spc <= hi) & (err > 0) & np.isfinite(err)
    if ok.sum() < 2:
        return math.nan
    return float(-np.polyfit(np.log(spc[ok]), np.log(err[ok]), 1)[0])


def pareto(times, errors) -> np.ndarray:
    """Indices of the points no other point beats in both run time and error, by time."""
    t, e = np.asarray(times, float), np.asarray(errors, float)
    order = np.argsort(t, kind="stable")
    front, best = [], math.inf
    for k in order:
        if np.isfinite(e[k]) and e[k] < best:
            front.append(k)
            best = e[k]
    return np.array(front, int)


def study(plan: Plan, log=print) -> dict:
    from ..simulation import contact_time
    res = {"impacts": {}, "references": {}, "orders": [], "shear": {}, "long": {}}

    # ---- impacts
    s = _scene("normal_impact")
    m = s["grains.density"] * math.pi * 0.05 ** 2
    exact_normal = linear_impact(s["contact.k_n"], IMPACT_NORMAL["contact__e_n"], m / 2, s["initial.normal_speed"])
    exact_sliding = rigid_sliding(SLIDING["contact__mu"], SLIDING["contact__e_n"], _scene("oblique_impact")["initial.normal_speed"])
    res["references"]["normal_analytic"] = exact_normal
    res["references"]["sliding_analytic"] = exact_sliding
    for case, exact in (("normal", exact_normal), ("sliding", exact_sliding)):
        if "impacts" not in plan.parts:
            break
        log(f"impact case '{case}'")
        conv = {}
        for integ in plan.integrators:  # each method's converged run (its own reference for orders)
            for method, n, q in (("dem", 0, 0.0), ("dcdem",) + plan.order_dcdem):
                p = Point(case, method, integ, plan.ref_spc, n, q)
                run_impact(case, p)
                conv[(method, integ)] = p.values
        dem_ref = conv[("dem", "velocity_verlet")]
        res["references"][f"{case}_dem_converged"] = dem_ref
        pts = impact_points(case, plan)
        timed_rounds(pts, lambda p: run_impact(case, p), plan.repeats, log)
        for p in pts:  # one reference for both methods: the analytic answer
            p.errors = {k: abs(v / exact[k] - 1.0) for k, v in p.values.items()}
            if p.method == "dem" or (p.points, p.q) == plan.order_dcdem:
                own = conv[(p.method, p.integrator)]
                p.self_errors = {k: abs(v / own[k] - 1.0) for k, v in p.values.items()}
        res["impacts"][case] = pts
        # observed orders: DEM and DCDEM (Np = 150, q = 4) against their own converged runs,
        # on integer steps per collision and on generic dt (worst over the phase offsets)
        for integ in plan.integrators:
            lo, hi = plan.order_range[integ]
            for method in ("dem", "dcdem"):
                n, q = (0, 0.0) if method == "dem" else plan.order_dcdem
                sel = [p for p in pts if p.method == method and p.integrator == integ and (p.points, p.q) == (n, q)]
                shifted = [Point(case, method, integ, p.spc + f, n, q) for p in sel for f in plan.phases]
                for p in shifted:
                    run_impact(case, p)
                    own = conv[(method, integ)]
                    p.self_errors = {k: abs(v / own[k] - 1.0) for k, v in p.values.items()}
                res["phase_points"] = res.get("phase_points", []) + shifted
                spc = [p.spc for p in sel]

                def worst(get):
                    return [max([get(p)] + [get(x) for x in shifted if abs(x.spc - p.spc - 0.5) <= 0.5])
                            for p in sel]
                for qty in list(sel[0].values) + ["energy balance (max)"]:
                    if qty in sel[0].values:
                        get = (lambda k: lambda p: p.self_errors[k])(qty)
                    else:
                        get = lambda p: p.ledger["max_relative_error"]
                    res["orders"].append({"case": case, "method": method, "integrator": integ, "quantity": qty,
                                          "range": (lo, hi), "nominal": NOMINAL_ORDER[integ],
                                          "order": observed_order(spc, [get(p) for p in sel], lo, hi),
                                          "order_generic": observed_order(spc, worst(get), lo, hi)})

    # ---- shear cell
    finest = max(plan.shear_spc)
    for method in ("dem", "dcdem") if "shear" in plan.parts else ():
        log(f"shear cell {method}: reference at {4 * finest:g} steps per collision, t = {plan.shear_t:g} s")
        n, q = (90, 4.0) if method == "dcdem" else (0, 0.0)  # the shear_cell scene's
        ref = Point("shear", method, "velocity_verlet", 4 * finest, n, q)
        ref.walls.append(run_shear(ref, plan.shear_t))
        twin = Point("shear", method, "velocity_verlet", 4 * finest, n, q, note="twin (initial velocities +1e-9 m/s noise)")
        twin.walls.append(run_shear(twin, plan.shear_t, perturb=1e-9))
        floor = profile_error(twin.values, ref.values)
        pts = [Point("shear", method, i, s, n, q) for i in plan.integrators for s in plan.shear_spc]
        timed_rounds(pts, lambda p: run_shear(p, plan.shear_t), plan.shear_repeats, log)
        for p in pts:
            p.errors = profile_error(p.values, ref.values)
        res["shear"][method] = {"points": pts, "reference": ref, "twin": twin, "floor": floor}

    # ---- long ledger runs
    for method in ("dem", "dcdem") if "long" in plan.parts else ():
        from mpi4py import MPI

        from ..simulation import Simulation
        log(f"long shear cell {method}: t = {plan.long_t:g} s, energy ledger")
        sim = Simulation(_scene("shear_cell", scene__method=method, time__t_end=plan.long_t), MPI.COMM_SELF)
        wall = _timed_run(sim)
        res["long"][method] = {"series": sim.ledger.series(), "summary": sim.ledger.summary(), "wall": wall,
                               "dt": sim.dt, "steps": sim.step_count}
    res["contact_time_normal"] = contact_time(s["contact.k_n"], 0.8, m / 2)
    return res


# ------------------------------------------------------------------ report
def machine() -> str:
    return (f"{socket.gethostname()}: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{platform.system()}")


def header(title: str, command: str, load: tuple[float, float] | None = None) -> str:
    """Title, command, machine and how loaded it was (1-minute load average at the start and
    the end of the study's runs): on this 2-core machine a load above ~2 means other
    processes shared the cores, and the timings are pessimistic."""
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    load = load or (os.getloadavg()[0],) * 2
    busy = max(load) > (os.cpu_count() or 1)
    return (f"# {title}\n\n"
            f"Generated by `{command}` on {now}.\n"
            f"Machine: {machine()}; load average (1 min) {load[0]:.2f} at the start of the runs, {load[1]:.2f} at "
            "the end" + (": **other processes shared the cores**, so absolute timings are pessimistic" if busy else "")
            + ". Timings are medians of interleaved repeats, comparable within this report.\n\n")


def _save(fig, path: Path) -> str:
    """Lay out, write and close a figure; its file name, for the report."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


QUANTITY_TEXT = {"restitution": "restitution e", "contact_time": "contact time t_c", "peak_force": "peak normal force",
                 "spin": "spin omega R (rigid limit)", "tangential_change": "tangential velocity change",
                 "velocity_x": "velocity profile", "temperature": "temperature profile",
                 "solid_fraction": "solid-fraction profile"}


def _fmt(x, digits=3):
    return "nan" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def write_report(res: dict, out: Path, plan: Plan, command: str, elapsed: float):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    analytic_errors(res)
    rows = []
    for case, pts in res["impacts"].items():
        for p in pts:
            for qty, err in p.errors.items():
                rows.append({"case": case, "method": p.method, "integrator": p.integrator, "spc": p.spc,
                             "points": p.points, "q": p.q, "dt": p.dt, "steps": p.steps, "quantity": qty,
                             "value": p.values[qty], "error": err, "wall_s": p.wall,
                             "energy_balance_max": p.ledger["max_relative_error"],
                             "energy_balance_final": p.ledger["relative_error"]})
    for method, sh in res["shear"].items():
        for p in sh["points"]:
            for qty, err in p.errors.items():
                rows.append({"case": "shear", "method": method, "integrator": p.integrator, "spc": p.spc,
                             "points": p.points, "q": p.q,
                             "dt": p.dt, "steps": p.steps, "quantity": qty, "value": math.nan, "error": err,
                             "wall_s": p.wall, "energy_balance_max": p.ledger["max_relative_error"],
                             "energy_balance_final": p.ledger["relative_error"]})
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    text = [header("Error against run time (work-precision)", command, res.get("load"))]
    text.append(summary_section(res, plan))
    text.append(f"Study run time {elapsed / 60:.1f} min. Every number below comes from `results.csv` "
                "(one row per run and quantity) written by the same command.\n\n")
    text.append("Sweep: method (DEM, DCDEM), integrator (velocity Verlet VV, semi-implicit Euler SIE), steps per "
                f"collision {', '.join(f'{s:g}' for s in plan.spc)}; DCDEM Np {', '.join(map(str, plan.points))} "
                f"and weight exponent q {', '.join(f'{q:g}' for q in plan.q)} (all combinations). Wall time: median "
                f"of {plan.repeats} interleaved repeats (impacts), {plan.shear_repeats} (shear cell), one rank.\n\n")

    # references
    ex, sl = res["references"]["normal_analytic"], res["references"]["sliding_analytic"]
    dn, ds = res["references"]["normal_dem_converged"], res["references"]["sliding_dem_converged"]
    text.append("## Reference answers\n\n| quantity | analytic | converged DEM (4000 steps/collision, VV) | rel. diff |\n"
                "| --- | --- | --- | --- |\n")
    for ref_ex, ref_dem in ((ex, dn), (sl, ds)):
        for k, v in ref_ex.items():
            text.append(f"| {QUANTITY_TEXT[k]} | {v:.8g} | {ref_dem[k]:.8g} | {abs(ref_dem[k] / v - 1):.1e} |\n")
    text.append("\nEvery error in the work-precision diagrams, the fronts and the recommendation is against the analytic "
                "value, for both methods: one reference, so that the two methods' errors compare (DCDEM's includes its "
                "model error). The sliding case's rigid limit holds for a finite stiffness only up to the difference in "
                f"the last column ({abs(ds['spin'] / sl['spin'] - 1):.1e} in spin at k_n = 8e10 N/m): that is the floor "
                "of the sliding errors. The observed orders alone take each method against its own converged run, to "
                "isolate the time integration.\n\n")

    # orders
    text.append("## Observed convergence orders in dt\n\nSlope of log(error) against log(dt), each method against "
                "its own converged run (DCDEM: Np = 150, q = 4), over the stated range of steps per collision.\n\n"
                "| case | method | integrator | quantity | range (spc) | observed, integer spc | "
                "observed, generic dt | nominal |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n")
    for o in res["orders"]:
        text.append(f"| {o['case']} | {o['method'].upper()} | {SHORT[o['integrator']]} | "
                    f"{QUANTITY_TEXT.get(o['quantity'], o['quantity'])} | {o['range'][0]}-{o['range'][1]} | "
                    f"{_fmt(o['order'], 2)} | {_fmt(o['order_generic'], 2)} | {o['nominal']} |\n")
    text.append("\n'Generic dt' is the worst error over steps per collision + 0, + 0.25, + 0.5 (no phase "
                "alignment of the contact's start and end with the step grid). Where the two columns differ the "
                "second order is a coincidence of dt = t_c / integer: the dashpot makes the force jump by C_n v_n "
                "at first touch and at separation, and an explicit step that straddles such a jump has an O(dt) "
                "impulse error, which cancels between the two jumps only when their phases in the step are equal. "
                "Quantities that do not depend on velocities (e_n = 1, sliding) have no such jump.\n\n")

    # work-precision diagrams
    text.append("## Work-precision diagrams\n\nError against median wall time per run; the line is the Pareto "
                "front over all points (no other point is both faster and more accurate).\n\n")
    quantities = [(case, q) for case, pts in res["impacts"].items() for q in pts[0].errors]
    if res["shear"]:
        quantities += [("shear", q) for q in ("velocity_x", "temperature", "solid_fraction")]
    fronts = {}
    for case, qty in quantities:
        if case == "shear":
            pts = [p for m in res["shear"].values() for p in m["points"]]
        else:
            pts = res["impacts"][case]
        t = np.array([p.wall for p in pts])
        e = np.array([max(p.errors[qty], 1e-16) for p in pts])
        front = pareto(t, e)
        fronts[(case, qty)] = [pts[k] for k in front]
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        for method, marker in (("dem", "o"), ("dcdem", "s")):
            for integ, fill in (("velocity_verlet", "full"), ("semi_implicit_euler", "none")):
                sel = [k for k, p in enumerate(pts) if p.method == method and p.integrator == integ]
                if not sel:
                    continue
                c = [p.points if method == "dcdem" else 0 for p in (pts[k] for k in sel)]
                kw = dict(marker=marker, s=22, label=f"{method.upper()} {SHORT[integ]}")
                if fill == "none":
                    ax.scatter(t[sel], e[sel], facecolors="none", edgecolors=plt.cm.viridis(np.array(c) / 900.0), **kw)
                else:
                    ax.scatter(t[sel], e[sel], c=np.array(c) / 900.0, cmap="viridis", vmin=0, vmax=1, **kw)
        ax.plot(t[front], e[front], "r-", lw=1.2, label="Pareto front")
        picks = {id(r[0]): r[0] for target in TARGETS for method in ("dem", "dcdem")
                 if (r := recommend(pts, qty, method, target, _phase_points(res, case))) is not None}
        if picks:
            ax.scatter([p.wall for p in picks.values()], [max(p.errors[qty], 1e-16) for p in picks.values()],
                       marker="*", s=150, facecolors="none", edgecolors="r", lw=1.2,
                       label="robust choice (recommendation table)")
        if case == "shear":
            for method, ls in (("dem", ":"), ("dcdem", "--")):
                ax.axhline(res["shear"][method]["floor"][qty], color="grey", ls=ls, lw=1,
                           label=f"{method.upper()} statistical floor (twin)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time per run [s] (median)")
        ax.set_ylabel(f"relative error: {QUANTITY_TEXT[qty]}")
        ax.set_title(f"{case}: {QUANTITY_TEXT[qty]} (colour: DCDEM Np, DEM dark)", fontsize=9)
        ax.legend(fontsize=7)
        name = _save(fig, out / f"wp_{case}_{qty}.png")
        text.append(f"![{case} {qty}]({name})\n\n")

    text.append("### Pareto fronts\n\n")
    for (case, qty), front in fronts.items():
        text.append(f"**{case}, {QUANTITY_TEXT[qty]}**\n\n| configuration | dt [s] | wall [s] | error |\n"
                    "| --- | --- | --- | --- |\n")
        for p in front:
            text.append(f"| {p.label} | {p.dt:.3g} | {p.wall:.3g} | {p.errors[qty]:.2e} |\n")
        text.append("\n")

    stopped = [p for pts in res["impacts"].values() for p in pts] + [p for m in res["shear"].values() for p in m["points"]]
    stopped = [p for p in stopped if p.note.startswith("stopped")]
    text.append("### Runs stopped by the guard\n\n" + ("".join(f"- {p.label}: {p.note}\n" for p in stopped) or
                                                      "None: every point ran to its end.\n") + "\n")

    # recommendation from the data: robust configurations only
    text.append(_recommendation_section(res, quantities))
    text.append(_discussion(res, plan))

    # DCDEM model error against Np and q (at the finest swept dt, VV)
    text.append("## DCDEM error against Np and q (VV, finest swept dt)\n\n")
    for case, pts in res["impacts"].items():
        spc = max(plan.spc)
        qtys = list(pts[0].errors)
        text.append(f"**{case}** (error against the analytic answer; spc = {spc:g})\n\n| Np | q | " +
                    " | ".join(QUANTITY_TEXT[q] for q in qtys) + " |\n|" + " --- |" * (len(qtys) + 2) + "\n")
        for p in pts:
            if p.method == "dcdem" and p.spc == spc and p.integrator == "velocity_verlet":
                text.append(f"| {p.points} | {p.q:g} | " + " | ".join(f"{p.errors[q]:.2e}" for q in qtys) + " |\n")
        text.append("\n")

    # energy ledger
    text.append(_ledger_section(res, plan, out, plt))
    (out / "README.md").write_text("".join(text))
    with open(out / "summary.json", "w") as f:
        json.dump({"command": command, "orders": res["orders"], "references": res["references"],
                   "shear_floor": {m: v["floor"] for m, v in res["shear"].items()},
                   "long": {m: v["summary"] | {"wall": v["wall"], "dt": v["dt"], "steps": v["steps"]}
                            for m, v in res["long"].items()}}, f, indent=1, default=float)


TARGETS = (1e-2, 1e-3, 1e-4)


def analytic_errors(res: dict):
    """Every impact point's error against the analytic answer (the one reference for both
    methods), from its measured values: the report's errors do not depend on what the run
    that made the numbers took as reference."""
    refs = {"normal": res["references"]["normal_analytic"], "sliding": res["references"]["sliding_analytic"]}
    for case, pts in res["impacts"].items():
        for p in pts:
            p.errors = {k: abs(v / refs[case][k] - 1.0) for k, v in p.values.items()}


def neighbours(p, pts, phase_points=()) -> list | None:
    """The sweep's configurations next to p: the same method, integrator (and Np) at the
    neighbouring steps per collision on both sides, the neighbouring weight exponents q at the
    same steps per collision (DCDEM), and p's own runs at generic dt (steps per collision
    + 0.25, + 0.5) where the sweep has them. None when p is at an end of the steps-per-collision
    sweep: its error cannot be bracketed there, so it is never recommended."""
    same = [x for x in pts if (x.method, x.integrator, x.points) == (p.method, p.integrator, p.points)]
    spcs = sorted({x.spc for x in same})
    k = spcs.index(p.spc)
    if k == 0 or k == len(spcs) - 1:
        return None
    near = [x for x in same if x.q == p.q and x.spc in (spcs[k - 1], spcs[k + 1])]
    qs = sorted({x.q for x in same})
    j = qs.index(p.q)
    near += [x for x in same if x.spc == p.spc and x.q in qs[max(j - 1, 0):j + 2] and x.q != p.q]
    near += [x for x in phase_points if (x.method, x.integrator, x.points, x.q) == (p.method, p.integrator, p.points, p.q)
             and 0 < x.spc - p.spc < 1]
    return near


def robust_error(p, pts, qty, phase_points=()) -> float:
    """The worst error of p and its neighbours (neighbours), nan at the ends of the sweep."""
    near = neighbours(p, pts, phase_points)
    if near is None:
        return math.nan
    errs = [p.errors[qty]] + [x.errors.get(qty, math.nan) if x.errors else math.nan for x in near]
    return max(errs) if all(np.isfinite(errs)) else math.nan


def recommend(pts, qty, method, target, phase_points=()):
    """The cheapest configuration of `method` whose error stays below target over its
    neighbourhood (robust_error): (point, worst error nearby) or None."""
    ok = []
    for p in pts:
        if p.method != method or not np.isfinite(p.wall):
            continue
        worst = robust_error(p, pts, qty, phase_points)
        if worst <= target:
            ok.append((p.wall, p, worst))
    if not ok:
        return None
    _, p, worst = min(ok, key=lambda x: x[0])
    return p, worst


def _points_of(res, case):
    return [p for m in res["shear"].values() for p in m["points"]] if case == "shear" else res["impacts"][case]


def _phase_points(res, case):
    """The generic-dt runs (steps per collision + 0.25, + 0.5) of one case, with their errors
    against the analytic answer."""
    out = [x for x in res.get("phase_points", []) if x.case == case]
    ref = res["references"].get(f"{case}_analytic")
    for x in out:
        if ref is not None and x.values:
            x.errors = {k: abs(v / ref[k] - 1.0) for k, v in x.values.items()}
    return out


def _recommendation_section(res, quantities) -> str:
    text = ["## Recommendation (robust configurations only)\n\n"
            "For each target, the cheapest configuration (median wall time of one run on this machine) whose error "
            "stays below the target **over its neighbourhood** of settings: at its own steps per collision and at the "
            "neighbouring ones on both sides, at the neighbouring weight exponents q (DCDEM), and at generic dt "
            "(+0.25, +0.5 steps per collision) where the sweep has those runs. A configuration at the end of the "
            "steps-per-collision sweep cannot be bracketed and is not recommended. This rules out accidental zero "
            "crossings of the error (e.g. semi-implicit Euler at 5 steps per collision looking better than velocity "
            "Verlet at 50). Impacts: both methods against the analytic answer; shear cell: each method against its "
            "own run at a 4x smaller dt than the finest point (the flow has no analytic answer, and DEM's and DCDEM's "
            "flows differ by the model: this measures what dt does). In brackets: the run time and the worst error "
            "over the neighbourhood.\n\n"
            "| case | quantity | target | DEM | DCDEM |\n| --- | --- | --- | --- | --- |\n"]
    for case, qty in quantities:
        pts = _points_of(res, case)
        phase = _phase_points(res, case)
        for target in TARGETS:
            cells = []
            for method in ("dem", "dcdem"):
                r = recommend(pts, qty, method, target, phase)
                cells.append("not reached" if r is None else
                             f"{r[0].label.split(' ', 2)[2]} ({r[0].wall * 1e3:.3g} ms; {r[1]:.1e})")
            text.append(f"| {case} | {QUANTITY_TEXT[qty]} | {target:g} | {cells[0]} | {cells[1]} |\n")
    text.append("\n")
    return "".join(text)


def _find(res, case, method, integ, spc, n=0, q=0.0):
    for p in _points_of(res, case):
        if (p.method, p.integrator, p.spc) == (method, integ, spc) and (method == "dem" or (p.points, p.q) == (n, q)):
            return p
    return None


def summary_section(res: dict, plan: Plan) -> str:
    """What to take away and what to do, computed from the measured numbers."""
    lines = ["## Summary: what to take away\n\n"]
    vv = "velocity_verlet"
    if res["impacts"]:
        n, q = plan.order_dcdem
        fine = max(plan.spc)
        d200 = _find(res, "normal", "dem", vv, 200) or _find(res, "normal", "dem", vv, fine)
        lines.append(
            f"- **DEM impacts are accurate at the scenes' {d200.spc:g} steps per collision**: restitution, contact time "
            f"and peak force within {max(d200.errors.values()):.1e} of the analytic answer (velocity Verlet). "
            + _cheapest_sentence(res, "normal", "restitution", "dem") + "\n")
        a, b = _find(res, "normal", "dcdem", vv, 20, n, q), _find(res, "normal", "dcdem", vv, fine, n, q)
        if a and b:
            lines.append(
                f"- **DCDEM's impact error is the model's, not dt's**: at Np = {n}, q = {q:g} the peak normal force is "
                f"{a.errors['peak_force']:.1%} off the analytic answer at 20 steps per collision and "
                f"{b.errors['peak_force']:.1%} at {fine:g}, the contact time {a.errors['contact_time']:.1%} and "
                f"{b.errors['contact_time']:.1%}. A smaller dt does not help; Np and q decide it: "
                + _np_q_range(res, "normal", "peak_force", fine) + " (table 'DCDEM error against Np and q').\n")
        s = _find(res, "sliding", "dcdem", vv, fine, n, q)
        if s:
            lines.append(f"- In a fully sliding DCDEM impact the spin is {s.errors['spin']:.1%} off but the tangential "
                         f"velocity change {s.errors['tangential_change']:.0%} (Np = {n}, q = {q:g}): the point normals "
                         "tilt away from the line of centres (docs/model.md, known limits).\n")
    for method, sh in res["shear"].items():
        pts = sorted((p for p in sh["points"] if p.integrator == vv), key=lambda p: p.spc)
        at15 = next((p for p in pts if p.spc == 15), None)
        at30 = next((p for p in pts if p.spc == 30), None)
        if at15 is None:
            continue
        ref_spc = sh["reference"].spc
        cost = f", for {at30.wall / at15.wall:.1f}x the run time" if at30 and np.isfinite(at30.wall) else ""
        lines.append(
            f"- **Shear cell, {method.upper()}: at the default 15 steps per collision the temperature profile is about "
            f"{at15.errors['temperature']:.0%} off** a run at {ref_spc:g} steps per collision (the velocity profile "
            f"{at15.errors['velocity_x']:.2%}, the solid fraction {at15.errors['solid_fraction']:.1%}; the statistical "
            f"floor of the comparison is {sh['floor']['temperature']:.1%} in temperature)"
            + (f"; 30 steps per collision give {at30.errors['temperature']:.0%}{cost}" if at30 else "")
            + ". For temperatures to a few percent, raise `time.steps_per_collision`.\n")
    sh = res["shear"].get("dem")
    if sh:
        v15 = next((p for p in sh["points"] if p.spc == 15 and p.integrator == vv), None)
        s15 = next((p for p in sh["points"] if p.spc == 15 and p.integrator == "semi_implicit_euler"), None)
        if v15 and s15 and s15.errors["temperature"] < v15.errors["temperature"]:
            lines.append(f"- In the DEM shear cell semi-implicit Euler's temperature profile at 15 steps per collision "
                         f"is closer to the fine-dt velocity-Verlet reference ({s15.errors['temperature']:.1%}) than "
                         f"velocity Verlet's own ({v15.errors['temperature']:.1%}): at this dt the two integrators' "
                         "errors in the flow differ; neither is converged.\n")
    dem100 = _find(res, "normal", "dem", vv, 100) if res["impacts"] else None
    sie100 = _find(res, "normal", "dem", "semi_implicit_euler", 100) if res["impacts"] else None
    if dem100 and sie100:
        lines.append(f"- **Keep velocity Verlet** (the default): at 100 steps per collision its restitution error is "
                     f"{dem100.errors['restitution']:.1e} against semi-implicit Euler's {sie100.errors['restitution']:.1e}, "
                     f"at the same cost per step ({dem100.wall / dem100.steps * 1e6:.0f} and "
                     f"{sie100.wall / sie100.steps * 1e6:.0f} us here).\n")
    if res["long"]:
        parts = []
        for method, lg in res["long"].items():
            sm = lg["summary"]
            diss = sm["dashpot_dissipation"] + sm["friction_dissipation"]
            parts.append(f"{method.upper()} {abs(sm['balance_error']) / diss:.1%}")
        dc = _find(res, "normal", "dcdem", vv, max(plan.spc), *plan.order_dcdem) if res["impacts"] else None
        lines.append(f"- **Energy books**: after {plan.long_t:g} s of shear cell the balance error is "
                     f"{' and '.join(parts)} of the energy dissipated. DEM's error is the integration error and falls "
                     "with dt; DCDEM's force is not the gradient of an energy, so its balance error during a contact does "
                     "not"
                     + (f" ({dc.ledger['max_relative_error']:.1%} in the normal impact at {dc.spc:g} steps per collision)"
                        if dc else "") + ": do not read it as an integration error.\n")
    lines.append("\nWhat to do: the table 'Recommendation' below gives, per target error, the cheapest configuration "
                 "that stays below it over neighbouring settings. Developer detail (references, orders, fronts, the "
                 "ledger) follows it.\n\n")
    return "".join(lines)


def _np_q_range(res, case, qty, spc) -> str:
    """The best and worst DCDEM (Np, q) of the sweep for one quantity at one dt (VV)."""
    pts = [p for p in res["impacts"][case] if p.method == "dcdem" and p.integrator == "velocity_verlet"
           and p.spc == spc and np.isfinite(p.errors.get(qty, math.nan))]
    if not pts:
        return ""
    lo, hi = min(pts, key=lambda p: p.errors[qty]), max(pts, key=lambda p: p.errors[qty])
    return (f"over the sweep the {QUANTITY_TEXT[qty]} error runs from {lo.errors[qty]:.1e} (Np = {lo.points}, "
            f"q = {lo.q:g}) to {hi.errors[qty]:.1e} (Np = {hi.points}, q = {hi.q:g}), not monotonic in either")


def _cheapest_sentence(res, case, qty, method) -> str:
    pts = _points_of(res, case)
    phase = _phase_points(res, case)
    out = []
    for target in (1e-3, 1e-4):
        r = recommend(pts, qty, method, target, phase)
        if r:
            out.append(f"{r[0].label.split(' ', 2)[2]} for {target:g}")
    return (f"The cheapest configurations that keep the {QUANTITY_TEXT[qty]} error below a target at the neighbouring "
            f"steps per collision and at generic dt: {', '.join(out)}." if out else "")


def _discussion(res: dict, plan: Plan) -> str:
    """Short reading of the numbers; every figure quoted is taken from the results."""
    lines = ["### Reading\n\n"]
    if res["impacts"]:
        n, q = plan.order_dcdem

        def find(case, method, integ, spc):
            for p in res["impacts"][case]:
                if (p.method, p.integrator, p.spc) == (method, integ, spc) and (method == "dem" or (p.points, p.q) == (n, q)):
                    return p
            return None

        mid = 100 if 100 in plan.spc else plan.spc[len(plan.spc) // 2]
        fine, coarse = max(plan.spc), 20 if 20 in plan.spc else min(plan.spc)
        vv, sie = find("normal", "dem", "velocity_verlet", fine), find("normal", "dem", "semi_implicit_euler", fine)
        per_step = [p.wall / p.steps for p in (vv, sie)]
        lines.append(f"- DEM normal impact, restitution error at {mid} steps per collision: VV "
                     f"{_fmt(find('normal', 'dem', 'velocity_verlet', mid).errors['restitution'])}, SIE "
                     f"{_fmt(find('normal', 'dem', 'semi_implicit_euler', mid).errors['restitution'])}; a step costs "
                     f"{per_step[0] * 1e6:.0f} us (VV) and {per_step[1] * 1e6:.0f} us (SIE) here, so VV is the cheaper "
                     "way to any accuracy. On a generic dt (not t_c / integer) VV's restitution error is first order "
                     "too (orders table).\n")
        for case, qty in (("normal", "contact_time"), ("normal", "peak_force"), ("sliding", "tangential_change")):
            a, b = find(case, "dcdem", "velocity_verlet", coarse), find(case, "dcdem", "velocity_verlet", fine)
            lines.append(f"- DCDEM (Np = {n}, q = {q:g}) against the analytic answer, {case} {QUANTITY_TEXT[qty]}: "
                         f"{_fmt(a.errors[qty])} at {coarse} and {_fmt(b.errors[qty])} at {fine} steps per collision: "
                         "the model's error, not dt's.\n")
        b = find("sliding", "dcdem", "velocity_verlet", fine)
        lines.append(f"- In the sliding impact DCDEM's spin is off by {_fmt(b.errors['spin'])} but its translational "
                     f"tangential velocity change by {_fmt(b.errors['tangential_change'])}: the moment is Mo = R_A F_t "
                     "(paper eq. 7), while the force's direction is the weighted mean of point chord normals, which "
                     "tilt by up to pi/Np from the line of centres, so part of the normal force acts across it.\n")
    for method in res["shear"]:
        sh = res["shear"][method]
        vv = sorted((p for p in sh["points"] if p.integrator == "velocity_verlet"), key=lambda p: p.spc)
        if not vv:
            continue
        for qty in ("temperature", "velocity_x"):
            errs = [p.errors[qty] for p in vv]
            floor = sh["floor"][qty]
            ordr = observed_order([p.spc for p in vv], errs, min(p.spc for p in vv), max(p.spc for p in vv))
            at = ", ".join(f"{e:.2g} at {p.spc:g}" for p, e in zip(vv, errs))
            verdict = (f"{min(errs) / floor:.0f}x above the statistical floor {floor:.2g} of the twin: the profile "
                       "depends on dt" if min(errs) > 3 * floor else f"at the statistical floor {floor:.2g}")
            lines.append(f"- Shear cell {method.upper()}, VV, {QUANTITY_TEXT[qty]} error against the {4 * max(plan.shear_spc):g} "
                         f"steps-per-collision reference: {at} steps per collision (observed order {_fmt(ordr, 2)}); "
                         f"{verdict}.\n")
    return "".join(lines) + "\n"


def _ledger_section(res: dict, plan: Plan, out: Path, plt) -> str:
    text = ["## Energy ledger\n\nEvery run keeps the ledger (`pdcdem/recorders/energy.py`): kinetic + spring energy, "
            "wall work, dashpot and friction dissipation; its balance error is printed in the progress line and stored "
            "in the output (`/observables/energy`). DEM's balance error is the time-integration error and goes to zero "
            "with dt; DCDEM's pair force is not the gradient of the spring energy the ledger defines for it (the "
            "alpha-weighted mean of point-pair spring energies), so its balance error has a part that does not.\n\n"]
    # balance error against dt (impacts)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for case, pts in res["impacts"].items():
        for method, n, q, style in (("dem", 0, 0.0, "o-"), ("dcdem", 150, 4.0, "s--"), ("dcdem", 50, 4.0, "^:")):
            sel = [p for p in pts if p.method == method and p.integrator == "velocity_verlet" and
                   (method == "dem" or (p.points, p.q) == (n, q))]
            if sel:
                lab = f"{case} {method.upper()}" + (f" Np={n}" if method == "dcdem" else "")
                ax.loglog([p.spc for p in sel], [max(p.ledger["max_relative_error"], 1e-16) for p in sel], style, label=lab)
    ax.set_xlabel("steps per collision")
    ax.set_ylabel("max |energy balance error| / E scale")
    ax.set_title("Energy ledger balance during impacts (VV)", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, out / "ledger_vs_dt.png")
    text.append("![ledger vs dt](ledger_vs_dt.png)\n\n| case | method | spc | max balance error | final |\n"
                "| --- | --- | --- | --- | --- |\n")
    for case, pts in res["impacts"].items():
        for p in pts:
            if p.integrator == "velocity_verlet" and (p.method == "dem" or (p.points, p.q) == (150, 4.0)):
                text.append(f"| {case} | {p.method.upper()} | {p.spc:g} | {p.ledger['max_relative_error']:.2e} | "
                            f"{p.ledger['relative_error']:.2e} |\n")
    for method, sh in res["shear"].items():
        for p in sh["points"]:
            text.append(f"| shear {plan.shear_t:g} s | {method.upper()} {SHORT[p.integrator]} | {p.spc:g} | "
                        f"{p.ledger['max_relative_error']:.2e} | {p.ledger['relative_error']:.2e} |\n")
    text.append("\n")
    # long runs
    if not res["long"]:
        return "".join(text)
    fig, axes = plt.subplots(2, 1, figsize=(7, 6.4), sharex=True)
    for method, style in (("dem", "-"), ("dcdem", "--")):
        if method not in res["long"]:
            continue
        lg = res["long"][method]
        sr = lg["series"]
        t = sr["time"]
        axes[0].plot(t, sr["kinetic"] + sr["spring"], style, label=f"{method.upper()} kinetic + spring")
        axes[0].plot(t, sr["wall_work"], style, label=f"{method.upper()} wall work")
        axes[0].plot(t, sr["dashpot"] + sr["friction"], style, label=f"{method.upper()} dissipated")
        axes[1].plot(t, sr["relative_error"], style, label=f"{method.upper()} (wall time {lg['wall']:.0f} s)")
    axes[0].set_ylabel("energy [J]")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel("balance error / (E0 + wall input)")
    axes[1].set_xlabel("simulated time [s]")
    axes[1].legend(fontsize=7)
    axes[0].set_title(f"Shear cell, {plan.long_t:g} s, 15 steps per collision, VV", fontsize=9)
    _save(fig, out / "ledger_shear_long.png")
    text.append("![ledger long](ledger_shear_long.png)\n\n| method | simulated | wall [s] | wall work [J] | dashpot [J] | "
                "friction [J] | friction gain [J] | final balance error | max |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n")
    for method, lg in res["long"].items():
        sm = lg["summary"]
        text.append(f"| {method.upper()} | {plan.long_t:g} s | {lg['wall']:.1f} | {sm['wall_work']:.4g} | "
                    f"{sm['dashpot_dissipation']:.4g} | {sm['friction_dissipation']:.4g} | {sm['friction_gain']:.3g} | "
                    f"{sm['relative_error']:.2e} | {sm['max_relative_error']:.2e} |\n")
    for method, lg in res["long"].items():
        sm = lg["summary"]
        diss = sm["dashpot_dissipation"] + sm["friction_dissipation"]
        text.append(f"\n{method.upper()}: after {plan.long_t:g} s the books are off by {sm['balance_error']:+.3g} J, "
                    f"{abs(sm['balance_error']) / diss:.1%} of the {diss:.3g} J dissipated"
                    + (" (a positive error: the run holds more energy than the books, i.e. the integration adds "
                       "energy)" if sm["balance_error"] > 0 else "") + ".")
    text.append(" For DEM this is the time-integration error of the paper's 15 steps per collision; it is second "
                "order in dt (tests/test_energy.py: the 1 s shear cell's error falls 4x from 15 to 30 steps per "
                "collision).\n")
    text.append("\n`friction gain` is energy that the slip reset (xi = +-mu|F_n|/k_t) put *into* tangential "
                "springs when the tangential dashpot pushed the trial force over the Coulomb cap while the spring was "
                "less loaded than the cap: energy from nowhere, kept in the books (as negative friction work) and shown "
                "here rather than hidden.\n")
    return "".join(text)


# ------------------------------------------------------------------ CLI
def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_true", help="a subset that finishes in a few minutes")
    p.add_argument("-o", "--out", type=Path, default=None, help="report folder (default docs/accuracy)")
    p.add_argument("--repeats", type=int, default=None, help="timing repeats per point (default 5; quick 3)")
    p.add_argument("--from-raw", action="store_true", help="rewrite the report from the last run's numbers (out/accuracy/raw.pkl)")


def main(args) -> int:
    from mpi4py import MPI
    if MPI.COMM_WORLD.Get_size() > 1:
        print("pdcdem study accuracy: run it on one rank (it times single-rank runs)", file=sys.stderr)
        return 2
    plan = QUICK if args.quick else FULL
    if args.repeats:
        plan = Plan(**{**plan.__dict__, "repeats": args.repeats})
    out = args.out or ROOT / "docs" / "accuracy"
    command = "python -m pdcdem study accuracy" + (" --quick" if args.quick else "")
    # every run's numbers, to rewrite the report without running again (run files stay out of docs/)
    raw = ROOT / "out" / "accuracy" / ("raw-quick.pkl" if args.quick else "raw.pkl")
    if args.from_raw:
        with open(raw, "rb") as f:
            res, elapsed = pickle.load(f)
    else:
        t0 = time.perf_counter()
        load_start = os.getloadavg()[0]
        res = study(plan, log=lambda s: print(s, flush=True))
        res["load"] = (load_start, os.getloadavg()[0])
        elapsed = time.perf_counter() - t0
        raw.parent.mkdir(parents=True, exist_ok=True)
        with open(raw, "wb") as f:
            pickle.dump((res, elapsed), f)
    write_report(res, out, plan, command, elapsed)
    print(f"report: {out / 'README.md'}")
    return 0
