"""mu(I), phi(I) and Z(I) of dense 2D flows, DEM against DCDEM, against published 2D results.

    python -m pdcdem study rheology [--quick] [-o DIR] [--runs DIR] [--reuse | --resume]

The study as data: a plan (PLANS) of cases, each one `pdcdem run` of a set-up at a target
inertial number I, a method, a contact friction and a stiffness number kappa = k_n / P; the
driver runs them two at a time (one rank each), highest I first, and after every run
analyses what has finished (rheology_analysis) and rewrites the report (rheology_report), so
a study cut short leaves the report of the runs it finished, saying which.

Set-ups (SETUPS): plane shear at controlled pressure between rough walls (the built-in
dense_plane_shear scene) and, once the code has it, Lees-Edwards at controlled pressure
(a set-up is a function from a case to the run's scene overrides and a flag saying whether
the code supports it).

Grains: disks with radii uniform in [0.8, 1.2] <R> (the scene's; +-20% as the published 2D
studies, which use it because monodisperse disks crystallise under shear), <R> = 1 cm,
areal density 1000 kg/m^2; the paper's k_n = 0.5 MN/m and e_n = 0.8 in every case, so the
stiffness number is set by the pressure: P = k_n / kappa.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..analysis.rheology import shear_rate_for
from .runner import Run, StudyError

K_N = 5e5          # N/m, the paper's
RHO = 1000.0       # kg/m^2, the scene's areal density
R_MIN, R_MAX = 0.008, 0.012
MEAN_R = 0.5 * (R_MIN + R_MAX)
MEAN_AREA = math.pi * (MEAN_R ** 2 + (R_MAX - R_MIN) ** 2 / 12.0)  # <pi R^2>, R uniform
CANDIDATE = "ds_plus_overlap"  # DCDEM's partner search keeps deep contacts (docs/model.md §12)
# The overlap guard of the soft series (kappa < 1e3). At kappa = 1e2 the mean overlap is d/100,
# but the top wall's landing and the strong force chains press single contacts past the default
# 0.2 R (measured, DEM at I = 0.3: 0.305 R at t = 0.17 s; at I = 0.026: 0.2 R at 2.5 s, in the
# steady flow), so with the default every run of the series stopped and it showed nothing. The
# series is there to show where the rigid limit fails, so it runs with the guard at 0.5 R.
SOFT_GUARD = 0.5
SEED = 3


@dataclass(frozen=True)
class Case:
    """One run: a set-up at a target inertial number."""
    setup: str          # plane_shear | lees_edwards
    method: str         # dem | dcdem
    points: int         # DCDEM's Np (0 for DEM)
    mu: float           # contact friction
    kappa: float        # k_n / P
    inertial: float     # target I

    @property
    def label(self) -> str:
        m = "dem" if self.method == "dem" else f"dcdem{self.points}"
        return f"{self.setup}_{m}_mu{self.mu:g}_k{self.kappa:.0e}_I{self.inertial:.3g}".replace("+0", "")

    @property
    def pressure(self) -> float:
        return K_N / self.kappa

    @property
    def group(self) -> str:
        """The series the case belongs to (one curve of mu(I))."""
        m = "DEM" if self.method == "dem" else f"DCDEM Np={self.points}"
        return f"{self.setup.replace('_', ' ')}, {m}, mu_p={self.mu:g}, kappa={self.kappa:.0e}"


@dataclass(frozen=True)
class Plan:
    """Cell and run lengths (in strain units gamma_dot t) and the cases."""
    name: str
    grains: int
    length_x: float     # m
    strain: float       # total shear strain of a run at small I (run_strain: more at large I)
    window: float       # strain per averaging window (the stress recorder's)
    sample: float       # strain between samples
    start_step: float   # strain between candidate steady starts
    min_window: float   # the shortest steady window considered, strain
    cases: tuple
    note: str = ""

    def check(self):
        for name, v in (("window", self.window), ("start step", self.start_step), ("minimum window", self.min_window),
                        ("strain", self.strain)):
            k = v / self.sample
            if abs(k - round(k)) > 1e-9 or round(k) < 1:
                raise StudyError(f"the {name} {v:g} is not a whole number of samples ({self.sample:g} strain)")
        from .rheology_criteria import STEADY_BLOCKS
        if self.min_window / self.window < STEADY_BLOCKS - 1e-9:
            raise StudyError(f"the minimum steady window ({self.min_window:g}) must hold at least {STEADY_BLOCKS} averaging "
                             f"windows ({self.window:g} each): the steady test makes {STEADY_BLOCKS} block averages")
        if self.min_window > self.strain:
            raise StudyError(f"the minimum steady window {self.min_window:g} exceeds the run's strain {self.strain:g}")

    def run_strain(self, inertial: float) -> float:
        """The strain of a run at I: `strain`, plus STRAIN_PER_I I rounded to whole start steps.
        At large I the bed dilates from the settling's compaction for several strain units
        (measured: at I = 0.3 the bulk pressure still recovers from the pressed start 2 strain
        units in), and those runs cost least (steps ~ 1 / I per strain)."""
        extra = STRAIN_PER_I * inertial
        return self.strain + self.start_step * math.floor(extra / self.start_step + 1e-9)

    @property
    def line(self) -> str:
        return (f"{len(self.cases)} runs of {self.grains} grains in a cell {self.length_x:g} m long, each to a shear strain "
                f"of {self.strain:g} + {STRAIN_PER_I:g} I (averaging windows of {self.window:g}, steady starts tested every "
                f"{self.start_step:g}, steady windows of at least {self.min_window:g}). {self.note}")


STRAIN_PER_I = 40.0  # extra strain per unit I (18 in all at I = 0.3)
I_FULL = tuple(float(f"{v:.3g}") for v in np.geomspace(1e-3, 0.3, 8))  # 0.001 ... 0.3


def _full_cases() -> tuple:
    c = []
    for mu in (0.4, 0.5):  # the usual published friction and the paper's
        c += [Case("plane_shear", "dem", 0, mu, 1e3, i) for i in I_FULL]
    high = tuple(i for i in I_FULL if i >= 0.05)  # the cheap end: runs ~ 1/I long
    c += [Case("plane_shear", "dem", 0, 0.4, 1e4, i) for i in high]              # rigid limit check
    c += [Case("plane_shear", "dem", 0, 0.4, 1e2, i) for i in high + (I_FULL[4],)]   # softer: where it fails
    for n in (30, 90):
        c += [Case("plane_shear", "dcdem", n, 0.4, 1e3, i) for i in high + (I_FULL[4],)]  # 4 points: a fit
        c += [Case("plane_shear", "dcdem", n, 0.4, 1e2, i) for i in high + (I_FULL[4],)]
    # without walls (the code's Lees-Edwards barostat): do the walls set the answer?
    c += [Case("lees_edwards", "dem", 0, 0.4, 1e3, i) for i in high + I_FULL[3:5]]
    return tuple(c)


PLANS = {
    "quick": Plan("quick", 150, 0.3, 3.0, 0.1, 0.02, 0.2, 1.0,
                  (Case("plane_shear", "dem", 0, 0.4, 1e3, 0.3), Case("plane_shear", "dem", 0, 0.4, 1e3, 0.1),
                   Case("plane_shear", "dcdem", 30, 0.4, 1e3, 0.3), Case("lees_edwards", "dem", 0, 0.4, 1e3, 0.3)),
                  "A check of the pipeline on a small cell and short runs: not a measurement."),
    "full": Plan("full", 500, 0.5, 6.0, 0.125, 0.0625, 0.5, 2.0, _full_cases(),
                 "Costs scale as sqrt(kappa) / I per strain: the lowest I dominate."),
}


# --------------------------------------------------------------------------- set-ups
def bed_height(plan: Plan, phi: float) -> float:
    """The height of `plan.grains` disks at solid fraction phi in the cell [m]."""
    return plan.grains * MEAN_AREA / (phi * plan.length_x)


WALL_MASS = RHO * MEAN_AREA / (2 * MEAN_R)  # kg/m: the scene's default top wall, one layer of grains
SETTLE = 5.0


START_FRACTION = 0.50  # the random start: near the random sequential addition's limit (~0.55)


def settle_time(plan: Plan, case: Case) -> float:
    """Time allowed for the top wall to press the start into a bed before the plan's strain is
    counted: SETTLE times the free-fall time sqrt(2 m_w dh / P) over the expected drop dh
    (measured from a start at 0.45: the 150-grain cell is pressed after ~0.45 s at P = 500 N/m,
    4.5 times that free fall). The steady test, not this time, decides where the averaging
    starts."""
    drop = bed_height(plan, START_FRACTION) - bed_height(plan, 0.80)
    return SETTLE * math.sqrt(2.0 * WALL_MASS * drop / case.pressure)


def plane_shear(plan: Plan, case: Case) -> dict:
    """dense_plane_shear with the walls at +-V/2, V = gamma_dot H for the target I, H the
    expected distance of the wall lines (the bed at phi ~ 0.80 - 0.3 I, a guess: the study
    reports the I each run measures, and fits against that). The start is a random pack at
    START_FRACTION with the linear shear profile between the walls' speeds: from rest, the
    wall grains struck the loose pack at the walls' speed while the top wall pressed it, and
    pushed DCDEM (Np = 90, I = 0.133) past the overlap guard (0.2 R at t = 0.67 s) where DEM
    went through. (A compressed start, initial.kind = 'compressed_pack', does not place grains
    clear of rough walls' grains.)"""
    rate = shear_rate_for(case.inertial, 2 * MEAN_R, RHO, case.pressure)
    height = bed_height(plan, 0.80 - 0.3 * case.inertial) + MEAN_R  # + the wall grains' protrusion
    v = rate * height
    ly = bed_height(plan, START_FRACTION)
    t_end = settle_time(plan, case) + plan.run_strain(case.inertial) / rate
    o = {"scene.method": case.method, "scene.seed": SEED, "grains.count": plan.grains, "domain.length_x": plan.length_x,
         "domain.length_y": round(ly, 6), "domain.wall_pressure": case.pressure, "contact.k_n": K_N,
         "initial.velocity": "linear_shear",
         "contact.mu": case.mu, "domain.wall_velocity_bottom": -0.5 * v, "domain.wall_velocity_top": 0.5 * v,
         "time.t_end": t_end, "output.stress": True, "output.profiles": True,
         "output.profile_bins": int(round(ly / (2 * MEAN_R))), "output.profile_every": plan.sample / rate,
         "output.profile_window": plan.window / rate, "output.snapshot_every": t_end / 2, "output.progress": False}
    if case.method == "dcdem":
        o |= {"dcdem.points": case.points, "dcdem.candidate_radius": CANDIDATE}
    if case.kappa < 1e3:
        o["guards.max_overlap_fraction"] = SOFT_GUARD
    return o


def lees_edwards(plan: Plan, case: Case) -> dict:
    """dense_lees_edwards at the rate for the target I, the cell height following P_yy = P
    (domain.barostat_pressure), the same grains and cell length as the plane shear, the
    frictionless compressed start at 0.80 (the scene's protocol) with the linear profile."""
    rate = shear_rate_for(case.inertial, 2 * MEAN_R, RHO, case.pressure)
    ly = bed_height(plan, 0.80)
    t_end = settle_time(plan, case) + plan.run_strain(case.inertial) / rate
    o = {"scene.method": case.method, "scene.seed": SEED, "grains.count": plan.grains, "domain.length_x": plan.length_x,
         "domain.length_y": round(ly, 6), "domain.shear_rate": rate, "domain.barostat_pressure": case.pressure,
         "contact.k_n": K_N, "contact.mu": case.mu, "initial.target_fraction": 0.80, "time.t_end": t_end,
         "output.stress": True, "output.profiles": True, "output.profile_bins": int(round(ly / (2 * MEAN_R))),
         "output.profile_every": plan.sample / rate, "output.profile_window": plan.window / rate,
         "output.snapshot_every": t_end / 2, "output.progress": False}
    if case.method == "dcdem":
        o |= {"dcdem.points": case.points, "dcdem.candidate_radius": CANDIDATE}
    if case.kappa < 1e3:
        o["guards.max_overlap_fraction"] = SOFT_GUARD
    return o


def lees_edwards_supported() -> bool:
    """Whether the code the runs import has the Lees-Edwards barostat (the scene key
    domain.barostat_pressure). Read from the source, not the loaded module: a study that runs
    for an hour asks again at each Lees-Edwards run, so a barostat merged meanwhile is used."""
    from .runner import ROOT
    try:
        return '"barostat_pressure"' in (ROOT / "pdcdem" / "scene.py").read_text()
    except OSError:
        return False


SETUPS = {"plane_shear": ("dense_plane_shear", plane_shear, lambda: True),
          "lees_edwards": ("dense_lees_edwards", lees_edwards, lees_edwards_supported)}


def run_of(plan: Plan, case: Case) -> Run:
    scene, make, supported = SETUPS[case.setup]
    if make is None or not supported():
        raise StudyError(f"set-up {case.setup} is not available in this code")
    return Run(case.label, scene, make(plan, case))


# CPU seconds per step of a 500-grain dense plane shear, one rank (user time on the loaded
# 2-core machine, 2026-12-18: 59,625 DEM steps at I = 0.0115 in 14.5 s with 240 stress samples,
# 11,052 DCDEM Np = 90 steps at I = 0.133 in 20.6 s with 130; start-up included), and per stress
# sample (~18 ms: the contact log gathered and binned; 100 samples of a 500-grain DEM run cost
# 1.8 s); Np = 30 taken as half of Np = 90's; a Lees-Edwards run as a DEM run
STEP_CPU = {"dem": 0.2e-3, "dcdem30": 0.8e-3, "dcdem90": 1.6e-3}
SAMPLE_CPU = 0.018
DT = 9.427e-5  # s: t_c / 15 of two of the smallest grains (the runs' own)


def planned_cpu(plan: Plan, case: Case) -> float:
    """Estimated CPU seconds of a case on a quiet machine (scaled by grains from 500)."""
    rate = shear_rate_for(case.inertial, 2 * MEAN_R, RHO, case.pressure)
    steps = (settle_time(plan, case) + plan.run_strain(case.inertial) / rate) / DT
    key = "dem" if case.method == "dem" else f"dcdem{case.points}"
    samples = steps * DT * rate / plan.sample
    return (steps * STEP_CPU.get(key, STEP_CPU["dcdem90"]) + samples * SAMPLE_CPU) * plan.grains / 500.0


def planned_wall(plan: Plan, cores: int = 2) -> float:
    """The plan's elapsed time on `cores` quiet cores: the runs, cheapest first, handed to the
    first free core (as the driver does)."""
    free = [0.0] * cores
    for c in cost_order(plan, plan.cases):
        k = free.index(min(free))
        free[k] += planned_cpu(plan, c)
    return max(free)


def tier(c: Case) -> int:
    """The order of the questions, so that a study cut short has answered the first ones: the
    reference curve (DEM, mu_p = 0.4, kappa = 1e3) down to I = 0.005, the same without walls
    (Lees-Edwards), DCDEM against it, the paper's friction, the stiffness checks, then the
    slow end (I < 0.005, ~1/I per strain: most of the plan's time)."""
    low = c.inertial < 0.005
    if c.setup != "plane_shear":
        return 1
    if c.method == "dcdem":
        return 2 if c.kappa == 1e3 else 4
    if c.kappa != 1e3:
        return 4
    if low:
        return 5 if c.mu == 0.4 else 6
    return 0 if c.mu == 0.4 else 3


def cost_order(plan: Plan, cases) -> list:
    """By tier, cheapest first within a tier (the planned CPU time)."""
    return sorted(cases, key=lambda c: (tier(c), planned_cpu(plan, c)))


# ---------------------------------------------------------------------------- driver
def add_arguments(p: argparse.ArgumentParser):
    q, f = PLANS["quick"], PLANS["full"]
    p.add_argument("--quick", action="store_const", dest="plan", const="quick", default="full",
                   help=f"{len(q.cases)} short runs of {q.grains} grains (under 2 minutes; a pipeline check); default: "
                        f"{len(f.cases)} runs of {f.grains} grains to a strain of {f.strain:g}")
    p.add_argument("-o", "--out", type=Path, default=None,
                   help="report folder (default: docs/rheology for the full plan, out/rheology/quick/report for --quick)")
    p.add_argument("--runs", type=Path, default=None, help="folder for the run files (default out/rheology/PLAN)")
    p.add_argument("--strain", type=float, default=None, help="override the plan's strain per run")
    p.add_argument("--only", default=None, metavar="TEXT",
                   help="run only the cases whose label contains TEXT (comma-separated: any of them)")
    p.add_argument("--parallel", type=int, default=None, help="runs at a time (default 2: one per core)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--reuse", action="store_true", help="analyse the finished runs in --runs again, run nothing")
    again.add_argument("--resume", action="store_true", help="keep the finished runs in --runs, run the others")


def _plan(args) -> Plan:
    plan = PLANS[args.plan]
    if args.strain is not None:
        plan = replace(plan, name=plan.name + "*", strain=args.strain, note=plan.note + " (strain set on the command line)")
    if args.only:
        keys = [k.strip() for k in args.only.split(",") if k.strip()]
        cases = tuple(c for c in plan.cases if any(k in c.label for k in keys))
        if not cases:
            raise StudyError(f"--only {args.only}: no case label contains it; labels look like {plan.cases[0].label}")
        plan = replace(plan, cases=cases)
    # a set-up the code lacks is dropped from the plan and said so in the report
    plan.check()
    return plan


def main(args) -> int:
    from . import rheology_analysis, rheology_report
    from .paper import criteria_commit, machine
    plan = _plan(args)
    base = plan.name.rstrip("*")
    runs_dir = (args.runs or Path("out/rheology") / base).resolve()
    out = (args.out or (Path("docs/rheology") if base == "full" else runs_dir / "report")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    runs_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = runs_dir / "manifest.json"
    now = lambda: datetime.datetime.now().astimezone().isoformat(timespec="seconds")  # noqa: E731
    earlier = json.loads(manifest_path.read_text()) if manifest_path.is_file() else None
    command = "python -m pdcdem study rheology" + (" --quick" if base == "quick" else "")
    if args.strain is not None:
        command += f" --strain {args.strain:g}"
    if args.only:
        command += f" --only {args.only}"
    cases = list(plan.cases)

    if args.reuse:
        if earlier is None:
            raise StudyError(f"--reuse: no earlier study in {runs_dir} (no manifest.json)")
        manifest = earlier
        manifest["remade"] = f"{now()} by commit {machine()['commit']} (--reuse)"
    elif args.resume and earlier:
        manifest = earlier
        manifest.setdefault("resumed", []).append(now())
    else:
        manifest = {"plan": json.loads(json.dumps(asdict(plan))), "command": command, "machine": machine(),
                    "started": now(), "runs": {}, "criteria": criteria_commit_rheology(criteria_commit)}
    manifest.pop("unavailable", None)
    if not args.reuse:
        manifest.pop("finished", None)

    def report():
        results = rheology_analysis.analyse_all(plan, manifest, runs_dir)
        return rheology_report.write(out, plan, manifest, results)

    if not args.reuse:
        import threading
        from concurrent.futures import ThreadPoolExecutor
        lock = threading.Lock()
        t0 = time.perf_counter()
        todo = [c for c in cost_order(plan, cases) if c.label not in manifest["runs"]]
        print(f"rheology study ({plan.name}: {plan.line}); {len(todo)} runs to do; run files in {runs_dir}", flush=True)

        def one(case):
            if not SETUPS[case.setup][2]():  # asked again now: the code may have gained it since the start
                with lock:
                    manifest.setdefault("unavailable", []).append(case.label)
                print(f"  {case.label}: set-up {case.setup} not in this code; not run", flush=True)
                return
            r = run_of(plan, case)
            failed = None
            try:
                r.execute(runs_dir)
            except StudyError as e:  # a run the code stops (a guard) is a result to report, not the study's end
                failed = str(e).splitlines()
                failed = next((line for line in reversed(failed) if line.startswith("pdcdem: stopped")), failed[-1])
                r.wall = sum(r.walls(runs_dir))
                print(f"  {case.label}: FAILED: {failed}", flush=True)
            with lock:
                manifest["runs"][case.label] = {"case": asdict(case), "command": r.shown(Path("out/rheology") / base / r.label),
                                                "wall": r.wall, "scene_name": r.scene_name, "finished": now()}
                if failed:
                    manifest["runs"][case.label]["failed"] = failed
                manifest["elapsed"] = manifest.get("elapsed_before", 0.0) + time.perf_counter() - t0
                manifest_path.write_text(json.dumps(manifest, indent=1))
                report()

        cores = args.parallel or max(1, min(2, os.cpu_count() or 1))
        manifest["parallel"] = cores
        manifest["elapsed_before"] = manifest.get("elapsed", 0.0)
        with ThreadPoolExecutor(max_workers=cores) as pool:
            for f in [pool.submit(one, c) for c in todo]:
                f.result()  # the first failure ends the study (the finished runs stay in the manifest)
        manifest["finished"] = now()
        manifest["wall"] = sum(e["wall"] for e in manifest["runs"].values())
        manifest_path.write_text(json.dumps(manifest, indent=1))
    path, summary = report()
    print(f"rheology study: {summary}; report {path}", flush=True)
    return 0


CRITERIA_FILES = ("pdcdem/studies/rheology_criteria.py", "pdcdem/analysis/steady.py")


def criteria_commit_rheology(_paper_version=None) -> dict:
    """The last commit that changed this study's criteria, and whether the tree changes them now."""
    from .paper import _git
    line = _git("log", "-1", "--format=%h %cI", "--", *CRITERIA_FILES)
    commit, _, when = line.partition(" ")
    dirty = bool(_git("status", "--porcelain", "--", *CRITERIA_FILES))
    return {"commit": commit or "uncommitted", "time": when, "uncommitted": dirty, "files": list(CRITERIA_FILES)}
