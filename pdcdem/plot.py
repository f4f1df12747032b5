"""Figures of output files (matplotlib, Agg): `python -m pdcdem plot FILE [FILE ...] [--movie]`.

Per file:
- NAME_snapshot.png  grains of the last snapshot coloured by v_x (paper Fig. 12); DCDEM
                     impacts also show the surface points
- NAME_profiles.png  v_x, granular temperature, solid fraction and spin across y (Fig. 13):
                     the mean over the chosen windows (`windows`) with the standard error
                     across them as error bars, the walls marked
- NAME_energy.png    the energy ledger over time (/observables/energy): kinetic and spring
                     energy, the walls' work and the energy dissipated, the balance error
- NAME_impact.png    pair-force traces and normal force against overlap (Figs. 9, 10, 14),
                     when the file has impact diagnostics
- NAME_stress.png, NAME_wall_stress.png, NAME_force_chains.png  with output.stress and
                     output.contacts (plot_stress.py)
- NAME.gif (+ NAME.mp4 where ffmpeg exists) with `movie`: every snapshot, with a colour bar
With two or more files, also the same figures of all of them on common axes
(A_vs_B_profiles.png, A_vs_B_energy.png, A_vs_B_impact.png, A_vs_B_snapshot.png): DEM
against DCDEM, or any two runs.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import h5py
import numpy as np

GRAINS = "particles/grains"
SURFACE_POINTS_MAX_GRAINS = 20  # surface points are drawn for DCDEM files with at most this many grains


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _open(path: Path):
    path = Path(path)
    if not path.exists():
        raise OSError(f"{path}: no such file")
    f = h5py.File(path, "r")
    if f"{GRAINS}/position/value" not in f:
        f.close()
        raise ValueError(f"{path} has no snapshots (/{GRAINS}/position/value): not a pdcdem output file")
    return f


def plot_file(path: Path, out_dir: Path | None = None, movie: bool = False, windows: str | None = None) -> list[Path]:
    """The figures of one output file; returns the paths written."""
    return plot_files([path], out_dir, movie, windows)


def plot_files(paths, out_dir: Path | None = None, movie: bool = False, windows: str | None = None) -> list[Path]:
    """Each file's figures, and with two or more files the comparison figures (written next to
    the first file, or in out_dir). windows: which profile windows to average (parse_windows)."""
    paths = [Path(p) for p in paths]
    plt = _mpl()
    written = []
    files = [_open(p) for p in paths]
    try:
        infos = [_scene(f, p) for f, p in zip(files, paths)]
        targets = [(Path(out_dir) if out_dir else p.parent) / p.stem for p in paths]
        if len(set(targets)) < len(targets):  # same names into one folder: tell them apart by method
            targets = [t.with_name(i["label_short"]) for t, i in zip(targets, infos)]
        if len(set(targets)) < len(targets):
            raise ValueError("two of the files would write the same figures; give them different names or folders")
        for f, info, target in zip(files, infos, targets):
            target.parent.mkdir(parents=True, exist_ok=True)
            for name, make in (("snapshot", snapshot_figure), ("profiles", profiles_figure),
                               ("energy", energy_figure), ("impact", impact_figure)):
                fig = make(f, info, windows) if name == "profiles" else make(f, info)
                if fig is not None:
                    written.append(_save(plt, fig, target.with_name(f"{target.name}_{name}.png")))
            from .plot_stress import figures as stress_figures
            for name, fig in stress_figures(f, info):
                if fig is not None:
                    written.append(_save(plt, fig, target.with_name(f"{target.name}_{name}.png")))
            if movie:
                written += write_movie(f, info, target)
        if len(files) > 1:
            target_dir = Path(out_dir) if out_dir else paths[0].parent
            stem = "_vs_".join(i["label_short"] for i in infos)
            for name, make in (("snapshot", compare_snapshots), ("profiles", compare_profiles),
                               ("energy", compare_energy), ("impact", compare_impact)):
                fig = make(files, infos, windows) if name == "profiles" else make(files, infos)
                if fig is not None:
                    written.append(_save(plt, fig, target_dir / f"{stem}_{name}.png"))
    finally:
        for f in files:
            f.close()
    return written


def _save(plt, fig, target: Path) -> Path:
    fig.savefig(target, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return target


def _scene(f, path: Path) -> dict:
    par = f["parameters"].attrs
    scene = tomllib.loads(str(par.get("scene_toml", "")))
    name = str(par.get("scene_name", "")) or path.stem
    method = str(scene.get("scene", {}).get("method", ""))
    impact = "observables/impact/normal_force" in f
    label = f"{name} ({method.upper()})" if method else name
    short = f"{path.stem}-{method}" if method and method not in path.stem else path.stem
    return {"name": name, "method": method, "domain": scene.get("domain", {}), "dcdem": scene.get("dcdem", {}),
            "impact": impact, "label": label, "label_short": short}


# ------------------------------------------------------------------ snapshots
def _frame(f, k):
    g = f[GRAINS]
    return (g["position/value"][k], g["velocity/value"][k], g["radius/value"][k], g["angle/value"][k],
            float(g["position/time"][k]))


def _extent(f, pos, radius):
    if "box/edges" in f[GRAINS]:
        lx, ly = f[f"{GRAINS}/box/edges"][()]
        return (0.0, lx), (0.0, ly)
    r = float(radius.max()) if len(radius) else 0.0
    lo, hi = pos.min(axis=0) - 1.5 * r, pos.max(axis=0) + 1.5 * r
    return (lo[0], hi[0]), (lo[1], hi[1])


def _colour_label(info) -> str:
    if info["impact"]:
        return "velocity $v_x$ [m/s]"
    return "stream-wise velocity $v_x$ [m/s]"


def _draw_grains(ax, f, info, k, vlim):
    """Disks (with a radius line showing each grain's angle), coloured by v_x; grains cut by
    the periodic x seam are drawn on both sides; a DCDEM file with few grains also shows each
    grain's surface points (at angle + 2 pi k / Np, as the model places them)."""
    from matplotlib.collections import EllipseCollection, LineCollection
    pos, vel, radius, angle, t = _frame(f, k)
    (x0, x1), (y0, y1) = _extent(f, pos, radius)
    periodic = "box/edges" in f[GRAINS]
    shift = [0.0]
    if periodic:
        shift = [0.0, x1 - x0, -(x1 - x0)]
    offs, cols, rads, angs = [], [], [], []
    for s in shift:
        sel = slice(None) if s == 0.0 else (pos[:, 0] + s - radius < x1) & (pos[:, 0] + s + radius > x0)
        offs.append(pos[sel] + [s, 0.0])
        cols.append(vel[sel, 0])
        rads.append(radius[sel])
        angs.append(angle[sel])
    offs, cols, rads, angs = (np.concatenate(a) for a in (offs, cols, rads, angs))
    disks = EllipseCollection(2 * rads, 2 * rads, np.zeros_like(rads), units="xy", offsets=offs,
                              offset_transform=ax.transData, cmap="coolwarm", edgecolors="k", linewidths=0.2)
    disks.set_array(cols)
    disks.set_clim(*vlim)
    ax.add_collection(disks)
    tips = offs + rads[:, None] * np.c_[np.cos(angs), np.sin(angs)]
    ax.add_collection(LineCollection(np.stack([offs, tips], axis=1), colors="k", linewidths=0.3))
    n_p = int(info["dcdem"].get("points", 90)) if info["method"] == "dcdem" else 0
    if n_p and len(pos) <= SURFACE_POINTS_MAX_GRAINS:
        phi = angs[:, None] + 2 * np.pi * np.arange(n_p)[None, :] / n_p
        px = offs[:, :1] + rads[:, None] * np.cos(phi)
        py = offs[:, 1:] + rads[:, None] * np.sin(phi)
        ax.plot(px.ravel(), py.ravel(), ".", ms=1.5, color="k", label=f"surface points (Np = {n_p})")
        ax.legend(loc="upper left", fontsize=7, markerscale=4)
    if info["domain"].get("y_boundary", "walls") == "walls" and periodic:
        for y in (y0, y1):
            ax.axhline(y, color="0.3", lw=2)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0 - 0.02 * (y1 - y0), y1 + 0.02 * (y1 - y0))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return disks, t


def _vlim(files):
    m = 0.0
    for f in files:
        v = f[f"{GRAINS}/velocity/value"]
        if v.shape[1]:
            m = max(m, float(np.max(np.abs(v[-1][:, 0]))))
    return -(m or 1.0), (m or 1.0)


def _colorbar(fig, ax, mappable, label):
    """A colour bar exactly as tall as the axes it belongs to (an inset in axes coordinates,
    which follow the axes' drawn box after its equal aspect is applied)."""
    cax = ax.inset_axes([1.03, 0.0, 0.04, 1.0])
    return fig.colorbar(mappable, cax=cax, label=label)


def snapshot_figure(f, info, k=-1):
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    disks, t = _draw_grains(ax, f, info, k, _vlim([f]))
    _colorbar(fig, ax, disks, _colour_label(info))
    ax.set_title(f"{info['label']}: {f[GRAINS]['position/value'].shape[1]} grains, t = {t:.4g} s", fontsize=10)
    return fig


def compare_snapshots(files, infos):
    """The last snapshot of each file side by side, on one colour scale (Fig. 12 a/b)."""
    plt = _mpl()
    n = len(files)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n, 5.2))
    vlim = _vlim(files)
    for ax, f, info in zip(np.atleast_1d(axes), files, infos):
        disks, t = _draw_grains(ax, f, info, -1, vlim)
        ax.set_title(f"{info['label']}, t = {t:.4g} s", fontsize=10)
    _colorbar(fig, np.atleast_1d(axes)[-1], disks, _colour_label(infos[-1]))
    return fig


# ------------------------------------------------------------------ profiles
LABELS = {"velocity_x": "$V_x$ [m/s]", "temperature": "granular temperature [m$^2$/s$^2$]",
          "solid_fraction": "solid fraction [-]", "spin": "spin [rad/s]"}


def parse_windows(spec: str | None, times: np.ndarray, complete: np.ndarray) -> np.ndarray:
    """Indices of the profile windows to average. spec: None (the complete windows in the
    second half of the run: the flow's later state), "all" (every complete window), an integer
    K (the last K complete windows) or "T0:T1" (the complete windows ending in T0 <= t <= T1
    seconds; either side may be empty). A window still open at the end of a run (complete =
    0) is never taken. Raises ValueError naming the fix when the choice selects nothing."""
    done = np.flatnonzero(complete)
    if not len(done):
        if spec is None and len(times):
            return np.array([len(times) - 1])  # a run shorter than one window: its open window, marked as such
        raise ValueError("the file has no complete profile window (run longer than output.profile_window)")
    if spec is None:
        pick = done[times[done] > 0.5 * times[done[-1]]]
        return pick if len(pick) else done[-1:]
    spec = str(spec).strip()
    if spec == "all":
        return done
    if ":" in spec:
        lo, hi = spec.split(":", 1)
        try:
            lo, hi = (float(lo) if lo else -np.inf), (float(hi) if hi else np.inf)
        except ValueError:
            raise ValueError(f"--windows {spec!r}: expected T0:T1 in seconds, e.g. 100:400") from None
        pick = done[(times[done] >= lo) & (times[done] <= hi)]
        if not len(pick):
            raise ValueError(f"--windows {spec}: no complete window ends between {lo:g} and {hi:g} s (windows end at "
                             f"{times[done[0]]:g} ... {times[done[-1]]:g} s)")
        return pick
    try:
        k = int(spec)
    except ValueError:
        raise ValueError(f"--windows {spec!r}: expected all, a count K (the last K windows) or T0:T1 in "
                         "seconds") from None
    if k < 1:
        raise ValueError(f"--windows {k}: the count of windows must be at least 1")
    return done[-k:]


def _profile_stats(f, windows):
    """(y centres, {q: (mean, standard error or None)}, chosen windows' end times, samples,
    walls' y or []) over the chosen windows."""
    p = f["observables/profiles"]
    edges = p["y_edges"][()]
    y = 0.5 * (edges[1:] + edges[:-1])
    times = p["velocity_x/time"][()]
    complete = p["complete/value"][()] if "complete" in p else np.ones(len(times), int)
    pick = parse_windows(windows, times, complete)
    stats = {}
    for q in LABELS:
        v = p[f"{q}/value"][()][pick]
        mean = np.nanmean(v, axis=0) if len(v) else v
        err = np.nanstd(v, axis=0, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else None
        stats[q] = (mean, err)
    samples = int(np.sum(p["samples/value"][()][pick])) if "samples" in p else 0
    window = float(p.attrs["window"])
    if not np.all(complete[pick]):
        window = math.nan  # the open window of a run shorter than output.profile_window
    walls = []
    if "box/edges" in f[GRAINS]:
        ly = float(f[f"{GRAINS}/box/edges"][()][1])
        walls = [0.0, ly]
    return y, stats, times[pick], samples, walls, window


def _profile_axes(plt, n_panels=4):
    from matplotlib.ticker import MaxNLocator
    fig, axes = plt.subplots(1, n_panels, figsize=(12, 4.4), sharey=True, constrained_layout=True)
    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))  # few ticks: a 3-inch panel's labels never touch
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    return fig, axes


def _scale(q, arrays):
    """(factor, axis label) so that the plotted values are of order 1-1000: a temperature of
    0.0005 m^2/s^2 is drawn as 5 on an axis labelled [10^-4 m^2/s^2], not with tick labels
    of six characters each (or a power that collides with the label)."""
    top = max((float(np.nanmax(np.abs(a))) for a in arrays if np.size(a) and np.isfinite(a).any()), default=0.0)
    power = int(np.floor(np.log10(top))) if top > 0 else 0
    if -2 <= power <= 3:
        return 1.0, LABELS[q]
    name, unit = LABELS[q].rsplit(" [", 1)
    unit = unit[:-1]
    return 10.0 ** -power, f"{name} [$10^{{{power}}}$ {unit}]" if unit != "-" else f"{name} [$10^{{{power}}}$]"


def _mark_walls(axes, walls):
    """The walls as thick lines across every panel, named in the first."""
    for ax in axes:
        for y in walls:
            ax.axhline(y, color="0.25", lw=2.5)
    if walls:
        import matplotlib.transforms as mtransforms
        trans = mtransforms.blended_transform_factory(axes[0].transAxes, axes[0].transData)
        lo, hi = min(walls), max(walls)
        pad = 0.015 * (hi - lo)
        axes[0].text(0.03, hi - pad, "wall", transform=trans, va="top", fontsize=8, color="0.25")
        axes[0].text(0.97, lo + pad, "wall", transform=trans, va="bottom", ha="right", fontsize=8, color="0.25")


def _describe(times, samples, window) -> str:
    if not window == window:
        return f"the open window ending at t = {times[-1]:.3g} s ({samples} samples; no window was complete)"
    n = len(times)
    span = f"t = {times[0] - window:.3g}-{times[-1]:.3g} s" if n else ""
    return f"mean of {n} window{'s' if n != 1 else ''} of {window:g} s ({span}, {samples} samples)"


def profiles_figure(f, info, windows=None):
    if "observables/profiles/velocity_x/value" not in f:
        return None
    plt = _mpl()
    y, stats, times, samples, walls, window = _profile_stats(f, windows)
    fig, axes = _profile_axes(plt)
    for ax, q in zip(axes, LABELS):
        mean, err = stats[q]
        k, label = _scale(q, [mean])
        ax.errorbar(k * mean, y, xerr=None if err is None else k * err, fmt="o-", ms=3, lw=1, capsize=2, color="C0")
        ax.set_xlabel(label)
    _mark_walls(axes, walls)
    bars = "error bars: standard error across the windows" if len(times) > 1 else "one window: no error bars"
    fig.suptitle(f"{info['label']}: {_describe(times, samples, window)}; {bars}", fontsize=10)
    return fig


def compare_profiles(files, infos, windows=None):
    have = [(f, i) for f, i in zip(files, infos) if "observables/profiles/velocity_x/value" in f]
    if len(have) < 2:
        return None
    plt = _mpl()
    fig, axes = _profile_axes(plt)
    runs = [(info, _profile_stats(f, windows)) for f, info in have]
    walls = runs[0][1][4]
    for ax, q in zip(axes, LABELS):
        factor, label = _scale(q, [st[1][q][0] for _, st in runs])
        for k, (info, (y, stats, times, samples, _, window)) in enumerate(runs):
            mean, err = stats[q]
            ax.errorbar(factor * mean, y, xerr=None if err is None else factor * err, fmt="os^D"[k % 4] + "-", ms=3,
                        lw=1, capsize=2, color=f"C{k}",
                        label=f"{info['label']}: {_describe(times, samples, window)}" if q == "velocity_x" else None)
        ax.set_xlabel(label)
    lines = [info["label"] for info, _ in runs]
    _mark_walls(axes, walls)
    fig.legend(loc="outside lower center", ncol=1, fontsize=8)
    fig.suptitle(" against ".join(lines) + " (error bars: standard error across the windows)", fontsize=10)
    return fig


# ------------------------------------------------------------------ energy
def _energy(f):
    if "observables/energy/time" not in f:
        return None
    e = f["observables/energy"]
    return {k: e[k][()] for k in e}


def energy_figure(f, info):
    """The ledger's columns against time: what the grains hold (kinetic, spring), what went in
    and out (the walls' work, the dashpots' and friction's dissipation), and the balance error."""
    e = _energy(f)
    if e is None or len(e["time"]) < 2:
        return None
    plt = _mpl()
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True, constrained_layout=True)
    t = e["time"]
    a.plot(t, e["kinetic"], label="kinetic")
    a.plot(t, e["spring"], label="spring")
    a.plot(t, e["kinetic"] + e["spring"], "k--", lw=1, label="kinetic + spring")
    a.set_ylabel("energy held [J]")
    held = e["kinetic"] + e["spring"]
    if np.all(held > 0) and np.nanmax(e["spring"]) < 0.01 * np.nanmax(held):
        a.set_yscale("log")  # the springs hold a small part: a linear axis would draw them as zero
        a.set_ylabel("energy held [J] (log scale)")
    if np.any(e["wall_work"] != 0):
        b.plot(t, e["wall_work"], label="work of the walls (in)")
    b.plot(t, e["dashpot"], label="dissipated: dashpots")
    b.plot(t, e["friction"], label="dissipated: friction")
    b.plot(t, e["dashpot"] + e["friction"], "k--", lw=1, label="dissipated: total")
    b.set_ylabel("energy since t = %.3g s [J]" % t[0])
    c.plot(t, e["relative_error"], color="C3")
    c.axhline(0.0, color="0.5", lw=0.8)
    c.set_ylabel("balance error / (E$_0$ + wall input)")
    c.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
    c.set_xlabel("t [s]")
    for ax in (a, b):
        ax.legend(fontsize=8)
    for ax in (a, b, c):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{info['label']}: energy ledger (/observables/energy); final balance error "
                 f"{e['relative_error'][-1]:+.2e}", fontsize=10)
    return fig


def compare_energy(files, infos):
    have = [(_energy(f), i) for f, i in zip(files, infos)]
    have = [(e, i) for e, i in have if e is not None and len(e["time"]) > 1]
    if len(have) < 2:
        return None
    plt = _mpl()
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True, constrained_layout=True)
    for k, (e, info) in enumerate(have):
        ls = ("-", "--", ":", "-.")[k % 4]
        a.plot(e["time"], e["kinetic"], ls, color="C0", label=f"{info['label']}: kinetic")
        a.plot(e["time"], e["spring"], ls, color="C1", label=f"{info['label']}: spring")
        b.plot(e["time"], e["wall_work"], ls, color="C2", label=f"{info['label']}: work of the walls")
        b.plot(e["time"], e["dashpot"] + e["friction"], ls, color="C3", label=f"{info['label']}: dissipated")
    a.set_ylabel("energy held [J]")
    b.set_ylabel("energy since the start [J]")
    b.set_xlabel("t [s]")
    for ax in (a, b):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(" against ".join(i["label"] for _, i in have) + ": energy", fontsize=10)
    return fig


# ------------------------------------------------------------------ impacts
def impact_figure(f, info):
    if "observables/impact/normal_force" not in f:
        return None
    plt = _mpl()
    imp = f["observables/impact"]
    t = imp["time"][()] * 1e3
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    a.plot(t, imp["normal_force"][()], label="normal")
    a.plot(t, imp["tangential_force"][()], label="tangential")
    a.set_xlabel("t [ms]")
    a.set_ylabel("pair force on grain 2 [N]")
    a.legend()
    a.grid(alpha=0.3)
    touching = imp["overlap"][()] > 0
    b.plot(imp["overlap"][()][touching] * 1e3, imp["normal_force"][()][touching], ".", ms=2)
    b.set_xlabel("overlap [mm]")
    b.set_ylabel("normal force [N]")
    b.grid(alpha=0.3)
    summary = ", ".join(f"{k} {imp.attrs[k]:.4g}" for k in ("restitution", "contact_duration") if k in imp.attrs)
    fig.suptitle(f"{info['label']}: impact force ({summary})")
    return fig


def compare_impact(files, infos):
    have = [(f["observables/impact"], i) for f, i in zip(files, infos) if "observables/impact/normal_force" in f]
    if len(have) < 2:
        return None
    plt = _mpl()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    for k, (imp, info) in enumerate(have):
        ls = ("-", "--", ":", "-.")[k % 4]
        t = imp["time"][()] * 1e3
        a.plot(t, imp["normal_force"][()], ls, color="C0", label=f"{info['label']}: normal")
        a.plot(t, imp["tangential_force"][()], ls, color="C1", label=f"{info['label']}: tangential")
        b.plot(imp["normal_force"][()], imp["tangential_force"][()], ls, color=f"C{k + 2}", label=info["label"])
    a.set_xlabel("t [ms]")
    a.set_ylabel("pair force on grain 2 [N]")
    b.set_xlabel("normal force $F_n$ [N]")
    b.set_ylabel("tangential force $F_t$ [N]")
    b.set_title("$F_n$ against $F_t$ (paper Fig. 9)", fontsize=9)
    a.legend(fontsize=7, loc="upper left")
    b.legend(fontsize=7)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.suptitle(" against ".join(i["label"] for _, i in have) + ": pair force on grain 2", fontsize=10)
    return fig


# ------------------------------------------------------------------ movie
def write_movie(f, info, stem: Path) -> list[Path]:
    """Every snapshot as an animation with a fixed colour bar: GIF through pillow, MP4 where
    ffmpeg exists."""
    from matplotlib import animation
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    plt = _mpl()
    n_frames = f[f"{GRAINS}/position/value"].shape[0]
    vlim = _vlim([f])
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    fig.subplots_adjust(left=0.12, right=0.82, bottom=0.1, top=0.92)
    cax = fig.add_axes([0.85, 0.1, 0.03, 0.82])
    fig.colorbar(ScalarMappable(Normalize(*vlim), cmap="coolwarm"), cax=cax, label=_colour_label(info))

    def draw(k):
        ax.clear()
        _, t = _draw_grains(ax, f, info, k, vlim)
        ax.set_title(f"{info['label']}, t = {t:.4g} s", fontsize=9)
        # the colour bar's axes: as tall as the grains' axes after their equal aspect
        ax.apply_aspect()
        box = ax.get_position()
        cax.set_position([box.x1 + 0.02, box.y0, 0.03, box.height])
        return []

    anim = animation.FuncAnimation(fig, draw, frames=n_frames, blit=False)
    out = [stem.with_suffix(".gif")]
    anim.save(out[0], writer=animation.PillowWriter(fps=8), dpi=80)
    if animation.writers.is_available("ffmpeg"):
        out.append(stem.with_suffix(".mp4"))
        anim.save(out[1], writer=animation.FFMpegWriter(fps=8), dpi=100)
    plt.close(fig)
    return out
