"""What the rheology study takes from each run, and from all of them.

Per run (read back from its HDF5 file: the stress recorder's windows, the profiles' solid
fraction, the walls' samples):
- per averaging window, the bulk values: the bins whose centre lies at least
  BULK_DIAMETERS mean diameters from the bottom wall line and from the top wall's mean height
  over the window (with Lees-Edwards, every bin). P and tau are the bins' mean pressure and
  shear stress, mu = tau / P; the shear rate is the least-squares slope of the bins' mean
  velocity over y; I = gamma_dot d sqrt(rho / P); phi, Z, Z without rattlers, the sliding
  share and the antisymmetric stress over P are the bins' means. With Lees-Edwards (the
  barostat) the stress recorder's bins follow the cell's height, so P and phi are the pack's
  (phi from the stress recorder's bins; the profiles' bins stay at the start's height), the
  shear rate is the imposed one (its mean over the cell, exactly) and phi_cell the grains'
  area over the cell's mean area in the window;
- the walls' stresses per window (rough walls: the force on their glued grains): the top
  wall's mean normal stress over the imposed P, and the walls' shear over normal stress
  (their mu, which a steady plane shear's uniform shear stress makes the bulk's);
- the steady test (rheology_criteria, analysis/steady.settling) on mu, phi and P, and every
  quantity's block-average mean and error over the steady window;
- the steady velocity profile (bins' velocity over the wall speed difference) and the share of
  the wall speed difference that the bulk's shear rate accounts for (1: uniform shear; small:
  the shear is localised at the walls).
Over runs: one series per (set-up, method, friction, stiffness); the fits mu(I) and phi(I)
of each series with enough steady points; the comparisons at equal target I.
"""
from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np

from ..analysis import steady
from ..analysis.rheology import fit_mu_i, fit_phi_i, shear_band
from . import rheology_criteria as crit

QUANTITIES = ("mu", "phi", "phi_cell", "pressure", "inertial", "coordination", "coordination_2", "sliding", "antisymmetric_over_p",
              "shear_fraction", "wall_p_ratio", "wall_mu")


def read(path: Path) -> dict:
    """The arrays the study uses from one run file."""
    import tomllib
    out = {}
    with h5py.File(path, "r") as f:
        s = f["observables/stress"]
        out["time"] = s["pressure/time"][()]
        for q in ("pressure", "shear_stress", "antisymmetric", "velocity_x", "coordination", "coordination_2",
                  "sliding_fraction"):
            out[q] = s[q]["value"][()]
        out["complete"] = s["complete/value"][()]
        out["edges"] = s["y_edges"][()]
        out["diameter"] = float(s.attrs["mean_diameter"])
        out["rho"] = float(s.attrs["areal_density"])
        out["phi"] = f["observables/profiles/solid_fraction/value"][()]
        # the stress recorder's bins (they follow a barostat's cell; not in files from before they did)
        out["phi_stress"] = s["solid_fraction/value"][()] if "solid_fraction" in s else None
        out["cell_height"] = s["cell_height/value"][()] if "cell_height" in s else None
        out["length_x"] = float(s.attrs["length_x"])
        radius = f["particles/grains/radius/value"][0]
        n = int(tomllib.loads(f["parameters"].attrs["scene_toml"])["grains"]["count"])
        out["grain_area"] = float(np.sum(np.pi * radius[:n] ** 2))  # the free grains (wall grains come last)
        if "observables/wall_stress" in f:
            w = f["observables/wall_stress"]
            out["wall_time"] = w["height/time"][()]
            out["wall_height"] = w["height/value"][()]
            out["wall_vx"] = w["velocity_x/value"][()]
            out["wall_normal"] = w["normal_stress/value"][()]
            out["wall_shear"] = w["shear_stress/value"][()]
            out["wall_force"] = w["force/value"][()]
            out["wall_force_free"] = w["force_free_side/value"][()] if "force_free_side" in w else None
            out["wall_vy"] = w["velocity_y/value"][()]
        e = f["observables/energy"].attrs if "observables/energy" in f else {}
        out["energy_error"] = float(e.get("relative_error", float("nan")))
        out["energy_scale"] = float(e.get("scale", float("nan")))
        out["scene"] = tomllib.loads(f["parameters"].attrs["scene_toml"])
    return out


def windows(data: dict) -> dict:
    """Per complete window: the bulk values (QUANTITIES) and the bins' velocity profile."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a window with no bulk yet: NaN, dropped by the steady test
        return _windows(data)


def _windows(data: dict) -> dict:
    keep = data["complete"] == 1
    t = data["time"][keep]
    edges = data["edges"]
    y = 0.5 * (edges[1:] + edges[:-1])
    d = data["diameter"]
    walls = "wall_time" in data
    le_height = data["cell_height"] is not None and not walls  # the bins follow the barostat's cell
    out = {q: [] for q in QUANTITIES}
    out["time"], out["height"], out["velocity"], out["dv"] = t, [], [], []
    prev = -np.inf
    rows = np.flatnonzero(keep)
    for k, tk in zip(rows, t):
        if walls:
            sel = (data["wall_time"] > prev) & (data["wall_time"] <= tk + 1e-12)
            top = float(data["wall_height"][sel, 1].mean())
            bottom = float(data["wall_height"][sel, 0].mean())
            dv = float(np.mean(data["wall_vx"][sel, 1] - data["wall_vx"][sel, 0]))
            bulk = (y >= bottom + crit.BULK_DIAMETERS * d) & (y <= top - crit.BULK_DIAMETERS * d)
            normal, shear = data["wall_normal"][sel], data["wall_shear"][sel]
            p_wall = float(data["scene"]["domain"]["wall_pressure"])
            wall_p_ratio = float(normal[:, 1].mean()) / p_wall
            # both walls' |tau| over their sigma_n, pooled (their shear stresses have opposite signs in the
            # walls' convention; in a collisional window one wall can go untouched: 0 / 0 only if both do)
            load = float(normal.mean(0).sum()) if len(normal) else 0.0
            wall_mu = float(np.abs(shear.mean(0)).sum()) / load if load > 0 else float("nan")
        else:  # Lees-Edwards: every bin is bulk
            top, bottom = float(edges[-1]), float(edges[0])
            dv = float("nan")
            bulk = np.ones(len(y), bool)
            wall_p_ratio = wall_mu = float("nan")
            if le_height:  # the window's mean cell height: the bins span it
                top = float(edges[0] + data["cell_height"][k])
        prev = tk
        with np.errstate(invalid="ignore", divide="ignore"):
            p = float(np.nanmean(data["pressure"][k, bulk])) if bulk.any() else float("nan")
            tau = float(np.nanmean(data["shear_stress"][k, bulk])) if bulk.any() else float("nan")
        if not p > 0:  # no bulk yet (the top wall still falling onto a loose pack)
            p = tau = float("nan")
        v = data["velocity_x"][k]
        ok = bulk & np.isfinite(v)
        rate = float(np.polyfit(y[ok], v[ok], 1)[0]) if ok.sum() >= 2 else float("nan")
        out["mu"].append(tau / p)
        out["pressure"].append(p)
        if walls:
            out["inertial"].append(abs(rate) * d * math.sqrt(data["rho"] / p) if p > 0 else float("nan"))
        elif le_height:
            # Lees-Edwards: the imposed rate (the cell's mean shear rate, exactly) at the bins' P
            dom = data["scene"]["domain"]
            out["inertial"].append(abs(dom["shear_rate"]) * d * math.sqrt(data["rho"] / p) if p > 0 else float("nan"))
        else:
            # a file from before the bins followed the cell: the imposed rate at the barostat's target
            # (its absolute stresses are off by the height's change; tau / P, a ratio, is kept)
            dom = data["scene"]["domain"]
            out["inertial"].append(abs(dom["shear_rate"]) * d * math.sqrt(data["rho"] / dom["barostat_pressure"]))
        # the profiles' bins are fixed at the start's height: under the Lees-Edwards barostat phi
        # comes from the stress recorder's bins, which follow the cell (when the file has them)
        if walls:
            out["phi"].append(float(np.nanmean(data["phi"][k, bulk])))
        else:
            out["phi"].append(float(np.nanmean(data["phi_stress"][k])) if le_height else float("nan"))
        out["wall_p_ratio"].append(wall_p_ratio)
        out["wall_mu"].append(wall_mu)
        out["coordination"].append(float(np.nanmean(data["coordination"][k, bulk])))
        out["coordination_2"].append(float(np.nanmean(data["coordination_2"][k, bulk])))
        out["sliding"].append(float(np.nanmean(data["sliding_fraction"][k, bulk])))
        out["antisymmetric_over_p"].append(float(np.nanmean(data["antisymmetric"][k, bulk])) / p)
        out["shear_fraction"].append(rate * (top - bottom) / dv if walls and dv else float("nan"))
        out["height"].append(top - bottom)
        out["phi_cell"].append(data["grain_area"] / (data["length_x"] * (top - bottom)) if walls or le_height
                               else float("nan"))
        if walls:
            out["velocity"].append(v / dv if dv else v)
        else:  # over the seam's velocity jump gamma_dot L_y, the walls' V
            jump = abs(data["scene"]["domain"]["shear_rate"]) * (top - bottom)
            out["velocity"].append(v / jump)
        out["dv"].append(dv)
    for q in QUANTITIES + ("height", "dv"):
        out[q] = np.asarray(out[q], float)
    out["velocity"] = np.asarray(out["velocity"], float)
    out["y"] = y
    out["walls"] = walls
    out["y_fraction"] = (y - edges[0]) / (edges[-1] - edges[0])  # of the bins' span (a barostat's cell: of L_y(t))
    return out


def analyse_run(path: Path, plan, case) -> dict:
    """Windows, the steady test and the steady means of one run."""
    data = read(path)
    w = windows(data)
    rate = shear_rate(plan, case, data)
    t = w["time"]
    res = {"case": case, "windows": w, "rate": rate, "strain": t * rate, "diameter": data["diameter"],
           "energy_error": data["energy_error"]}
    # a set-up that does not measure a series (Lees-Edwards: no wall lines, phi_cell) is tested on the others
    series = {q: w[q] for q in crit.STEADY_SERIES if np.isfinite(w[q]).any()}
    from .rheology import settle_time
    t_settle = settle_time(plan, case)
    res["settle_time"] = t_settle
    res["wall_x_imbalance"] = wall_x_imbalance(data, t_settle)
    res["wall_sides_work"] = wall_sides_work(data)
    res["strain"] = (t - t_settle) * rate  # strain of shear after the settling time (the walls move from t = 0)
    starts = t_settle + np.arange(0.0, plan.run_strain(case.inertial), plan.start_step) / rate
    res["settle"] = None
    res["steady"] = False
    # candidate starts only where every later window has finite values (a bulk)
    bad = np.flatnonzero(~np.all([np.isfinite(v) for v in series.values()], axis=0))
    first = t[bad[-1] + 1] if len(bad) and bad[-1] + 1 < len(t) else (t[0] if not len(bad) else np.inf)
    starts = starts[starts >= first - 0.5 * plan.window / rate]
    # a start needs at least STEADY_BLOCKS windows after it (one block each at the least)
    starts = np.array([s0 for s0 in starts if np.count_nonzero(t >= s0 - 1e-12) >= crit.STEADY_BLOCKS])
    if len(t) >= crit.STEADY_BLOCKS and len(starts):
        keep = t >= starts[0] - 1e-12
        settle = steady.settling(t[keep], {q: v[keep] for q, v in series.items()}, starts, plan.min_window / rate,
                                 crit.STEADY_BLOCKS, halves=True)
        res["settle"] = settle
        res["steady"] = settle.start is not None
    if res["steady"]:
        start = res["settle"].start
        res["steady_start_strain"] = (start - t_settle) * rate
        res["means"] = {}
        for q in QUANTITIES:
            x = w[q]
            keep = t >= start
            if q in ("wall_p_ratio", "wall_mu"):  # a window without wall contacts carries no wall value
                keep = keep & np.isfinite(x)
                usable = np.count_nonzero(keep) >= crit.STEADY_BLOCKS
            else:
                usable = bool(np.isfinite(x[keep]).all())
            if usable:
                dr = steady.drift(t[keep], x[keep], start, crit.STEADY_BLOCKS)
                res["means"][q] = (dr.mean, dr.error)
            else:
                res["means"][q] = (float("nan"), float("nan"))
        sel = t >= start
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # bins above the top wall: empty, NaN
            h = float(np.mean(w["height"][sel]))
            y = w["y"] if w["walls"] else w["y_fraction"] * h  # the bins follow a barostat's cell
            res["profile"] = (y, np.nanmean(w["velocity"][sel], axis=0), h)
        y, v, h = res["profile"]
        res["band"] = shear_band(y / h, v, res["diameter"] / h)
    return res


def wall_x_imbalance(data: dict, since: float) -> float:
    """The two walls' mean x forces after `since`, summed, over their mean magnitude: zero
    (within the flow's momentum change) when every contact's two sides are equal and
    opposite, as for DEM; the force the free grains receive from the walls is then the
    walls' reaction, whose work the energy ledger books."""
    if "wall_force" not in data:
        return float("nan")
    sel = data["wall_time"] > since
    if not sel.any():
        return float("nan")
    fx = data["wall_force"][sel, :, 0].mean(0)
    return float(fx.sum() / (0.5 * np.abs(fx).sum())) if np.abs(fx).sum() > 0 else float("nan")


def wall_sides_work(data: dict) -> float:
    """The work the energy ledger's wall term misses when a contact's two sides differ: the
    ledger books the walls' work from the force on the glued grains, F_glued . v_wall, the free
    grains receive minus force_free_side; the difference (F_glued - F_free_side) . v_wall,
    its mean over the samples times the run's duration, over the ledger's energy scale (the
    relative error's denominator). NaN without the free side (DEM: zero)."""
    if data.get("wall_force_free") is None or not math.isfinite(data.get("energy_scale", float("nan"))):
        return float("nan")
    diff = data["wall_force"] - data["wall_force_free"]  # (samples, walls, 2)
    power = diff[:, :, 0] * data["wall_vx"] + diff[:, :, 1] * data["wall_vy"]
    t = data["wall_time"]
    return float(power.sum(1).mean() * t[-1] / data["energy_scale"])


def shear_rate(plan, case, data) -> float:
    """The imposed (nominal) shear rate of the run: from its scene (the wall speeds over the
    expected height, or the Lees-Edwards rate)."""
    from ..analysis.rheology import shear_rate_for
    from .rheology import MEAN_R, RHO
    return shear_rate_for(case.inertial, 2 * MEAN_R, RHO, case.pressure)


def analyse_all(plan, manifest, runs_dir: Path) -> dict:
    """Every finished run of the manifest, the series, the fits and the comparisons."""
    from .rheology import Case
    runs, failed = {}, {}
    for label, entry in manifest["runs"].items():
        case = Case(**entry["case"])
        path = runs_dir / label / f"{entry['scene_name']}.h5"
        if entry.get("failed"):
            failed[label] = {"case": case, "why": entry["failed"]}
        elif path.is_file():
            runs[label] = analyse_run(path, plan, case)
    groups = {}
    for label, r in runs.items():
        groups.setdefault(r["case"].group, []).append(label)
    series = {}
    for g, labels in groups.items():
        labels = sorted(labels, key=lambda lab: runs[lab]["case"].inertial)
        s = {"labels": labels, "case": runs[labels[0]]["case"]}
        ok = [lab for lab in labels if runs[lab]["steady"]]
        s["steady_labels"] = ok
        for q in QUANTITIES:
            s[q] = np.array([runs[lab]["means"][q][0] for lab in ok])
            s[q + "_err"] = np.array([runs[lab]["means"][q][1] for lab in ok])
        s["fit_mu"] = s["fit_phi"] = None
        good = np.isfinite(s["inertial"]) & (s["inertial"] > 0) & (s["mu_err"] > 0)
        if good.sum() >= 4:
            try:
                s["fit_mu"] = fit_mu_i(s["inertial"][good], s["mu"][good], s["mu_err"][good])
            except (ValueError, np.linalg.LinAlgError) as e:
                s["fit_mu_error"] = str(e)
        lin = good & (s["inertial"] <= crit.REFERENCE_MAX_I) & (s["phi_err"] > 0)
        if lin.sum() >= 3:
            s["fit_phi"] = fit_phi_i(s["inertial"][lin], s["phi"][lin], s["phi_err"][lin])
        series[g] = s
    # the published comparison: the plane shear, DEM, mu_p = 0.4, kappa = 1e3 series
    ref_group = next((g for g, s in series.items() if s["case"].setup == "plane_shear" and s["case"].method == "dem"
                      and s["case"].mu == 0.4 and s["case"].kappa == 1e3), None)
    published = {}
    if ref_group is not None:
        s = series[ref_group]
        published["mu"] = crit.against_reference(s["inertial"], s["mu"], s["mu_err"], "mu")
        published["phi"] = crit.against_reference(s["inertial"], s["phi"], s["phi_err"], "phi")
    comparisons = compare(runs)
    return {"runs": runs, "failed": failed, "series": series, "published": published, "reference_group": ref_group,
            "comparisons": comparisons}


def compare(runs: dict) -> list:
    """Pairs at the same target I: DCDEM against DEM (same set-up, friction, stiffness), a
    stiffness against kappa = 1e3 (DEM), Lees-Edwards against the plane shear (DEM)."""
    by_key = {}
    for lab, r in runs.items():
        c = r["case"]
        by_key[(c.setup, c.method, c.points, c.mu, c.kappa, c.inertial)] = lab
    out = []

    def add(kind, a, b):
        ra, rb = runs[a], runs[b]
        row = {"kind": kind, "a": a, "b": b, "inertial": ra["case"].inertial, "kappa": ra["case"].kappa}
        if ra["steady"] and rb["steady"]:
            for q in ("mu", "phi", "coordination", "antisymmetric_over_p"):
                row[q] = crit.difference(*ra["means"][q], *rb["means"][q])
            row["measured_inertial"] = crit.difference(*ra["means"]["inertial"], *rb["means"]["inertial"])
        else:
            row["not_steady"] = [x for x in (a, b) if not runs[x]["steady"]]
        out.append(row)

    for (setup, method, points, mu, kappa, i), lab in sorted(by_key.items(), key=lambda kv: kv[1]):
        if method == "dcdem":
            dem = by_key.get((setup, "dem", 0, mu, kappa, i))
            if dem:
                add(f"DCDEM Np={points} - DEM", lab, dem)
        elif kappa != 1e3 and setup == "plane_shear":
            base = by_key.get((setup, "dem", 0, mu, 1e3, i))
            if base:
                add(f"kappa={kappa:.0e} - kappa=1e3 (DEM)", lab, base)
        elif setup == "lees_edwards":
            base = by_key.get(("plane_shear", "dem", 0, mu, kappa, i))
            if base:
                add("Lees-Edwards - plane shear (DEM)", lab, base)
    return out
