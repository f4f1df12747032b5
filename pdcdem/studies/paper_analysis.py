"""Analysis of the paper study's runs: the impacts' numbers, the shear-cell ensemble (steady
window, per-seed averages, ensemble intervals), and one row per quantitative claim of the
paper with its verdict. Pure numpy on what `readback.read_run` returns: no runs, no figures,
no report text beyond each claim row's short statements."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis import steady as st
from . import paper_criteria as crit
from .runner import StudyError

OBLIQUE_POINTS = (30, 150, 300)
NORMAL_POINTS = (50, 300, 900)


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
    """The run's lost-centre warning line (pair overlap beyond the candidate radius), if any."""
    log = Path(run["path"]).parent / "run.log"
    import re
    for line in log.read_text().splitlines() if log.is_file() else []:
        if "candidate radius" in line and "warning" in line:
            m = re.search(r"step (\d+) \(t = ([^ ]+) s\): (\d+) grain pairs", line)
            return f"t = {m[2]} s (step {m[1]}; {m[3]} pairs that step)" if m else line.strip()
    return ""


# ------------------------------------------------------------------------------ shear cell
SHEAR_QUANTITIES = ("velocity_x", "temperature", "solid_fraction", "spin")


def shear_series(run, t_max: float, window: float) -> dict:
    """One shear-cell run cut at t_max: its profile windows (those ending by t_max), their
    near-wall values, and the kinetic energy per grain of its snapshots."""
    from .readback import grain_mass
    p = run["profiles"]
    keep = p["time"] < t_max + 0.5 * window
    edges = p["y_edges"]
    y = 0.5 * (edges[1:] + edges[:-1])
    wall = crit.near_wall_bins(y, float(edges[-1] - edges[0]), float(run["scene"]["grains"]["radius"]))
    snap = run["snapshots"]
    ks = snap["time"] < t_max + 0.5 * window  # the snapshot at t_max falls a few steps after it
    m, j = grain_mass(run, snap["radius"][0])
    ke = 0.5 * (np.sum(m * np.sum(snap["velocity"][ks] ** 2, axis=-1), axis=1) + np.sum(j * snap["spin"][ks] ** 2, axis=1))
    return {"time": p["time"][keep], "y": y, "edges": edges, "wall": wall,
            "profiles": {q: p[q][keep] for q in SHEAR_QUANTITIES},
            "near_wall": {q: crit.near_wall(p[q][keep], wall, q) for q in SHEAR_QUANTITIES},
            "complete": bool(np.all(p["complete"][keep] == 1)), "samples": int(np.sum(p["samples"][keep])),
            "energy_time": snap["time"][ks], "kinetic_energy": ke / len(m)}


def _stack(series, key):
    """[seed, sample] of one per-run series; the runs must share their time grid."""
    rows = [s[key] for s in series]
    n = min(len(r) for r in rows)
    return np.array([r[:n] for r in rows])


def _steady_inputs(by_seed: dict, methods, t_key="time"):
    """The STEADY_SERIES of each method as ensembles [seed, sample], and their time grids."""
    series, grids = {}, {}
    for m in methods:
        runs = list(by_seed[m].values())
        for q in crit.STEADY_SERIES:
            if q == "kinetic_energy":
                series[(m, q)] = _stack(runs, "kinetic_energy")
                grids[(m, q)] = runs[0]["energy_time"][:series[(m, q)].shape[1]]
            else:
                series[(m, q)] = np.array([r["near_wall"][q] for r in runs])
                grids[(m, q)] = runs[0]["time"]
    return series, grids


def _window_mean(s, start, end, window) -> dict:
    """Profiles of one run averaged over the windows that lie in [start, end] (equal-weight: the
    windows hold equal sample counts), their near-wall values, and the mean kinetic energy."""
    sel = (s["time"] > start + 0.5 * window) & (s["time"] < end + 0.5 * window)
    prof = {q: np.mean(s["profiles"][q][sel], axis=0) for q in SHEAR_QUANTITIES}
    ke = s["kinetic_energy"][(s["energy_time"] >= start) & (s["energy_time"] < end + 0.5 * window)]
    return {"profiles": prof, "near_wall": {q: float(crit.near_wall(prof[q], s["wall"], q)) for q in SHEAR_QUANTITIES},
            "kinetic_energy": float(np.mean(ke)), "windows": int(sel.sum())}


def analyse_shear(runs, plan, long_done: bool = True) -> dict:
    """The ensemble: every seed of both methods cut at the plan's shear time; the steady test
    over seeds; per-seed averages over the averaging window and the claims' intervals; and
    the long runs, each tested on its own, with their late level against the window's."""
    methods = ("dcdem", "dem")
    by_seed = {m: {s: shear_series(runs[shear_label(m, s)], plan.shear_time, plan.window) for s in plan.seeds}
               for m in methods}
    series, grids = _steady_inputs(by_seed, methods)
    starts = np.arange(0.0, plan.shear_time - plan.min_window + 1e-9, plan.start_step)
    settle = st.settling(grids, series, starts, plan.min_window)
    start, end, steady = crit.averaging_window(settle.start, plan.shear_time, plan.fallback_average)
    avg = {m: {s: _window_mean(by_seed[m][s], start, end, plan.window) for s in plan.seeds} for m in methods}
    claims = {q: crit.ratio_interval([avg["dcdem"][s]["near_wall"][q] for s in plan.seeds],
                                     [avg["dem"][s]["near_wall"][q] for s in plan.seeds]) for q in crit.LARGER}
    claims["solid_fraction"] = crit.solid_fraction_difference(
        [avg["dcdem"][s]["profiles"]["solid_fraction"] for s in plan.seeds],
        [avg["dem"][s]["profiles"]["solid_fraction"] for s in plan.seeds])
    ens = {}
    for m in methods:
        prof = {q: np.array([avg[m][s]["profiles"][q] for s in plan.seeds]) for q in SHEAR_QUANTITIES}
        n = len(plan.seeds)
        ens[m] = {"mean": {q: np.nanmean(v, axis=0) for q, v in prof.items()},
                  "se": {q: np.nanstd(v, axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(v.shape[1], np.nan)
                         for q, v in prof.items()}}
    first = by_seed["dem"][plan.seeds[0]]
    run0 = runs[shear_label("dcdem", plan.seeds[0])]
    ly = float(first["edges"][-1] - first["edges"][0])
    out = {"plan": plan, "methods": methods, "by_seed": by_seed, "settle": settle, "steady_series": series,
           "steady_grids": grids, "window": {"start": start, "end": end, "steady": steady,
                                             "windows": avg["dem"][plan.seeds[0]]["windows"]},
           "averages": avg, "claims": claims, "ensemble": ens, "y": first["y"], "edges": first["edges"],
           "wall_bins": first["wall"], "grains": int(len(run0["snapshots"]["radius"][0])),
           "radius": float(run0["scene"]["grains"]["radius"]), "dt": run0["dt"],
           "ranks": run0["ranks"], "samples": first["samples"], "complete": all(
               by_seed[m][s]["complete"] for m in methods for s in plan.seeds),
           "solid_fraction_cell": float(np.sum(np.pi * run0["snapshots"]["radius"][0] ** 2)
                                        / (ly * run0["scene"]["domain"]["length_x"])),
           "lost_centre": {s: lost_centre_warning(runs[shear_label("dcdem", s)]) for s in plan.seeds},
           "profile_every": float(run0["scene"]["output"]["profile_every"]),
           "snapshot": {m: _last_snapshot(runs[shear_label(m, plan.seeds[0])], plan.shear_time) for m in methods}}
    out["long"] = analyse_long(runs, plan, out) if long_done else {}
    out["long_pending"] = bool(plan.long_seeds) and not long_done
    return out


def _last_snapshot(run, t):
    from .readback import snapshot_at
    s = snapshot_at(run, t)
    return {k: s[k] for k in ("position", "velocity", "radius")} | {"time": float(s["time"])}


def analyse_long(runs, plan, sh) -> dict:
    """The long runs (plan.long_seeds to plan.long_time), each tested on its own: the earliest
    steady start of its STEADY_SERIES (block errors of one series), its level there against
    its own value over the ensemble's averaging window, and their DCDEM/DEM ratio there."""
    out = {}
    if not plan.long_seeds:
        return out
    for s in plan.long_seeds:
        # a long run stopped early (a SIGTERM; --resume continues it) is tested as far as its
        # last complete profile window (the stop writes the cut-short one, marked incomplete)
        by = {}
        for m in sh["methods"]:
            p = runs[long_label(m, s)]["profiles"]
            by[m] = min(plan.long_time, round(float(p["time"][p["complete"] == 1][-1]) / plan.window) * plan.window)
        reached = min(by.values())
        runs_s = {m: shear_series(runs[long_label(m, s)], by[m], plan.window) for m in sh["methods"]}
        res = {"series": runs_s, "settle": {}, "late": {}, "change": {}, "reached": reached, "reached_by": by,
               "same_bits": {m: _same_start(runs[long_label(m, s)], runs[shear_label(m, s)]) for m in sh["methods"]}}
        for m, r in runs_s.items():
            series = {q: (r["kinetic_energy"] if q == "kinetic_energy" else r["near_wall"][q]) for q in crit.STEADY_SERIES}
            grids = {q: (r["energy_time"] if q == "kinetic_energy" else r["time"]) for q in crit.STEADY_SERIES}
            starts = np.arange(0.0, by[m] - plan.long_min_window + 1e-9, plan.start_step)
            res["settle"][m] = st.settling(grids, series, starts, plan.long_min_window)
        found = [res["settle"][m].start for m in sh["methods"]]
        if all(f is not None for f in found):
            late_start = max(found)
            res["late_start"] = late_start
            for m, r in runs_s.items():
                late = _window_mean(r, late_start, by[m], plan.window)
                here = sh["averages"][m][s]
                res["late"][m] = late
                res["change"][m] = {q: late["near_wall"][q] / here["near_wall"][q] - 1 for q in SHEAR_QUANTITIES} | {
                    "kinetic_energy": late["kinetic_energy"] / here["kinetic_energy"] - 1}
            res["ratio"] = {q: res["late"]["dcdem"]["near_wall"][q] / res["late"]["dem"]["near_wall"][q]
                            for q in crit.LARGER}
        else:
            res["late_start"] = None
            # the last test made: what still drifts at the end of the long run
            res["last"] = {m: res["settle"][m].tests[max(res["settle"][m].tests)] for m in sh["methods"]}
        out[s] = res
    return out


def _same_start(long_run, short_run) -> bool:
    """Whether a long run holds the short run's profiles and snapshots bit for bit over the
    short run's length (a continuation, or an identical run of its own)."""
    a, b = long_run["profiles"], short_run["profiles"]
    n = len(b["time"])
    same = all(np.array_equal(a[k][:n], b[k], equal_nan=True) for k in ("time", *SHEAR_QUANTITIES))
    sa, sb = long_run["snapshots"], short_run["snapshots"]
    m = len(sb["time"])
    return bool(same and all(np.array_equal(sa[k][:m], sb[k]) for k in ("position", "velocity", "spin")))


def shear_label(method: str, seed: int) -> str:
    return f"shear_{method}_s{seed}"


def long_label(method: str, seed: int) -> str:
    """The run of `seed` continued from the ensemble's end to the plan's long time."""
    return f"shear_{method}_s{seed}_long"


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
                  f"({1e3 * c150['summary']['peak_overlap']:.2f} mm; the impact speed is the scene's, docs/model.md §11; the paper gives "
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
        f"approach speed, which the paper does not give (the scene's {v_n:g} m/s was chosen for 'at most 7 points', docs/model.md §11): the "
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
        f"an overlap near the central one's (docs/model.md §4). Its normal is tilted by 2 pi/Np = {360 / 30:.0f} deg, so "
        "its normal force has a tangential part of the size of the friction: the pair's sliding friction drops. "
        "Which neighbour is caught depends on sub-millimetre positions (a knife edge)",
        f"F_n {_pct(ob_v['cases'][30]['peak_fn_difference'])}, |F_t| {_pct(ob_v['cases'][30]['peak_ft_difference'])}")
    ok_soft = c150["peak_fn_difference"] < -0.02 and c300["peak_fn_difference"] < -0.02
    row("Oblique impact (Fig. 9b-c): DCDEM's normal force falls below DEM's as Np grows", "softer at 150, 300",
        ", ".join(f"Np = {n}: {_pct(ob['cases'][n]['peak_fn_difference'])}" for n in OBLIQUE_POINTS)
        + " peak F_n", c300["peak_fn_difference"], ok_soft, "DCDEM peak F_n > 2% below DEM at Np = 150 and 300",
        "" if not c300["lost_centre"] else
        f"at Np = 300 most of the drop is the lost contact centre (docs/model.md §12): the overlap ({1e3 * c300['summary']['peak_overlap']:.2f}"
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
        f"no jumps at this overlap: the scene's approach speed (docs/model.md §11) keeps it ({1e3 * c900['peak_overlap']:.2f} mm) below the "
        f"point spacing at Np = 900 ({1e3 * c900['ds']:.2f} mm) so that the impact measures the stiffness; up to "
        f"{c900['max_points']} points of grain 2 join the contact as it grows, each entering with zero overlap and "
        "zero weight, so the force stays smooth. The paper's speed, and so its overlap, is not given",
        f"{100 * nm_v['cases'][900]['residual']:.1f}% (Np = 300: {100 * nm_v['cases'][300]['residual']:.1f}%)")
    # -- soft impact
    lost = bool(soft["case"]["lost_centre"])
    lost_text = (f"the lost contact centre (docs/model.md §12): the overlap ({1e3 * soft['dcdem']['peak_overlap']:.2f} mm) exceeds the "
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
        ("not a test: the scene's impact speed was chosen to give this arc (docs/model.md §11). " if ok else "")
        + (lost_text.split(":")[0] + " removes the central points from the count" if lost else ""),
        f"counted {100 * soft_v['contact_fraction']:.1f}% at maximum overlap")
    if sh is not None:
        w = sh["window"]
        note = "" if w["steady"] else (
            f"no steady window: the ensemble still drifts over every window of at least {sh['plan'].min_window:g} s "
            f"up to {w['end']:g} s, so this is judged on the transient's last {w['end'] - w['start']:g} s")
        names = {"velocity_x": "stream-wise velocity |V_x|", "temperature": "granular temperature", "spin": "|spin|"}
        for k, name in names.items():
            c = sh["claims"][k]
            verdict = crit.larger(c)
            side = ("above 1" if c["low"] > 1 else "below 1" if c["high"] < 1 else "across 1: undecided")
            row(f"Shear cell: larger {name} near the walls with DCDEM", "DCDEM > DEM",
                f"DCDEM/DEM = {c['mean']:.3f} +- {c['se']:.3f} (standard error over {c['seeds']} seeds; 95% interval "
                f"{c['low']:.3f} to {c['high']:.3f}, {side}; seeds {min(c['ratios']):.3f} to {max(c['ratios']):.3f})",
                c["mean"], verdict,
                f"95% interval of the mean ratio over seeds above 1 (window {w['start']:g}-{w['end']:g} s, bins within "
                f"{crit.NEAR_WALL_DIAMETERS:g} diameters of a wall)", note)
        sf = sh["claims"]["solid_fraction"]
        row("Shear cell: minor effect on the volume fraction", "minor",
            f"mean |difference| of the seed-mean profiles {100 * sf['value']:.1f}% of the mean fraction "
            f"{sf['mean_fraction']:.3f} (95% bootstrap interval over {sf['seeds']} seeds {100 * sf['low']:.1f}% to "
            f"{100 * sf['high']:.1f}%)", sf["value"], crit.minor(sf),
            f"upper end of the 95% interval < {100 * crit.MINOR_FRACTION:g}% of the mean fraction", note)
    return rows


def _pct(x) -> str:
    return f"{100 * x:+.1f}%"


