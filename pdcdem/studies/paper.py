"""Does pdcdem reproduce the paper? The paper's cases, DEM against DCDEM, as one command.

    python -m pdcdem study paper [--quick] [-o docs/paper] [--runs out/paper/PLAN] [--reuse]

Runs, each a `pdcdem run` command line (listed in the report), read back from its HDF5 file:
- oblique impact, theta = 10 deg: DEM and DCDEM at Np = 30, 150, 300 (paper Figs. 5-9), and
  again with the surface forces saved at the time of maximum overlap (points in contact);
- normal impact: DEM and DCDEM at Np = 50, 300, 900 (Fig. 10), effective stiffness;
- soft oblique impact, theta = 20 deg, k_n = 0.5 MN/m (Fig. 14);
- shear cell, DEM and DCDEM (Np = 90), one rank each and side by side, with binned profiles
  (Figs. 12-13).
Every parameter comes from the built-in scenes; the study only sets the method, Np, run
lengths and what is recorded. The impacts are the same in every plan (a few seconds); the
plans differ in the length of the shear-cell runs.

Writes to the report folder: report.md, PNG figures, the numbers as CSV (claims.csv has one
row per quantitative claim of the paper with our value and whether it agrees).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .runner import ROOT, Run, StudyError, cpu_model

OBLIQUE_POINTS = (30, 150, 300)
NORMAL_POINTS = (50, 300, 900)
NEAR_WALL_DIAMETERS = 2.0  # the paper's "near the walls": bins whose centre is within 2 grain diameters
# The variant of SPEC 3.9 that keeps the centre of a deep contact: run for every DCDEM impact
# beside the scenes' default, to show which results depend on that choice (not used for the claims).
VARIANT = {"dcdem.candidate_radius": "ds_plus_overlap"}
VARIANT_NAME = "candidate_radius = 'ds_plus_overlap'"


@dataclass(frozen=True)
class Plan:
    """Lengths of the shear-cell runs (simulated seconds). Profiles are written every
    `window` s; the last `average` s (an even number of windows) are averaged, and their
    first and second halves compared to show whether the flow is steady."""
    name: str
    shear_time: float
    average: float
    window: float
    snapshot_every: float
    note: str

    def check(self):
        for name, v in (("shear time", self.shear_time), ("averaging period", self.average)):
            k = v / self.window
            if abs(k - round(k)) > 1e-9 or round(k) < 1:
                raise StudyError(f"{name} {v} s is not a whole number of profile windows ({self.window} s)")
        if round(self.average / self.window) % 2 or self.average > self.shear_time:
            raise StudyError(f"the averaging period ({self.average} s) must be an even number of profile "
                             f"windows ({self.window} s) and at most the shear time ({self.shear_time} s)")


PLANS = {
    "quick": Plan("quick", 10.0, 4.0, 1.0, 0.5,
                  "10 s of shear cell, averaged over the last 4 s: a check of the whole pipeline; the cell is "
                  "early in its transient, not in the paper's steady state"),
    "full": Plan("full", 400.0, 100.0, 10.0, 5.0,
                 "the paper's 400 s of shear cell, averaged over the last 100 s"),
}


# ------------------------------------------------------------------------------------ runs
def impact_runs() -> list[Run]:
    """First pass: the impacts (snapshots every ms where Figs. 5-8 need the grains), and the
    DCDEM impacts again with the candidate-radius variant."""
    ms = {"output.snapshot_every": 1e-3}
    runs = [Run("oblique_dem", "oblique_impact", {"scene.method": "dem"} | ms)]
    runs += [Run(f"oblique_dcdem_np{n}", "oblique_impact", {"dcdem.points": n} | ms) for n in OBLIQUE_POINTS]
    runs += [Run("normal_dem", "normal_impact", {"scene.method": "dem"})]
    runs += [Run(f"normal_dcdem_np{n}", "normal_impact", {"dcdem.points": n}) for n in NORMAL_POINTS]
    runs += [Run("soft_dem", "soft_oblique_impact", {"scene.method": "dem"}), Run("soft_dcdem", "soft_oblique_impact")]
    runs += [Run(r.label + "_variant", r.scene, r.overrides | VARIANT) for r in list(runs) if "dcdem" in r.label]
    return runs


def peak_runs(first: dict[str, dict]) -> list[Run]:
    """Second pass: the same DCDEM impacts, with the surface forces (and a snapshot) saved at
    the time of maximum overlap found by the first pass."""
    runs = []
    for label in [f"oblique_dcdem_np{n}" for n in OBLIQUE_POINTS] + ["soft_dcdem"]:
        tr = first[label]["trace"]
        t_peak = float(tr["time"][int(np.argmax(tr["overlap"]))])
        base = next(r for r in impact_runs() if r.label == label)
        runs.append(Run(label + "_peak", base.scene, base.overrides | {"output.surface_force_time": t_peak,
                                                                       "output.snapshot_every": t_peak}))
    return runs


def shear_runs(plan: Plan) -> list[Run]:
    common = {"time.t_end": plan.shear_time, "output.profiles": True, "output.profile_window": plan.window,
              "output.snapshot_every": plan.snapshot_every, "output.progress": False}
    # one rank each, the two side by side: 357 grains run faster on one rank than on two
    # (docs/bench.md: for so few grains the halo exchange and the guard's reduction cost more
    # than half the work saves), and the result is the same bits on any number of ranks
    return [Run("shear_dcdem", "shear_cell", dict(common)),
            Run("shear_dem", "shear_cell", dict(common, **{"scene.method": "dem"}))]


# -------------------------------------------------------------------------------- analysis
def _grain2_points(surface):
    """Contacting points (alpha > 0) of grain 2 (gid 1) in a saved surface, by angle in [0, 2 pi)."""
    on = (surface["gid"] == 1) & (surface["alpha"] > 0)
    angle = np.mod(surface["angle"][on], 2 * np.pi)
    order = np.argsort(angle)
    return {k: surface[k][on][order] for k in ("normal_force", "tangential_force", "alpha")} | {"angle": angle[order]}


def dem_contact_arc(trace, k, r1, r2):
    """Centre angle and half-angle of the arc of grain 2 inside grain 1 at trace sample k (the
    ends of DEM's straight contact line), from the overlap and the line of centres."""
    n = trace["normal"][k]  # from grain 2 towards grain 1
    return float(np.mod(np.arctan2(n[1], n[0]), 2 * np.pi)), np.pi * arc_fraction(trace, k, r1, r2)


def contact_points_at_peak(peak_run) -> dict:
    """Three counts of grain 2's points in contact at maximum overlap: every point with a
    positive overlap against some partner (the code's count), the participation number
    (sum alpha)^2 / sum alpha^2 (how many points carry the weight), and the points inside the
    other grain's disk (geometry alone); with each contacting point's weight and its distance
    outside grain 1 (negative: inside)."""
    from .readback import snapshot_at
    sf = peak_run["surface"]
    t = float(np.asarray(sf["time"]))
    snap = snapshot_at(peak_run, t)
    if abs(snap["time"] - t) > 1e-12:
        raise StudyError(f"{peak_run['path']}: no snapshot at the surface-force time {t} s")
    pts = _grain2_points(sf)
    a = pts["alpha"]
    n_p = int(peak_run["scene"]["dcdem"]["points"])
    c1, c2, r1, r2 = snap["position"][0], snap["position"][1], snap["radius"][0], snap["radius"][1]
    xy = c2 + r2 * np.c_[np.cos(pts["angle"]), np.sin(pts["angle"])]
    all_th = snap["angle"][1] + 2 * np.pi * np.arange(n_p) / n_p
    inside = np.hypot(*(c2 + r2 * np.c_[np.cos(all_th), np.sin(all_th)] - c1).T) < r1
    gap = np.hypot(*(xy - c1).T) - r1
    return {"time": t, "points": n_p, "positive_overlap": int(len(a)),
            "participation": float(a.sum() ** 2 / np.sum(a * a)) if len(a) else 0.0,
            "geometric": int(inside.sum()), "weights": (a / a.max()).tolist() if len(a) else [],
            "angles": pts["angle"].tolist(), "gaps": gap.tolist(),
            "outside_weight": float(a[gap > 0].sum() / a.sum()) if len(a) else 0.0}


def stick_phase(tr, mu):
    """The first interval in contact with |F_t| below the Coulomb limit mu F_n (DEM's stick
    phase): F_n and F_t where it starts and where sliding resumes."""
    fn, ft = tr["normal_force"], tr["tangential_force"]
    stick = (fn > 0) & (np.abs(ft) < (1 - 1e-3) * mu * fn)
    idx = np.flatnonzero(stick)
    if len(idx) == 0:
        return None
    i0 = i1 = int(idx[0])
    while i1 + 1 < len(fn) and stick[i1 + 1]:
        i1 += 1
    return {"fn_start": float(fn[i0]), "ft_start": float(ft[i0]), "fn_end": float(fn[i1]), "ft_end": float(ft[i1])}


def sliding_ratio(tr) -> float:
    """|F_t|/F_n when F_n first reaches half its peak (in the oblique impact DEM still slides
    there, so this is mu)."""
    fn = tr["normal_force"]
    k = int(np.flatnonzero(fn >= 0.5 * fn.max())[0])
    return float(abs(tr["tangential_force"][k]) / fn[k])


def impact_case(run, dem) -> dict:
    """Numbers of one DCDEM impact against its DEM run (trace-only, so the variant has them too)."""
    s, tr = run["summary"], run["trace"]
    dt = float(tr["time"][1] - tr["time"][0])
    pc = tr["points_in_contact_2"]
    i_min = int(np.argmin(tr["tangential_force"]))
    return {"summary": s, "peak_fn_difference": s["peak_normal_force"] / dem["summary"]["peak_normal_force"] - 1.0,
            "peak_ft_difference": s["peak_tangential_force"] / dem["summary"]["peak_tangential_force"] - 1.0,
            "turn": {"fn": float(tr["normal_force"][i_min]), "ft": float(tr["tangential_force"][i_min])},
            "sliding_ratio": sliding_ratio(tr), "max_points": int(pc.max()),
            "time_at_max_points": float(np.sum(pc == pc.max()) * dt), "contact_time": float(np.sum(pc > 0) * dt),
            "points_at_max_overlap": int(pc[int(np.argmax(tr["overlap"]))]),
            "contact_over": bool(np.isfinite(s["restitution"])), "lost_centre": lost_centre_warning(run)}


def analyse_oblique(runs, suffix="") -> dict:
    dem = runs["oblique_dem"]
    mu = dem["scene"]["contact"]["mu"]
    out = {"dem": dem["summary"], "dem_stick": stick_phase(dem["trace"], mu), "mu": mu, "cases": {},
           "dem_sliding_ratio": sliding_ratio(dem["trace"]), "dem_speed": dem["scene"]["initial"]["normal_speed"]}
    for n in OBLIQUE_POINTS:
        run = runs[f"oblique_dcdem_np{n}{suffix}"]
        out["cases"][n] = impact_case(run, dem) | {"ds": 2 * np.pi * run["scene"]["initial"]["radii"][1] / n}
        if f"oblique_dcdem_np{n}_peak" in runs and not suffix:
            out["cases"][n]["at_peak"] = contact_points_at_peak(runs[f"oblique_dcdem_np{n}_peak"])
    tr = dem["trace"]
    i_min = int(np.argmin(tr["tangential_force"]))
    out["dem_turn"] = {"fn": float(tr["normal_force"][i_min]), "ft": float(tr["tangential_force"][i_min])}
    return out


def stiffness(trace, k_n) -> dict:
    """Effective stiffness of a head-on impact: least-squares slope of F_n against the
    overlap through the origin over the contact, F_n/overlap at the peak, and the largest
    departure from that line (the paper's 'small jumps' at Np = 900)."""
    d, f = trace["overlap"], trace["normal_force"]
    on = d > 0
    k_fit = float(np.sum(f[on] * d[on]) / np.sum(d[on] ** 2))
    i = int(np.argmax(d))
    return {"fit": k_fit / k_n, "peak": float(f[i] / d[i]) / k_n,
            "residual": float(np.max(np.abs(f[on] - k_fit * d[on])) / np.max(f)),
            "force_before_touch": float(np.max(np.where(~on, f, 0.0)) / np.max(f))}


def analyse_normal(runs, suffix="") -> dict:
    k_n = runs["normal_dem"]["scene"]["contact"]["k_n"]
    out = {"k_n": k_n, "dem": stiffness(runs["normal_dem"]["trace"], k_n), "cases": {}}
    for n in NORMAL_POINTS:
        run = runs[f"normal_dcdem_np{n}{suffix}"]
        out["cases"][n] = stiffness(run["trace"], k_n) | {
            "peak_overlap": run["summary"]["peak_overlap"], "ds": 2 * np.pi * run["scene"]["initial"]["radii"][1] / n,
            "max_points": int(run["summary"]["max_points_in_contact"])}
    return out


def arc_fraction(trace, k, r1, r2) -> float:
    """Fraction of grain 2's perimeter inside grain 1 (rigid disks) at trace sample k."""
    d = r1 + r2 - trace["overlap"][k]
    if d >= r1 + r2:
        return 0.0
    cos_phi = (d * d + r2 * r2 - r1 * r1) / (2 * d * r2)
    return float(np.arccos(np.clip(cos_phi, -1, 1)) / np.pi)


def analyse_soft(runs, suffix="") -> dict:
    dem, dc = runs["soft_dem"], runs[f"soft_dcdem{suffix}"]
    sd, sc = dem["summary"], dc["summary"]
    fn_d, fn_c = dem["trace"]["normal_force"], dc["trace"]["normal_force"]
    n_p = int(dc["scene"]["dcdem"]["points"])
    r1, r2 = dc["scene"]["initial"]["radii"]
    i_dc, i_dem = int(np.argmax(dc["trace"]["overlap"])), int(np.argmax(dem["trace"]["overlap"]))
    same_grid = len(fn_d) == len(fn_c) and np.allclose(dem["trace"]["time"], dc["trace"]["time"])
    out = {"dem": sd, "dcdem": sc, "points": n_p, "case": impact_case(dc, dem), "dem_sliding_ratio": sliding_ratio(dem["trace"]),
           "peak_fn_difference": sc["peak_normal_force"] / sd["peak_normal_force"] - 1.0,
           "peak_ft_difference": sc["peak_tangential_force"] / sd["peak_tangential_force"] - 1.0,
           "max_fn_gap": float(np.max(np.abs(fn_c - fn_d)) / sd["peak_normal_force"]) if same_grid else float("nan"),
           "contact_fraction": float(dc["trace"]["points_in_contact_2"][i_dc]) / n_p,
           "max_contact_fraction": float(dc["trace"]["points_in_contact_2"].max()) / n_p,
           "arc_fraction": arc_fraction(dc["trace"], i_dc, r1, r2),
           "dem_arc_fraction": arc_fraction(dem["trace"], i_dem, r1, r2)}
    if "soft_dcdem_peak" in runs and not suffix:
        out["at_peak"] = contact_points_at_peak(runs["soft_dcdem_peak"])
        out["participation_fraction"] = out["at_peak"]["participation"] / n_p
    return out


def lost_centre_warning(run) -> str:
    """The run's SPEC 3.9 warning line (pair overlap beyond the candidate radius), if any."""
    log = Path(run["path"]).parent / "run.log"
    import re
    for line in log.read_text().splitlines() if log.is_file() else []:
        if "candidate radius" in line and "warning" in line:
            m = re.search(r"step (\d+) \(t = ([^ ]+) s\): (\d+) grain pairs", line)
            return f"t = {m[2]} s (step {m[1]}; {m[3]} pairs that step)" if m else line.strip()
    return ""


def analyse_shear(runs, plan: Plan) -> dict:
    """Profiles averaged over the last `average` s (equal-weight mean of the written windows,
    which hold equal sample counts) and over its two halves; near-wall values per window."""
    from .readback import grain_mass
    out = {"plan": plan}
    for method in ("dcdem", "dem"):
        run = runs[f"shear_{method}"]
        p = run["profiles"]
        t_w = p["time"]
        t_end = float(t_w[-1])
        idx = np.flatnonzero(t_w > t_end - plan.average + 0.5 * plan.window)
        half = len(idx) // 2
        edges = p["y_edges"]
        y = 0.5 * (edges[1:] + edges[:-1])
        r = float(run["scene"]["grains"]["radius"])
        ly = float(edges[-1] - edges[0])
        wall = (y < NEAR_WALL_DIAMETERS * 2 * r) | (y > ly - NEAR_WALL_DIAMETERS * 2 * r)
        q = ("velocity_x", "temperature", "solid_fraction", "spin")
        parts = {"mean": idx, "first": idx[:half], "second": idx[half:]}
        prof = {part: {k: np.mean(p[k][sel], axis=0) for k in q} for part, sel in parts.items()}
        snap = run["snapshots"]
        m, j = grain_mass(run, snap["radius"][0])
        ke = 0.5 * (np.sum(m * np.sum(snap["velocity"] ** 2, axis=-1), axis=1) + np.sum(j * snap["spin"] ** 2, axis=1))
        out[method] = {
            "y": y, "edges": edges, "wall_bins": wall, "profiles": prof, "windows": int(len(idx)),
            "samples": p["samples"][idx].tolist(), "complete": bool(np.all(p["complete"][idx] == 1)),
            "window_time": t_w, "near_wall": {k: near_wall(p[k], wall, k) for k in q},
            "steady": {k: steadiness(prof["first"][k], prof["second"][k]) for k in q},
            "energy": {"time": snap["time"], "kinetic": ke / len(m)},
            "snapshot": {k: snap[k][-1] for k in ("position", "velocity", "radius")} | {"time": float(snap["time"][-1])},
            "t_end": t_end, "grains": int(len(m)), "ranks": run["ranks"], "dt": run["dt"],
            "solid_fraction_cell": float(np.sum(np.pi * snap["radius"][0] ** 2) / (ly * run["scene"]["domain"]["length_x"])),
            "lost_centre": lost_centre_warning(run),
        }
    out["claims"] = shear_claims(out)
    return out


def near_wall(values, wall, quantity):
    """Per window (rows of `values`): the mean over the near-wall bins of the magnitude
    (velocity and spin change sign between the walls), or of the value."""
    v = np.abs(values) if quantity in ("velocity_x", "spin") else values
    return np.nanmean(v[:, wall], axis=1)


def steadiness(first, second) -> float:
    """Largest change of a profile between the two halves, over the profile's largest magnitude."""
    scale = np.nanmax(np.abs(0.5 * (first + second)))
    return float(np.nanmax(np.abs(second - first)) / scale) if scale > 0 else 0.0


def shear_claims(sh) -> dict:
    """Near-wall DCDEM against DEM: the mean over the averaging period and each half, so that
    a difference smaller than the half-to-half change is not taken for a result."""
    out = {}
    for k in ("velocity_x", "temperature", "spin"):
        vals = {}
        for method in ("dcdem", "dem"):
            prof, wall = sh[method]["profiles"], sh[method]["wall_bins"]
            vals[method] = {part: float(np.nanmean((np.abs(prof[part][k]) if k != "temperature" else prof[part][k])[wall]))
                            for part in ("mean", "first", "second")}
        larger_both = all(vals["dcdem"][h] > vals["dem"][h] for h in ("first", "second"))
        out[k] = vals | {"ratio": vals["dcdem"]["mean"] / vals["dem"]["mean"], "larger_in_both_halves": larger_both}
    phi = {m: sh[m]["profiles"]["mean"]["solid_fraction"] for m in ("dcdem", "dem")}
    ok = np.isfinite(phi["dcdem"]) & np.isfinite(phi["dem"])
    out["solid_fraction"] = {"mean_abs_difference": float(np.mean(np.abs(phi["dcdem"][ok] - phi["dem"][ok]))),
                             "mean": float(np.mean(phi["dem"][ok]))}
    return out


# ----------------------------------------------------------------------------------- claims
def claims(ob, nm, soft, sh, var) -> list[dict]:
    """One row per quantitative claim of the paper: its value, ours, agreement by a criterion
    fixed here (stated in the row), why where it does not agree, and for the impacts the
    same measure with the candidate-radius variant (`var`: its oblique, normal, soft)."""
    rows = []
    ob_v, nm_v, soft_v = var

    def row(claim, paper, ours, value, agree, criterion, why="", variant=""):
        rows.append({"claim": claim, "paper": paper, "ours": ours, "ours_value": value,
                     "agree": "yes" if agree else "no", "criterion": criterion, "why": why, "variant": variant})

    # -- oblique impact: points in contact
    c30, c150, c300 = (ob["cases"][n] for n in OBLIQUE_POINTS)
    p30, p150 = c30["at_peak"], c150["at_peak"]
    why30 = ""
    if c30["max_points"] != 2:
        n_out = sum(g > 0 for g in p30["gaps"])
        why30 = (f"{p30['positive_overlap']} points at maximum overlap, as the paper says"
                 + (f", but {n_out} of them lies outside grain 1 (see the Np = 30 row below)" if n_out else "")
                 + f"; {c30['max_points']} points have a positive overlap during "
                 f"{1e3 * c30['time_at_max_points']:.2f} of the {1e3 * c30['contact_time']:.2f} ms of contact")
    out30 = [f"{g * 1e3:+.2f}" for g in p30["gaps"]]
    row("Oblique impact, Np = 30: points of grain 2 in contact", "2",
        f"max {c30['max_points']}; at max overlap {p30['positive_overlap']} (participation "
        f"{p30['participation']:.2f}, inside grain 1: {p30['geometric']}; distance outside grain 1 (mm): "
        f"{', '.join(out30)})", c30["max_points"], c30["max_points"] == 2,
        "max count of points with a positive overlap = 2", why30, f"max {ob_v['cases'][30]['max_points']}")
    why150 = ""
    if c150["max_points"] > 7:
        out = [(w, g) for w, g in zip(p150["weights"], p150["gaps"]) if g > 0]
        why150 = (f"{p150['geometric']} points lie inside grain 1 at maximum overlap "
                  f"({1e3 * c150['summary']['peak_overlap']:.2f} mm; the impact speed is SPEC's, the paper gives "
                  "none)" + (f"; {len(out)} more {'lies' if len(out) == 1 else 'lie'} outside it (" + ", ".join(f"{1e3 * g:.2f} mm, weight {w:.1e} of "
                                                                         "the largest" for w, g in out)
                             + ") and count through a partner point offset along the surface" if out else ""))
    row("Oblique impact, Np = 150: at most 7 points in contact", "<= 7",
        f"max {c150['max_points']}; at max overlap {p150['positive_overlap']} (participation "
        f"{p150['participation']:.2f}, inside grain 1: {p150['geometric']})", c150["max_points"],
        c150["max_points"] <= 7, "max count of points with a positive overlap <= 7", why150,
        f"max {ob_v['cases'][150]['max_points']}")
    # -- oblique impact: Fig. 9
    st = ob["dem_stick"]
    v_n = ob["dem_speed"]
    agree = bool(st) and abs(st["fn_start"] / 1e4 - 1) < 0.15 and abs(st["fn_end"] / 6e3 - 1) < 0.15
    row("Oblique impact (Fig. 9): sliding stops at F_n ~ 10 kN, F_t ~ -1 kN; resumes at F_n ~ 6 kN",
        "10 kN / -1 kN; 6 kN", (f"DEM: {st['fn_start'] / 1e3:.2f} kN / {st['ft_start'] / 1e3:.2f} kN; "
                                f"{st['fn_end'] / 1e3:.2f} kN") if st else "no stick phase",
        st["fn_start"] if st else float("nan"), agree, "both forces within 15%",
        "" if agree or not st else
        f"the three phases are there, with the transitions at {st['fn_start'] / 1e4:.2f} and {st['fn_end'] / 6e3:.2f} "
        "of the paper's forces. With a linear spring and Coulomb friction the whole F_n-F_t curve scales with the "
        f"approach speed, which the paper does not give (SPEC chose {v_n:g} m/s for 'at most 7 points'): the "
        f"paper's values suggest an impact {min(1e4 / st['fn_start'], 6e3 / st['fn_end']):.1f} to "
        f"{max(1e4 / st['fn_start'], 6e3 / st['fn_end']):.1f} times faster, which "
        "would also put more points in contact")
    r30, rd = c30["sliding_ratio"], ob["dem_sliding_ratio"]
    ok30 = abs(c30["peak_fn_difference"]) < 0.02 and abs(c30["peak_ft_difference"]) < 0.10
    i_out = int(np.argmax(p30["gaps"]))
    row("Oblique impact (Fig. 9a): at Np = 30 'the comparison is excellent'", "DCDEM = DEM",
        f"peak F_n {_pct(c30['peak_fn_difference'])}, peak |F_t| {_pct(c30['peak_ft_difference'])}; "
        f"|F_t|/F_n at half the peak F_n {r30:.3f} (DEM {rd:.3f}{' = mu, sliding' if abs(rd - ob['mu']) < 1e-3 else ''})", c30["peak_ft_difference"], ok30,
        "peak F_n within 2% and peak |F_t| within 10% of DEM",
        "" if ok30 else
        f"a point of grain 2 {1e3 * p30['gaps'][i_out]:.2f} mm outside grain 1 carries weight "
        f"{p30['weights'][i_out]:.2f}: its partner on grain 1 sits one spacing along the surface, just inside the "
        f"candidate radius ds = {1e3 * c30['ds']:.1f} mm, and the symmetric overlap measure still gives it "
        f"an overlap near the central one's (SPEC 3.9). Its normal is tilted by 2 pi/Np = {360 / 30:.0f} deg, so "
        "its normal force has a tangential part of the size of the friction: the pair's sliding friction drops. "
        "Which neighbour is caught depends on sub-millimetre positions (a knife edge)",
        f"F_n {_pct(ob_v['cases'][30]['peak_fn_difference'])}, |F_t| {_pct(ob_v['cases'][30]['peak_ft_difference'])}")
    ok_soft = c150["peak_fn_difference"] < -0.02 and c300["peak_fn_difference"] < -0.02
    row("Oblique impact (Fig. 9b-c): DCDEM's normal force falls below DEM's as Np grows", "softer at 150, 300",
        ", ".join(f"Np = {n}: {_pct(ob['cases'][n]['peak_fn_difference'])}" for n in OBLIQUE_POINTS)
        + " peak F_n", c300["peak_fn_difference"], ok_soft, "DCDEM peak F_n > 2% below DEM at Np = 150 and 300",
        "" if not c300["lost_centre"] else
        f"at Np = 300 most of the drop is SPEC 3.9's lost centre: the overlap ({1e3 * c300['summary']['peak_overlap']:.2f}"
        f" mm) exceeds ds = {1e3 * c300['ds']:.2f} mm, the central points lose their partners and the pair force "
        f"falls{'' if c300['contact_over'] else ' (the contact is not over by t_end)'}; the variant gives "
        f"{_pct(ob_v['cases'][300]['peak_fn_difference'])}",
        ", ".join(f"{n}: {_pct(ob_v['cases'][n]['peak_fn_difference'])}" for n in OBLIQUE_POINTS))
    # -- normal impact
    k50 = nm["cases"][50]["fit"]
    row("Normal impact, Np = 50: the correct stiffness", "k_eff = k_n", f"k_eff/k_n = {k50:.3f} (fit), "
        f"{nm['cases'][50]['peak']:.3f} (at peak)", k50, abs(k50 - 1) < 0.02, "|k_eff/k_n - 1| < 2%", "",
        f"{nm_v['cases'][50]['fit']:.3f}")
    for n in (300, 900):
        k = nm["cases"][n]["fit"]
        row(f"Normal impact, Np = {n}: about 9% softer", "k_eff/k_n ~ 0.91", f"{k:.3f} (fit), "
            f"{nm['cases'][n]['peak']:.3f} (at peak)", k, 0.88 <= k <= 0.94, "0.88 <= k_eff/k_n <= 0.94", "",
            f"{nm_v['cases'][n]['fit']:.3f}")
    c900, c300n = nm["cases"][900], nm["cases"][300]
    jumps = c900["residual"] > c300n["residual"]
    row("Normal impact, Np = 900: departs from the linear law with small jumps", "jumps",
        f"largest departure from the fitted line {100 * c900['residual']:.1f}% of the peak force (Np = 300: "
        f"{100 * c300n['residual']:.1f}%)", c900["residual"], jumps, "departure at Np = 900 larger than at Np = 300",
        "" if jumps else
        f"no jumps at this overlap: SPEC's approach speed keeps it ({1e3 * c900['peak_overlap']:.2f} mm) below the "
        f"point spacing at Np = 900 ({1e3 * c900['ds']:.2f} mm) so that the impact measures the stiffness; up to "
        f"{c900['max_points']} points of grain 2 join the contact as it grows, each entering with zero overlap and "
        "zero weight, so the force stays smooth. The paper's speed, and so its overlap, is not given",
        f"{100 * nm_v['cases'][900]['residual']:.1f}% (Np = 300: {100 * nm_v['cases'][300]['residual']:.1f}%)")
    # -- soft impact
    lost = bool(soft["case"]["lost_centre"])
    lost_text = (f"SPEC 3.9's lost centre: the overlap ({1e3 * soft['dcdem']['peak_overlap']:.2f} mm) exceeds the "
                 f"point spacing ds = {1e3 * 2 * np.pi * 0.02 / soft['points']:.2f} mm, so the central points of the "
                 "contact have no partner within ds and drop out (the run warns); the force is carried by two rims")
    ok = abs(soft["peak_fn_difference"]) <= 0.01
    row("Soft oblique impact: normal forces within 1%", "within 1%",
        f"peak F_n {_pct(soft['peak_fn_difference'])}; largest gap over the trace "
        f"{100 * soft['max_fn_gap']:.1f}% of the DEM peak", soft["peak_fn_difference"], ok,
        "|peak F_n difference| <= 1%", "" if ok else (lost_text if lost else
        "the pair force is the alpha-weighted mean over a curved contact, below the central overlap"),
        f"peak F_n {_pct(soft_v['peak_fn_difference'])}, gap {100 * soft_v['max_fn_gap']:.1f}%")
    dft = soft["peak_ft_difference"]
    ok = -0.40 <= dft <= -0.20
    row("Soft oblique impact: tangential peak about 30% lower with DCDEM", "-30%", f"{_pct(dft)}",
        dft, ok, "-40% <= difference <= -20%", "" if ok else
        "not reproduced, nor with the variant: the tangential peak comes early in the loading, where DCDEM's "
        f"|F_t|/F_n (at half the peak F_n: {soft['case']['sliding_ratio']:.3f}) is close to DEM's "
        f"({soft['dem_sliding_ratio']:.3f}); what lowers the paper's tangential force is not identified",
        f"{_pct(soft_v['peak_ft_difference'])}")
    cf, af = soft["contact_fraction"], soft["arc_fraction"]
    ok = 0.07 <= af <= 0.13
    row("Soft oblique impact: ~10% of the surface in contact at maximum overlap", "~10%",
        f"{100 * af:.1f}% of the perimeter lies inside the other grain; the code counts {100 * cf:.1f}% of the "
        f"points at maximum overlap ({100 * soft['max_contact_fraction']:.1f}% at most)", af, ok,
        "overlap arc 7% to 13% of the perimeter",
        ("not a test: SPEC chose the impact speed to give this arc. " if ok else "")
        + (lost_text.split(":")[0] + " removes the central points from the count" if lost else ""),
        f"counted {100 * soft_v['contact_fraction']:.1f}% at maximum overlap")
    if sh is not None:
        steady = all(max(sh[m]["steady"].values()) < 0.1 for m in ("dcdem", "dem"))
        note = "" if steady else (f"not steady over this {sh['plan'].average:g} s window (the halves differ by more "
                                  "than 10%): judged on a transient")
        names = {"velocity_x": "stream-wise velocity |V_x|", "temperature": "granular temperature", "spin": "|spin|"}
        for k, name in names.items():
            c = sh["claims"][k]
            row(f"Shear cell: larger {name} near the walls with DCDEM", "DCDEM > DEM",
                f"DCDEM/DEM = {c['ratio']:.3f} (DCDEM {c['dcdem']['mean']:.4g}, DEM {c['dem']['mean']:.4g}; halves "
                f"{c['dcdem']['first']:.4g}/{c['dcdem']['second']:.4g} vs {c['dem']['first']:.4g}/"
                f"{c['dem']['second']:.4g})", c["ratio"], c["larger_in_both_halves"],
                f"DCDEM above DEM in both halves of the averaging period, bins within {NEAR_WALL_DIAMETERS:g} "
                "diameters of a wall", note)
        sf = sh["claims"]["solid_fraction"]
        minor = sf["mean_abs_difference"] < 0.1 * sf["mean"]
        row("Shear cell: minor effect on the volume fraction", "minor",
            f"mean |difference| {sf['mean_abs_difference']:.3f} (mean fraction {sf['mean']:.3f})",
            sf["mean_abs_difference"], minor, "mean |DCDEM - DEM| over the bins < 10% of the mean fraction", note)
    return rows


def _pct(x) -> str:
    return f"{100 * x:+.1f}%"


# -------------------------------------------------------------------------------- output
def write_csv(path: Path, header, rows):
    import csv
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([_cell(v) for v in r])


def _cell(v):
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


SUMMARY_KEYS = ("restitution", "contact_duration", "peak_normal_force", "peak_tangential_force", "peak_overlap",
                "max_points_in_contact", "tangential_velocity_change", "spin_2", "momentum_error",
                "max_force_asymmetry")


def write_tables(out: Path, runs, ob, nm, soft, sh, claim_rows, done):
    csvs = []

    def csv(name, header, rows):
        write_csv(out / name, header, rows)
        csvs.append(name)

    impact = [lab for lab in done if "trace" in runs[lab] and not lab.endswith("_peak")]
    csv("impact_summary.csv", ("run", "scene", "method", "points", "candidate_radius") + SUMMARY_KEYS,
        [(lab, runs[lab]["scene"]["scene"]["name"], runs[lab]["scene"]["scene"]["method"],
          *((runs[lab]["scene"]["dcdem"]["points"], runs[lab]["scene"]["dcdem"]["candidate_radius"])
            if runs[lab]["scene"]["scene"]["method"] == "dcdem" else ("", "")),
          *[runs[lab]["summary"][k] for k in SUMMARY_KEYS]) for lab in impact])
    csv("impact_traces.csv", ("run", "time", "normal_force", "tangential_force", "overlap", "points_in_contact_2"),
        [(lab, *vals) for lab in impact for vals in zip(*(runs[lab]["trace"][k] for k in
         ("time", "normal_force", "tangential_force", "overlap", "points_in_contact_2")))])
    surf = [lab for lab in done if "surface" in runs[lab]]
    csv("surface_force.csv", ("run", "time", "gid", "angle", "normal_force", "tangential_force", "alpha"),
        [(lab, float(np.asarray(runs[lab]["surface"]["time"])), *vals) for lab in surf
         for vals in zip(*(runs[lab]["surface"][k] for k in ("gid", "angle", "normal_force", "tangential_force",
                                                              "alpha"))) if vals[4] > 0])
    peaks = [(f"oblique_dcdem_np{n}_peak", ob["cases"][n]["at_peak"]) for n in OBLIQUE_POINTS]
    peaks.append(("soft_dcdem_peak", soft["at_peak"]))
    csv("points_in_contact_at_peak.csv", ("run", "points", "time", "positive_overlap", "participation",
                                          "inside_other_disk", "weights_by_angle", "distance_outside_grain_1"),
        [(lab, c["points"], c["time"], c["positive_overlap"], c["participation"], c["geometric"],
          " ".join(f"{w:.3g}" for w in c["weights"]), " ".join(f"{g:.4g}" for g in c["gaps"])) for lab, c in peaks])
    csv("normal_stiffness.csv", ("method", "points", "k_fit_over_k_n", "k_peak_over_k_n", "max_departure",
                                 "force_before_touch"),
        [("dem", "", nm["dem"]["fit"], nm["dem"]["peak"], nm["dem"]["residual"], nm["dem"]["force_before_touch"])]
        + [("dcdem", n, c["fit"], c["peak"], c["residual"], c["force_before_touch"]) for n, c in nm["cases"].items()])
    csv("soft_impact.csv", ("quantity", "dem", "dcdem", "relative_difference"),
        [(k, soft["dem"][k], soft["dcdem"][k], soft["dcdem"][k] / soft["dem"][k] - 1 if soft["dem"][k] else "")
         for k in ("peak_normal_force", "peak_tangential_force", "peak_overlap", "contact_duration", "restitution",
                   "tangential_velocity_change", "spin_2")]
        + [("perimeter_fraction_inside_other_grain_at_max_overlap", soft["dem_arc_fraction"], soft["arc_fraction"], ""),
           ("points_fraction_in_contact_at_max_overlap", "", soft["contact_fraction"], "")])
    if sh is not None:
        rows = []
        for m in ("dcdem", "dem"):
            for part, prof in sh[m]["profiles"].items():
                for b, y in enumerate(sh[m]["y"]):
                    rows.append((m, part, y, *(prof[k][b] for k in ("velocity_x", "temperature", "solid_fraction",
                                                                     "spin"))))
        csv("shear_profiles.csv", ("method", "part", "y", "velocity_x", "temperature", "solid_fraction", "spin"), rows)
        csv("shear_windows.csv", ("method", "window_end_time", "near_wall_abs_velocity_x", "near_wall_temperature",
                                  "near_wall_solid_fraction", "near_wall_abs_spin"),
            [(m, t, *(sh[m]["near_wall"][k][i] for k in ("velocity_x", "temperature", "solid_fraction", "spin")))
             for m in ("dcdem", "dem") for i, t in enumerate(sh[m]["window_time"])])
        csv("shear_energy.csv", ("method", "time", "kinetic_energy_per_grain"),
            [(m, t, e) for m in ("dcdem", "dem") for t, e in zip(sh[m]["energy"]["time"], sh[m]["energy"]["kinetic"])])
    keys = ("claim", "paper", "ours", "ours_value", "agree", "criterion", "why", "variant")
    csv("claims.csv", keys, [tuple(r[k] for k in keys) for r in claim_rows])
    return csvs


# ---------------------------------------------------------------------------------- driver
def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_const", dest="plan", const="quick", default="full",
                   help=f"all impacts, but only {PLANS['quick'].shear_time:g} s of shear cell (a few minutes "
                        f"in all; default: {PLANS['full'].shear_time:g} s, about 5 minutes on 2 cores)")
    p.add_argument("-o", "--out", type=Path, default=Path("docs/paper"), help="report folder (default docs/paper)")
    p.add_argument("--runs", type=Path, default=None, help="folder for the run files (default out/paper/PLAN)")
    p.add_argument("--shear-time", type=float, default=None, help="override the plan's shear-cell length (s)")
    p.add_argument("--average", type=float, default=None, help="override the plan's averaging period (s)")
    p.add_argument("--window", type=float, default=None, help="override the plan's profile window (s)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--reuse", action="store_true",
                       help="analyse the run files of an earlier study in --runs again instead of running them")
    again.add_argument("--resume", action="store_true",
                       help="continue an interrupted study in --runs: keep its finished runs, continue a run "
                            "stopped by a SIGTERM from its checkpoint")


def _plan(args) -> Plan:
    base = PLANS[args.plan]
    plan = Plan(base.name, args.shear_time or base.shear_time, args.average or base.average,
                args.window or base.window, base.snapshot_every, base.note)
    if (args.shear_time, args.average, args.window) != (None, None, None):
        plan = Plan(plan.name + "*", plan.shear_time, plan.average, plan.window,
                    min(plan.snapshot_every, plan.window), f"{plan.shear_time:g} s of shear cell, averaged over the "
                    f"last {plan.average:g} s (lengths set on the command line)")
    plan.check()
    return plan


def machine() -> dict:
    model = cpu_model()
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        commit = commit + (" + uncommitted changes" if dirty else "") if commit else "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    from .. import __version__
    return {"cores": os.cpu_count(), "cpu": model, "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(), "pdcdem": __version__, "commit": commit,
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")}


def main(args) -> int:
    from .readback import read_run
    plan = _plan(args)
    runs_dir = (args.runs or Path("out/paper") / plan.name.rstrip("*")).resolve()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = runs_dir / "manifest.json"
    command = "python -m pdcdem study paper" + (" --quick" if plan.name.startswith("quick") else "")
    for flag, v in (("--shear-time", args.shear_time), ("--average", args.average), ("--window", args.window)):
        command += f" {flag} {v:g}" if v is not None else ""
    if args.out != Path("docs/paper"):
        command += f" -o {args.out}"

    now = lambda: datetime.datetime.now().astimezone().isoformat(timespec="seconds")  # noqa: E731
    earlier = json.loads(manifest_path.read_text()) if manifest_path.is_file() else None
    if (args.reuse or args.resume) and earlier and earlier["plan"] != asdict(plan):
        raise StudyError(f"the runs in {runs_dir} were made with plan {earlier['plan']}, not {asdict(plan)}")
    if args.reuse:
        if earlier is None:
            raise StudyError(f"--reuse: no earlier study in {runs_dir} (no manifest.json)")
        manifest = earlier
        if "finished" not in manifest:
            raise StudyError(f"--reuse: the study in {runs_dir} did not finish; continue it with --resume")
        print(f"paper study: analysing the runs of {manifest['started']} in {runs_dir}")
        runs = {lab: read_run(runs_dir / lab / f"{e['scene_name']}.h5") for lab, e in manifest["runs"].items()}
        manifest["remade"] = f"{now()} by commit {machine()['commit']} (`--reuse`)"
    else:
        runs_dir.mkdir(parents=True, exist_ok=True)
        if args.resume and earlier:
            manifest = earlier
            manifest.setdefault("resumed", []).append(f"{now()} (commit {machine()['commit']})")
            print(f"paper study: continuing the study of {manifest['started']} in {runs_dir}", flush=True)
        else:
            manifest = {"plan": asdict(plan), "command": command, "machine": machine(), "started": now(), "runs": {}}
            print(f"paper study ({plan.name}: {plan.note}); run files in {runs_dir}", flush=True)
        manifest.pop("finished", None)
        runs = {}

        import threading
        lock = threading.Lock()

        def one(r):
            """Run r and enter it in the manifest at once, so that --resume keeps it."""
            r.execute(runs_dir, resume=args.resume)
            with lock:
                manifest["runs"][r.label] = {"command": r.shown(Path("out/paper") / plan.name.rstrip("*") / r.label),
                                             "ranks": r.ranks, "wall": r.wall, "segments": r.segments,
                                             "scene_name": r.scene_name}
                manifest_path.write_text(json.dumps(manifest, indent=1))

        def execute(batch, parallel=1):
            """Run a batch, `parallel` runs at a time (one-rank impacts share the cores), stopping
            at the first failure; runs the manifest lists as done (--resume) are read, not run."""
            from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
            todo = [r for r in batch if r.label not in manifest["runs"]]
            with ThreadPoolExecutor(max_workers=parallel) as pool:
                futures = [pool.submit(one, r) for r in todo]
                done, pending = wait(futures, return_when=FIRST_EXCEPTION)
                for f in pending:
                    f.cancel()
                for f in done:
                    f.result()  # raises the first failure
            for r in batch:
                runs[r.label] = read_run(r.h5(runs_dir))

        cores = max(1, min(2, os.cpu_count() or 1))
        execute(impact_runs(), cores)
        execute(peak_runs(runs), cores)
        execute(shear_runs(plan), cores)
        manifest["wall"] = sum(e["wall"] for e in manifest["runs"].values())
        manifest["finished"] = now()
        manifest_path.write_text(json.dumps(manifest, indent=1))

    ob, nm, soft = analyse_oblique(runs), analyse_normal(runs), analyse_soft(runs)
    var = analyse_oblique(runs, "_variant"), analyse_normal(runs, "_variant"), analyse_soft(runs, "_variant")
    sh = analyse_shear(runs, plan) if "shear_dcdem" in runs else None
    claim_rows = claims(ob, nm, soft, sh, var)
    from . import paper_figures, paper_report
    figures = paper_figures.make_all(out, runs, ob, nm, soft, sh)
    csvs = write_tables(out, runs, ob, nm, soft, sh, claim_rows, list(manifest["runs"]))
    report = paper_report.write(out, manifest, plan, ob, nm, soft, sh, var, claim_rows, figures, csvs, runs)
    n_yes = sum(r["agree"] == "yes" for r in claim_rows)
    print(f"paper study: {n_yes} of {len(claim_rows)} claims agree; report {report}")
    return 0
