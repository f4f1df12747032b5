"""The markdown report of the paper study. Every number in it comes from the runs listed at
its end (the same invocation of the study); statements that depend on a number are made
from that number, not written in advance."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .paper import NEAR_WALL_DIAMETERS, PLANS, VARIANT_NAME


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _pct(x) -> str:
    return f"{100 * x:+.1f}%"


def _speed(runs, manifest, label) -> float:
    """Simulated seconds per wall-clock second of a shear-cell run."""
    return runs[label]["profiles"]["time"][-1] / manifest["runs"][label]["wall"]


def _full_estimate(runs, manifest) -> float:
    """Wall time of the full plan, at the speeds of this run."""
    t = PLANS["full"].shear_time
    impacts = sum(e["wall"] for lab, e in manifest["runs"].items() if not lab.startswith("shear"))
    return impacts + sum(t / _speed(runs, manifest, lab) for lab in ("shear_dcdem", "shear_dem"))


def _restitution(e) -> str:
    return f"{e:.4f}" if np.isfinite(e) else "contact not over at t_end"


def _fig(figures, key, caption) -> str:
    return f"![{caption}]({figures[key]})\n\n*{caption}*"


def _scene_line(run) -> str:
    s = run["scene"]
    c, i = s["contact"], s["initial"]
    return (f"R = {i['radii'][0] * 1e3:g} mm, rho = {s['grains']['density']:g} kg/m^3, k_n = {c['k_n'] / 1e6:g} MN/m, "
            f"e_n = {c['e_n']:g}, mu = {c['mu']:g}, theta = {i['impact_angle']:g} deg, normal approach speed "
            f"{i['normal_speed']:g} m/s, {s['time']['steps_per_collision']:g} steps per collision "
            f"(dt = {run['dt']:.3g} s), t_end = {s['time']['t_end'] * 1e3:g} ms, DCDEM weight exponent "
            f"q = {s['dcdem']['weight_exponent']:g}, overlap measure '{s['dcdem']['overlap_measure']}'")


def write(out: Path, manifest, plan, ob, nm, soft, sh, var, claim_rows, figures, csvs, runs) -> Path:
    m = manifest["machine"]
    n_yes = sum(r["agree"] == "yes" for r in claim_rows)
    full = plan.name == "full"
    wall = manifest.get("wall", float("nan"))
    parts = [f"# Does pdcdem reproduce the paper?\n",
             "Cummins & Cleary, *Using distributed contacts in DEM to model shear flows*: the oblique, normal and "
             "soft impacts and the shear cell, DEM against DCDEM. Generated; do not edit: rerun the command.\n",
             _table(("", ""), [
                 ("command", f"`{manifest['command']}`"),
                 ("runs made", f"{manifest['started']} to {manifest.get('finished', '?')} "
                               f"({wall / 60:.1f} min: the sum of the runs' wall times"
                               + (f"; interrupted and continued with --resume on {', '.join(manifest['resumed'])}"
                                  if manifest.get("resumed") else "") + ")"),
                 ("machine", f"{m['cores']} cores ({m['cpu']}), {m['system']}, Python {m['python']}; load average "
                             f"{m['load_average']:.1f} at the start (other work on the machine slows the runs)"),
                 ("code", f"pdcdem {m['pdcdem']}, commit {m['commit']}"
                          + (f"; this report re-made from those runs on {manifest['remade']}" if manifest.get("remade") else "")),
                 ("plan", f"**{plan.name}**: {plan.note}"),
                 ("impacts", "to the scene's t_end at 200 steps per collision (the same in every plan)"),
                 ("shear cell", f"{sh['dcdem']['t_end']:.4g} s of simulated time each for DCDEM and DEM on "
                                f"{sh['dcdem']['ranks']} rank{'s' * (sh['dcdem']['ranks'] > 1)} each, profiles "
                                f"averaged over the last {plan.average:g} s "
                                f"({sh['dcdem']['windows']} windows of {plan.window:g} s)" if sh else "not run"),
             ]), ""]
    if not full:
        parts.append(f"> **This is the {plan.name} run.** The impact results are complete, but the shear cell ran "
                     f"only {plan.shear_time:g} s of the paper's 400 s, so its profiles describe the start of the "
                     "transient, not the paper's steady state, and its claims below are judged on that. The full "
                     "run is `python -m pdcdem study paper` (see *Reproducing*).\n")
    parts += [f"## The paper's claims\n",
              f"{n_yes} of {len(claim_rows)} agree. The criterion of each row is fixed in the code "
              "(`pdcdem/studies/paper.py: claims`) before the numbers are seen; no parameter is tuned per case "
              "(all come from the built-in scenes and SPEC; the study sets only the method, Np and the run "
              "lengths).\n",
              _table(("claim", "paper", "ours", "agree", "criterion", "why / note", f"with {VARIANT_NAME}"),
                     [(r["claim"], r["paper"], r["ours"], f"**{r['agree']}**", r["criterion"], r["why"], r["variant"])
                      for r in claim_rows]), "",
              f"The last column repeats each impact with the one scene key `dcdem.{VARIANT_NAME}` changed "
              "(SPEC 3.9: the candidate radius grows with the pair's overlap, so the centre of a deep contact keeps "
              "its partner points). It is not used for the verdicts: it shows which of them depend on that choice.\n"]

    # ---- oblique
    dem = ob["dem"]
    parts += ["## Oblique impact, theta = 10 deg (Figs. 5-9)\n",
              f"Scene `oblique_impact`: {_scene_line(runs['oblique_dem'])}. Forces are those on grain 2, split "
              "along the line of centres (F_n > 0 pushes the grains apart).\n",
              _table(("", "peak F_n (N)", "vs DEM", "peak abs F_t (N)", "vs DEM", "restitution", "max points in contact",
                      "at max overlap: positive overlap / participation / inside other disk", "momentum error"),
                     [("DEM", f"{dem['peak_normal_force']:.0f}", "", f"{dem['peak_tangential_force']:.0f}", "",
                       _restitution(dem["restitution"]), "", "", f"{dem['momentum_error']:.1e}")] +
                     [(f"DCDEM Np = {n}", f"{c['summary']['peak_normal_force']:.0f}", _pct(c["peak_fn_difference"]),
                       f"{c['summary']['peak_tangential_force']:.0f}", _pct(c["peak_ft_difference"]),
                       _restitution(c["summary"]["restitution"]), int(c["summary"]["max_points_in_contact"]),
                       f"{c['at_peak']['positive_overlap']} / {c['at_peak']['participation']:.2f} / "
                       f"{c['at_peak']['geometric']}", f"{c['summary']['momentum_error']:.1e}")
                      for n, c in ob["cases"].items()]), "",
              "Three counts of grain 2's points in contact, at the time of maximum overlap: every point with a "
              "positive overlap against some partner point (what the code counts each step, and the column "
              "'max points in contact'), the participation number (sum alpha)^2 / sum alpha^2 of the point "
              "weights (how many points carry the pair force), and the points that lie inside grain 1's disk "
              "(the geometry of the overlap alone). The weights of the contacting points, over the largest, by "
              "angle:\n"]
    for n, c in ob["cases"].items():
        p = c["at_peak"]
        parts.append(f"- Np = {n} (t = {1e3 * p['time']:.3f} ms): " + ", ".join(
            f"{w:.2g}" + (f" (**{1e3 * g:.2f} mm outside** grain 1)" if g > 0 else "")
            for w, g in zip(p["weights"], p["gaps"])))
    st = ob["dem_stick"]
    parts += ["",
              (f"DEM's three phases (Fig. 9): sliding until F_n = {st['fn_start']:.0f} N, F_t = {st['ft_start']:.0f} N, "
               f"then sticking while the contact unloads and F_t changes sign, sliding again from F_n = "
               f"{st['fn_end']:.0f} N (F_t = {st['ft_end']:.0f} N). The paper: 10000 N, -1000 N and 6000 N. "
               if st else "DEM shows no stick phase. ") +
              "In DCDEM the pair force is a weighted mean of point forces, each along its own point's normal and "
              "capped by its own Coulomb limit, so the pair's |F_t|/F_n need not reach mu while the points slide "
              "(at half the peak F_n: " + ", ".join(f"Np = {n}: {c['sliding_ratio']:.3f}" for n, c in ob["cases"].items())
              + f"; DEM {ob['dem_sliding_ratio']:.3f}). Its turn (most negative F_t) is at " + ", ".join(
                  f"Np = {n}: F_n = {c['turn']['fn']:.0f} N, F_t = {c['turn']['ft']:.0f} N"
                  for n, c in ob["cases"].items()) + f" (DEM: {ob['dem_turn']['fn']:.0f} N, {ob['dem_turn']['ft']:.0f} N).\n",
              _fig(figures, "fn_ft", "Fig. 9: F_n against F_t on grain 2, DCDEM (red) and DEM (green)."), "",
              _fig(figures, "points_in_contact", "Points of grain 2 with a positive overlap, over time."), "",
              _fig(figures, "surface_map", "Fig. 7: point forces along the contacting surfaces, Np = 150."), "",
              _fig(figures, "surface_angle", "Fig. 8: force at the contacting points of grain 2 against their angle; "
                   "DEM's force drawn constant over its contact line."), "",
              _fig(figures, "positions", "Figs. 5-6: the grains at 5 and 8 ms (the radius line marks each grain's "
                   "angle; dots: surface points)."), ""]

    lost = [n for n, c in ob["cases"].items() if c["lost_centre"]]
    if lost:
        parts += [f"At Np = {', '.join(map(str, lost))} the run warned (SPEC 3.9) that the pair's overlap exceeded "
                  "the candidate radius ds: the central points of the contact lose their partner points and drop out "
                  "of the pair force. With the variant the peak normal force differs from DEM's by " + ", ".join(
                      f"{_pct(var[0]['cases'][n]['peak_fn_difference'])} at Np = {n}" for n in var[0]["cases"]) + ".\n"]

    # ---- normal
    parts += ["## Normal impact, theta = 0 (Fig. 10)\n",
              f"Scene `normal_impact`: {_scene_line(runs['normal_dem'])}. Effective stiffness: the least-squares "
              "slope of F_n against the overlap (R_A + R_B - distance) through the origin, over the contact; "
              "also F_n/overlap at the peak. 'Departure': the largest |F_n - k_eff overlap| over the peak force.\n",
              _table(("", "k_eff/k_n (fit)", "k_eff/k_n (at peak)", "departure from the line", "peak overlap / ds"),
                     [("DEM", f"{nm['dem']['fit']:.4f}", f"{nm['dem']['peak']:.4f}", f"{100 * nm['dem']['residual']:.2f}%", "")]
                     + [(f"DCDEM Np = {n}", f"{c['fit']:.4f}", f"{c['peak']:.4f}", f"{100 * c['residual']:.2f}%",
                         f"{c['peak_overlap'] / c['ds']:.2f}") for n, c in nm["cases"].items()]), "",
              _fig(figures, "normal", "Fig. 10: normal force against overlap."), "",
              "The largest departure from the line is at Np = " + max(nm["cases"], key=lambda n: nm["cases"][n]["residual"]).__str__()
              + " (" + ", ".join(f"Np = {n}: {100 * c['residual']:.2f}%" for n, c in nm["cases"].items())
              + "); the paper sees small jumps at Np = 900 and a linear law up to Np = 300.\n"]

    # ---- soft
    sd, sc = soft["dem"], soft["dcdem"]
    parts += ["## Soft oblique impact, theta = 20 deg, k_n = 0.5 MN/m (Fig. 14)\n",
              f"Scene `soft_oblique_impact`: {_scene_line(runs['soft_dem'])}, DCDEM Np = {soft['points']}.\n",
              _table(("", "DEM", "DCDEM", "difference"),
                     [(k.replace("_", " "), f"{sd[k]:.4g}", f"{sc[k]:.4g}", _pct(sc[k] / sd[k] - 1) if sd[k] else "")
                      for k in ("peak_normal_force", "peak_tangential_force", "peak_overlap", "contact_duration",
                                "restitution", "tangential_velocity_change", "spin_2")]), "",
              f"Largest |F_n(DCDEM) - F_n(DEM)| over the trace: {100 * soft['max_fn_gap']:.1f}% of DEM's peak. "
              f"At maximum overlap {100 * soft['arc_fraction']:.1f}% of grain 2's perimeter lies inside grain 1 "
              f"(DEM: {100 * soft['dem_arc_fraction']:.1f}% at its maximum overlap); the code counts "
              f"{soft['at_peak']['positive_overlap']} of its {soft['points']} points in contact "
              f"({100 * soft['contact_fraction']:.1f}%; participation {soft['at_peak']['participation']:.1f} points), "
              f"at most {soft['case']['max_points']} during the impact. "
              + (f"The run warned that the overlap exceeded the candidate radius ds (SPEC 3.9): at maximum overlap the "
                 "central points have no partner within ds, drop out, and the contact is carried by its two rims "
                 "(right panel), which is why the count falls at the peak and the normal force is low. "
                 if soft["case"]["lost_centre"] else "")
              + f"With the variant ({VARIANT_NAME}): peak F_n {_pct(var[2]['peak_fn_difference'])}, peak |F_t| "
              f"{_pct(var[2]['peak_ft_difference'])}, {var[2]['case']['max_points']} points at most.\n",
              _fig(figures, "soft", "Fig. 14: F_n(t), F_t(t), and the DCDEM grains at maximum overlap."), ""]

    # ---- shear
    if sh is not None:
        d = sh["dcdem"]
        parts += ["## Shear cell, DEM and DCDEM (Figs. 12-13)\n",
                  f"Scene `shear_cell`: {d['grains']} grains, R = {runs['shear_dem']['scene']['grains']['radius']:g} m "
                  f"(solid fraction {d['solid_fraction_cell']:.3f}, not the paper's 0.5: SPEC 6), walls at -0.5 and "
                  f"+0.5 m/s, e_n = 0.8, mu = 0.5, k_n = 0.5 MN/m, dt = {d['dt']:.3g} s (15 steps per collision), "
                  f"{d['ranks']} MPI rank{'s' * (d['ranks'] > 1)} each, start from the linear velocity profile. "
                  f"Each run: {d['t_end']:.4g} s "
                  f"(the paper: 400 s). Profiles: {len(d['y'])} bins, a sample every "
                  f"{runs['shear_dem']['scene']['output']['profile_every']:g} s, written every {plan.window:g} s; "
                  f"shown: the mean of the {d['windows']} windows in the last {plan.average:g} s "
                  f"({sum(d['samples'])} samples; windows complete: {d['complete']}).\n",
                  (f"The DCDEM run warned that pair overlaps exceeded the candidate radius ds (SPEC 3.9), first at "
                   f"{d['lost_centre']}: in such contacts the central points drop out of the pair force.\n"
                   if d["lost_centre"] else "No pair in the DCDEM run overlapped by more than the candidate radius ds "
                   "(the run would have warned, SPEC 3.9).\n"),
                  "**Steady?** Largest change of each profile from the first to the second half of the averaging "
                  "period, over the profile's largest magnitude (steady: below 10%):\n",
                  _table(("", "V_x", "temperature", "solid fraction", "spin"),
                         [(name, *(f"{100 * sh[k]['steady'][q]:.1f}%" for q in
                                   ("velocity_x", "temperature", "solid_fraction", "spin")))
                          for k, name in (("dcdem", "DCDEM"), ("dem", "DEM"))]), "",
                  f"Near the walls (the bins within {NEAR_WALL_DIAMETERS:g} grain diameters of either wall; |V_x| and "
                  "|spin| because they change sign between the walls), mean over the period and its two halves:\n",
                  _table(("", "DCDEM (first / second half)", "DEM (first / second half)", "DCDEM/DEM"),
                         [(q.replace("_", " "), f"{c['dcdem']['mean']:.4g} ({c['dcdem']['first']:.4g} / "
                           f"{c['dcdem']['second']:.4g})", f"{c['dem']['mean']:.4g} ({c['dem']['first']:.4g} / "
                           f"{c['dem']['second']:.4g})", f"{c['ratio']:.3f}")
                          for q, c in ((q, sh["claims"][q]) for q in ("velocity_x", "temperature", "spin"))]), "",
                  _fig(figures, "shear_snapshot", "Fig. 12: the grains at the end of the run, coloured by V_x."), "",
                  _fig(figures, "profiles", "Fig. 13: time-averaged profiles, DCDEM (left) and DEM (right), with "
                       "the two halves of the averaging period."), "",
                  _fig(figures, "profiles_overlay", "DCDEM and DEM profiles on the same axes."), "",
                  _fig(figures, "steady", "Approach to steady state: kinetic energy (from the snapshots) and the "
                       "near-wall values of each written profile window."), ""]

    # ---- runs and reproduction
    parts += ["## Runs\n",
              "Each run is a `pdcdem run` command; its HDF5 file (in the study's run folder) holds the traces, "
              "snapshots and profiles this report reads. `_peak` runs repeat a DCDEM impact with the surface "
              "forces saved at the time of maximum overlap found by the first run.\n",
              _table(("run", "command", "wall (s)"),
                     [(lab, f"`{e['command']}`" + (f" (stopped by a SIGTERM and continued from its checkpoint with "
                                                   f"`--restart`: {e['segments']} segments)" if e.get("segments", 1) > 1
                                                   else ""), f"{e['wall']:.1f}")
                      for lab, e in manifest["runs"].items()]), "",
              "## Reproducing\n",
              f"- `python -m pdcdem study paper --quick` (`./run paper --quick`): the impacts and "
              f"{PLANS['quick'].shear_time:g} s of each shear cell, a few minutes on 2 cores "
              + (f"(this run: {wall / 60:.1f} min)" if not full else "") + "; a test "
              "(`tests/test_study_paper.py`) runs it and checks that the numbers are finite and the CSVs parse.",
              f"- `python -m pdcdem study paper` (`./run paper`): the full plan, {PLANS['full'].note}; "
              + (f"this run's runs took {wall / 60:.1f} min, summed (two run at a time). " if full else
                 f"at this run's speed (shear cell: DCDEM {_speed(runs, manifest, 'shear_dcdem'):.3g}, DEM "
                 f"{_speed(runs, manifest, 'shear_dem'):.3g} simulated s per wall s) it would take "
                 f"{_full_estimate(runs, manifest) / 60:.0f} min of runs. ")
              + "Almost all of it is the DCDEM shear cell; timings depend on other work on the machine. "
              "`--shear-time`, `--average` and `--window` change the shear-cell lengths; `--reuse` remakes the "
              "report from the run files.",
              "",
              "## Files\n",
              "Numbers: " + ", ".join(f"[{c}]({c})" for c in csvs) + ". Figures: "
              + ", ".join(f"[{f}]({f})" for f in figures.values()) + ".\n"]
    path = out / "report.md"
    path.write_text("\n".join(parts))
    return path
