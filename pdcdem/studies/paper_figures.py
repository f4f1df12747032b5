"""Figures of the paper study (matplotlib, Agg), each drawn from the runs that the same
study made. Numbering follows the paper's figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np

DCDEM, DEM = "tab:red", "tab:green"  # the paper's colours in Fig. 9


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, out: Path, name: str) -> str:
    fig.savefig(out / name, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return name


def make_all(out: Path, runs, ob, nm, soft, sh) -> dict:
    figs = {
        "positions": positions(out, runs),
        "surface_map": surface_map(out, runs),
        "surface_angle": surface_angle(out, runs),
        "fn_ft": fn_ft(out, runs),
        "points_in_contact": points_in_contact(out, runs),
        "normal": normal_force_overlap(out, runs, nm),
        "soft": soft_impact(out, runs, soft),
    }
    if sh is not None:
        figs |= {"ratios": ratios(out, sh), "steady": steady(out, sh), "shear_snapshot": shear_snapshot(out, sh),
                 "profiles": profiles(out, sh), "profiles_overlay": profiles_overlay(out, sh)}
    return figs


# ---------------------------------------------------------------- impacts
def _grains(ax, snap, n_p=0, colours=("tab:blue", "0.6")):
    """Both grains as disks, a radius marking each grain's angle, surface points if DCDEM."""
    plt = _plt()
    for g in range(2):
        c, r = snap["position"][g], snap["radius"][g]
        ax.add_patch(plt.Circle(c, r, fc=colours[g], ec="k", lw=0.6, alpha=0.55))
        a = snap["angle"][g]
        ax.plot([c[0], c[0] + r * np.cos(a)], [c[1], c[1] + r * np.sin(a)], "k-", lw=0.8)
        if n_p:
            th = a + 2 * np.pi * np.arange(n_p) / n_p
            ax.plot(c[0] + r * np.cos(th), c[1] + r * np.sin(th), "k.", ms=1.5)
    ax.set_aspect("equal")


def positions(out, runs):
    """Paper Figs. 5-6: the grains at 5 and 8 ms, DCDEM (Np = 150) and DEM."""
    from .readback import snapshot_at
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(8, 4.4), sharex=True, sharey=True)
    for i, t in enumerate((5e-3, 8e-3)):
        for j, (label, name) in enumerate((("oblique_dcdem_np150", "DCDEM, Np = 150"), ("oblique_dem", "DEM"))):
            run = runs[label]
            snap = snapshot_at(run, t)
            ax = axes[j, i]
            _grains(ax, snap, run["scene"]["dcdem"]["points"] if "dcdem" in label else 0)
            ax.set_title(f"{name}, t = {1e3 * snap['time']:.2f} ms", fontsize=9)
    ax = axes[0, 0]
    ax.set_xlim(-0.17, 0.12)
    ax.set_ylim(-0.07, 0.07)
    for ax in axes[1]:
        ax.set_xlabel("x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("y (m)")
    fig.suptitle("Oblique impact theta = 10 deg: grain 1 (blue) hits grain 2 (grey) (paper Figs. 5-6)", fontsize=10)
    return _save(fig, out, "fig05_06_positions.png")


def _point_xy(run, sf, gid):
    from .readback import snapshot_at
    snap = snapshot_at(run, float(np.asarray(sf["time"])))
    on = (sf["gid"] == gid) & (sf["alpha"] > 0)
    th = sf["angle"][on]
    n = np.c_[np.cos(th), np.sin(th)]
    pts = snap["position"][gid] + snap["radius"][gid] * n
    force = -sf["normal_force"][on][:, None] * n + sf["tangential_force"][on][:, None] * np.c_[-n[:, 1], n[:, 0]]
    return snap, pts, force


def surface_map(out, runs):
    """Paper Fig. 7: the point forces along the contacting surfaces at t = 4 ms (Np = 150)."""
    plt = _plt()
    run = runs["oblique_dcdem_np150"]
    sf = run["surface"]
    fig, ax = plt.subplots(figsize=(6, 5))
    n_p = run["scene"]["dcdem"]["points"]
    allf = []
    for gid in (0, 1):
        snap, pts, force = _point_xy(run, sf, gid)
        allf.append((pts, force))
    _grains(ax, snap, n_p)
    fmax = max(np.abs(np.linalg.norm(f, axis=1)).max() for _, f in allf)
    scale = 0.012 / fmax
    for (pts, force), marker in zip(allf, ("o", "s")):
        mag = np.linalg.norm(force, axis=1)
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=mag, cmap="viridis", vmin=0, vmax=fmax, s=28, marker=marker,
                        zorder=3, ec="k", lw=0.3)
        ax.quiver(pts[:, 0], pts[:, 1], force[:, 0] * scale, force[:, 1] * scale, angles="xy", scale_units="xy",
                  scale=1, width=0.004, color="k", zorder=4)
    centre = np.mean(np.vstack([p for p, _ in allf]), axis=0)
    ax.set_xlim(centre[0] - 0.015, centre[0] + 0.015)
    ax.set_ylim(centre[1] - 0.015, centre[1] + 0.015)
    fig.colorbar(sc, ax=ax, label="|F_A^i| at the point (N)")
    ax.set_title(f"Point forces on grain 1 (circles) and grain 2 (squares), t = {1e3 * float(sf['time']):.2f} ms, "
                 f"Np = {n_p}\n(arrows: force on the point's grain; paper Fig. 7)", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return _save(fig, out, "fig07_surface_forces.png")


def surface_angle(out, runs):
    """Paper Fig. 8: force at the contacting points of grain 2 against their angle at 4 ms,
    DCDEM at each Np against DEM's force, constant along its straight contact line."""
    from .paper_analysis import OBLIQUE_POINTS, _grain2_points, dem_contact_arc
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    dem = runs["oblique_dem"]
    t = float(np.asarray(runs["oblique_dcdem_np150"]["surface"]["time"]))
    k = int(np.argmin(np.abs(dem["trace"]["time"] - t)))
    centre, half = dem_contact_arc(dem["trace"], k, *dem["scene"]["initial"]["radii"])
    marks = {30: "s-", 150: "o-", 300: ".-"}
    for n in OBLIQUE_POINTS:
        p = _grain2_points(runs[f"oblique_dcdem_np{n}"]["surface"])
        axes[0].plot(p["angle"], p["normal_force"], marks[n], color=DCDEM, alpha=0.4 + 0.2 * OBLIQUE_POINTS.index(n),
                     ms=4, label=f"DCDEM Np = {n}")
        axes[1].plot(p["angle"], p["tangential_force"], marks[n], color=DCDEM,
                     alpha=0.4 + 0.2 * OBLIQUE_POINTS.index(n), ms=4, label=f"DCDEM Np = {n}")
    for ax, key in zip(axes, ("normal_force", "tangential_force")):
        ax.plot([centre - half, centre + half], [dem["trace"][key][k]] * 2, "-", color=DEM, lw=2.5,
                label="DEM (constant along its contact line)")
        ax.set_xlabel("angle of the point on grain 2 (rad)")
        ax.set_ylabel(("normal" if key == "normal_force" else "tangential") + " force (N)")
        ax.legend(fontsize=7)
    fig.suptitle(f"Force at the contacting points of grain 2, t = {1e3 * t:.2f} ms (paper Fig. 8)", fontsize=10)
    return _save(fig, out, "fig08_surface_force_by_angle.png")


def fn_ft(out, runs):
    """Paper Fig. 9: normal against tangential force on grain 2, DCDEM against DEM."""
    from .paper_analysis import OBLIQUE_POINTS
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    dem = runs["oblique_dem"]["trace"]
    on = dem["normal_force"] > 0
    for ax, n in zip(axes, OBLIQUE_POINTS):
        tr = runs[f"oblique_dcdem_np{n}"]["trace"]
        c = tr["normal_force"] > 0
        ax.plot(tr["tangential_force"][c], tr["normal_force"][c], "-", color=DCDEM, label="DCDEM")
        ax.plot(dem["tangential_force"][on], dem["normal_force"][on], "--", color=DEM, label="DEM")
        ax.set_title(f"Np = {n}", fontsize=10)
        ax.set_xlabel("tangential force F_t (N)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normal force F_n (N)")
    axes[0].legend()
    fig.suptitle("Oblique impact theta = 10 deg: F_n against F_t on grain 2 (paper Fig. 9)", fontsize=10)
    return _save(fig, out, "fig09_normal_vs_tangential.png")


def points_in_contact(out, runs):
    from .paper_analysis import OBLIQUE_POINTS
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for n in OBLIQUE_POINTS:
        tr = runs[f"oblique_dcdem_np{n}"]["trace"]
        ax.step(1e3 * tr["time"], tr["points_in_contact_2"], where="post", label=f"Np = {n}")
    for v, txt in ((2, "paper, Np = 30: 2"), (7, "paper, Np = 150: at most 7")):
        ax.axhline(v, color="0.5", ls=":", lw=1)
        ax.text(0.2, v + 0.2, txt, fontsize=7, color="0.3")
    ax.set_xlabel("t (ms)")
    ax.set_ylabel("points of grain 2 in contact")
    ax.legend(fontsize=8)
    ax.set_title("Oblique impact: points with a positive overlap against grain 1", fontsize=10)
    return _save(fig, out, "points_in_contact.png")


def normal_force_overlap(out, runs, nm):
    """Paper Fig. 10: normal force against overlap, DCDEM at Np = 50, 300, 900 and DEM."""
    from .paper_analysis import NORMAL_POINTS
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    dem = runs["normal_dem"]["trace"]
    on = dem["overlap"] > 0
    ax.plot(1e3 * dem["overlap"][on], dem["normal_force"][on], "-", color=DEM, lw=3, alpha=0.6,
            label=f"DEM (k/k_n = {nm['dem']['fit']:.3f})")
    for n, st in zip(NORMAL_POINTS, ("o", "s", "^")):
        tr = runs[f"normal_dcdem_np{n}"]["trace"]
        c = (tr["overlap"] > 0) | (tr["normal_force"] > 0)
        ax.plot(1e3 * tr["overlap"][c], tr["normal_force"][c], st, ms=2.5,
                label=f"DCDEM Np = {n} (k/k_n = {nm['cases'][n]['fit']:.3f})")
    ax.set_xlabel("overlap (mm)")
    ax.set_ylabel("normal force (N)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("Normal impact: F_n against overlap (paper Fig. 10)", fontsize=10)
    return _save(fig, out, "fig10_normal_force_vs_overlap.png")


def soft_impact(out, runs, soft):
    """Paper Fig. 14: F_n(t), F_t(t), and the DCDEM grains at maximum overlap."""
    from .readback import snapshot_at
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [1, 1, 0.9]})
    for label, colour, name in (("soft_dcdem", DCDEM, "DCDEM"), ("soft_dem", DEM, "DEM")):
        tr = runs[label]["trace"]
        axes[0].plot(1e3 * tr["time"], tr["normal_force"], color=colour, label=name)
        axes[1].plot(1e3 * tr["time"], tr["tangential_force"], color=colour, label=name)
    for ax, what in zip(axes[:2], ("normal force F_n (N)", "tangential force F_t (N)")):
        ax.set_xlabel("t (ms)")
        ax.set_ylabel(what)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    run = runs["soft_dcdem_peak"]
    sf = run["surface"]
    t = float(np.asarray(sf["time"]))
    snap = snapshot_at(run, t)
    ax = axes[2]
    _grains(ax, snap, run["scene"]["dcdem"]["points"])
    for gid, m in ((0, "o"), (1, "s")):
        on = (sf["gid"] == gid) & (sf["alpha"] > 0)
        th = sf["angle"][on]
        c, r = snap["position"][gid], snap["radius"][gid]
        ax.scatter(c[0] + r * np.cos(th), c[1] + r * np.sin(th), c=sf["normal_force"][on], s=14, marker=m,
                   cmap="viridis", zorder=3)
    ax.set_title(f"DCDEM at maximum overlap, t = {1e3 * t:.2f} ms: {soft['at_peak']['positive_overlap']} of "
                 f"{soft['points']} points\nof grain 2 in contact (coloured by their normal force)", fontsize=9)
    mid = 0.5 * (snap["position"][0] + snap["position"][1])
    ax.set_xlim(mid[0] - 0.012, mid[0] + 0.012)
    ax.set_ylim(mid[1] - 0.012, mid[1] + 0.012)
    ax.set_xlabel("x (m)")
    fig.suptitle("Soft oblique impact, theta = 20 deg, k_n = 0.5 MN/m (paper Fig. 14)", fontsize=10, y=1.04)
    return _save(fig, out, "fig14_soft_impact.png")


# ---------------------------------------------------------------- shear cell
LABELS = {"velocity_x": "V_x (m/s)", "temperature": "granular temperature (m^2/s^2)",
          "solid_fraction": "solid fraction", "spin": "spin (rad/s)"}


def shear_snapshot(out, sh):
    """Paper Fig. 12: the grains of the first seed at the end of the ensemble runs, coloured by
    stream-wise velocity."""
    plt = _plt()
    from matplotlib.collections import PatchCollection
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    for ax, m, name in zip(axes, ("dcdem", "dem"), ("(a) DCDEM, Np = 90", "(b) DEM")):
        s = sh["snapshot"][m]
        patches = []
        colours = []
        for (x, y), r, v in zip(s["position"], s["radius"], s["velocity"][:, 0]):
            for shift in (-1.0, 0.0, 1.0):  # periodic images across x, clipped by the axes
                if -r < x + shift < 1.0 + r:
                    patches.append(plt.Circle((x + shift, y), r))
                    colours.append(v)
        pc = PatchCollection(patches, cmap="coolwarm", ec="k", lw=0.2)
        pc.set_array(np.array(colours))
        pc.set_clim(-0.5, 0.5)
        ax.add_collection(pc)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_title(f"{name}, seed {sh['plan'].seeds[0]}, t = {s['time']:.4g} s", fontsize=10)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.colorbar(pc, ax=axes, label="V_x (m/s)", fraction=0.025, pad=0.02)
    return _save(fig, out, "fig12_shear_cell.png")


def _wall_bands(ax, sh):
    edges = sh["edges"]
    for b in np.flatnonzero(sh["wall_bins"]):
        ax.axhspan(edges[b], edges[b + 1], color="0.92", lw=0, zorder=0)


def profiles(out, sh):
    """Paper Fig. 13: the four profiles, the mean over seeds with a band of +-2 standard errors
    over seeds, DCDEM (left) and DEM (right), and each seed's profile in thin lines."""
    plt = _plt()
    q = ("velocity_x", "temperature", "solid_fraction", "spin")
    fig, axes = plt.subplots(4, 2, figsize=(8, 12), sharey=True)
    w = sh["window"]
    for j, (m, name) in enumerate((("dcdem", "DCDEM"), ("dem", "DEM"))):
        colour = DCDEM if m == "dcdem" else DEM
        for i, k in enumerate(q):
            ax = axes[i, j]
            for s in sh["plan"].seeds:
                ax.plot(sh["averages"][m][s]["profiles"][k], sh["y"], "-", color="0.6", lw=0.5)
            mean, se = sh["ensemble"][m]["mean"][k], sh["ensemble"][m]["se"][k]
            ax.fill_betweenx(sh["y"], mean - 2 * se, mean + 2 * se, color=colour, alpha=0.3, lw=0)
            ax.plot(mean, sh["y"], "-", color=colour, lw=2,
                    label=f"mean of {len(sh['plan'].seeds)} seeds, {w['start']:g}-{w['end']:g} s")
            _wall_bands(ax, sh)
            ax.set_xlabel(LABELS[k])
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 3))
            if i == 0:
                ax.set_title(name)
                ax.legend(fontsize=7)
    for i in range(4):
        lo = min(axes[i, 0].get_xlim()[0], axes[i, 1].get_xlim()[0])
        hi = max(axes[i, 0].get_xlim()[1], axes[i, 1].get_xlim()[1])
        for j in range(2):
            axes[i, j].set_xlim(lo, hi)
        axes[i, 0].set_ylabel("y (m)")
    fig.suptitle("Shear cell: time-averaged profiles (paper Fig. 13); band: +-2 standard errors over seeds, "
                 "grey lines: each seed, shaded rows: near-wall bins", fontsize=9)
    fig.tight_layout()
    return _save(fig, out, "fig13_profiles.png")


def profiles_overlay(out, sh):
    plt = _plt()
    q = ("velocity_x", "temperature", "solid_fraction", "spin")
    fig, axes = plt.subplots(1, 4, figsize=(14, 4.2), sharey=True)
    for ax, k in zip(axes, q):
        for m, colour, name in (("dcdem", DCDEM, "DCDEM"), ("dem", DEM, "DEM")):
            mean, se = sh["ensemble"][m]["mean"][k], sh["ensemble"][m]["se"][k]
            ax.fill_betweenx(sh["y"], mean - 2 * se, mean + 2 * se, color=colour, alpha=0.25, lw=0)
            ax.plot(mean, sh["y"], "-", color=colour, label=name)
        _wall_bands(ax, sh)
        ax.set_xlabel(LABELS[k])
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 3))
    axes[0].set_ylabel("y (m)")
    axes[0].legend()
    fig.suptitle(f"Shear cell: DCDEM against DEM, mean of {len(sh['plan'].seeds)} seeds +-2 standard errors "
                 "(grey rows: the near-wall bins of the claims)", fontsize=10)
    fig.tight_layout()
    return _save(fig, out, "shear_profiles_dcdem_vs_dem.png")


STEADY_LABELS = {"kinetic_energy": "kinetic energy per grain (J)", "velocity_x": "near-wall |V_x| (m/s)",
                 "temperature": "near-wall temperature (m^2/s^2)", "solid_fraction": "near-wall solid fraction",
                 "spin": "near-wall |spin| (rad/s)"}


def steady(out, sh):
    """The approach to steady state: top, the ensemble's mean over seeds (+-2 standard errors)
    of each quantity of the steady test, with the averaging window shaded; bottom, the long
    runs to their end, with their own steady start marked."""
    plt = _plt()
    names = list(STEADY_LABELS)
    rows = 2 if sh["long"] else 1
    fig, axes = plt.subplots(rows, len(names), figsize=(3.3 * len(names), 3.2 * rows), squeeze=False)
    w = sh["window"]
    for m, colour, name in (("dcdem", DCDEM, "DCDEM"), ("dem", DEM, "DEM")):
        for ax, k in zip(axes[0], names):
            x = sh["steady_series"][(m, k)]
            t = sh["steady_grids"][(m, k)]
            mean, se = x.mean(axis=0), x.std(axis=0, ddof=1) / np.sqrt(len(x))
            ax.fill_between(t, mean - 2 * se, mean + 2 * se, color=colour, alpha=0.25, lw=0)
            ax.plot(t, mean, "-", color=colour, lw=1.2, label=f"{name}, {len(x)} seeds")
        for seed, res in sh["long"].items():
            r = res["series"][m]
            for ax, k in zip(axes[1], names):
                t = r["energy_time"] if k == "kinetic_energy" else r["time"]
                x = r["kinetic_energy"] if k == "kinetic_energy" else r["near_wall"][k]
                ax.plot(t, x, "-", color=colour, lw=0.7, label=f"{name}, seed {seed}")
                start = res["settle"][m].start
                if start is not None:
                    ax.axvline(start, color=colour, ls="--", lw=0.8)
    for ax, k in zip(axes[0], names):
        ax.axvspan(w["start"], w["end"], color="0.88" if w["steady"] else "mistyrose", zorder=0)
        ax.set_title(STEADY_LABELS[k], fontsize=9, pad=14)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    for ax, k in zip(axes[1] if rows == 2 else [], names):
        ax.axvspan(w["start"], w["end"], color="0.88" if w["steady"] else "mistyrose", zorder=0)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    axes[0, 0].legend(fontsize=7)
    if rows == 2:
        axes[1, 0].legend(fontsize=7)
    fig.suptitle("Shear cell: approach to steady state. Top: ensemble mean +-2 standard errors over seeds (shaded: "
                 f"the averaging window, {'steady' if w['steady'] else 'red: NOT steady'}). Bottom: the long runs "
                 "(dashed: where each becomes steady)", fontsize=10)
    fig.tight_layout()
    return _save(fig, out, "shear_steady_state.png")


def ratios(out, sh):
    """Every seed's DCDEM/DEM ratio of each near-wall claim, and the mean with its 95% interval."""
    plt = _plt()
    from .paper_criteria import LARGER
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    names = {"velocity_x": "|V_x|", "temperature": "temperature", "spin": "|spin|"}
    for i, k in enumerate(LARGER):
        c = sh["claims"][k]
        r = np.asarray(c["ratios"])
        jitter = np.linspace(-0.12, 0.12, len(r)) if len(r) > 1 else np.zeros(1)
        ax.plot(i + jitter, r, "o", ms=4, color="0.55", label="one seed" if i == 0 else None)
        colour = "tab:blue" if c["low"] > 1 else ("tab:orange" if c["high"] < 1 else "0.2")
        ax.errorbar(i + 0.3, c["mean"], yerr=[[c["mean"] - c["low"]], [c["high"] - c["mean"]]], fmt="s",
                    color=colour, capsize=5, ms=6, label="mean, 95% interval" if i == 0 else None)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(range(len(LARGER)), [f"near-wall {names[k]}" for k in LARGER])
    ax.set_ylabel("DCDEM / DEM")
    ax.set_xlim(-0.5, len(LARGER) - 0.3)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    w = sh["window"]
    ax.set_title(f"Shear cell, {len(sh['plan'].seeds)} seeds, averaged {w['start']:g}-{w['end']:g} s"
                 + ("" if w["steady"] else " (not steady)"), fontsize=10)
    fig.tight_layout()
    return _save(fig, out, "shear_ratios.png")
