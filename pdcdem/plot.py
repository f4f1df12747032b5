"""Figures of an output file (matplotlib, Agg): `python -m pdcdem plot FILE [--movie]`.

- NAME_snapshot.png  grains of the last snapshot coloured by stream-wise velocity (paper Fig. 12)
- NAME_profiles.png  v_x, granular temperature, solid fraction and spin across y (Fig. 13):
                     the last window in colour, the earlier ones in grey
- NAME_impact.png    pair-force traces and normal force against overlap (Figs. 9, 10, 14),
                     when the file has impact diagnostics
- NAME_stress.png, NAME_wall_stress.png, NAME_force_chains.png  with output.stress and
                     output.contacts (plot_stress.py)
- NAME.gif (+ NAME.mp4 where ffmpeg exists) with --movie: every snapshot
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import h5py
import numpy as np

GRAINS = "particles/grains"


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_file(path: Path, out_dir: Path | None = None, movie: bool = False) -> list[Path]:
    path = Path(path)
    if not path.exists():
        raise OSError(f"{path}: no such file")
    out_dir = Path(out_dir) if out_dir else path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    plt = _mpl()
    written = []
    with h5py.File(path, "r") as f:
        if f"{GRAINS}/position/value" not in f:
            raise ValueError(f"{path} has no snapshots (/{GRAINS}/position/value): not a pdcdem output file")
        info = _scene(f)
        from .plot_stress import figures as stress_figures
        made = [(name, make(f, info)) for name, make in (("snapshot", snapshot_figure), ("profiles", profiles_figure),
                                                         ("impact", impact_figure))] + stress_figures(f, info)
        for name, fig in made:
            if fig is None:
                continue
            target = out_dir / f"{stem}_{name}.png"
            fig.savefig(target, dpi=120)
            plt.close(fig)
            written.append(target)
        if movie:
            written += write_movie(f, info, out_dir / stem)
    return written


def _scene(f) -> dict:
    par = f["parameters"].attrs
    scene = tomllib.loads(str(par.get("scene_toml", "")))
    return {"name": str(par.get("scene_name", "")), "domain": scene.get("domain", {})}


def _frame(f, k):
    g = f[GRAINS]
    return (g["position/value"][k], g["velocity/value"][k], g["radius/value"][k], g["angle/value"][k],
            float(g["position/time"][k]))


def _extent(f, pos, radius, info):
    if "box/edges" in f[GRAINS]:
        lx, ly = f[f"{GRAINS}/box/edges"][()]
        return (0.0, lx), (0.0, ly)
    r = float(radius.max()) if len(radius) else 0.0
    lo, hi = pos.min(axis=0) - 1.5 * r, pos.max(axis=0) + 1.5 * r
    return (lo[0], hi[0]), (lo[1], hi[1])


def _draw_grains(ax, f, info, k, vlim):
    """Disks (with a radius line showing each grain's angle), coloured by v_x; grains cut by
    the periodic x seam are drawn on both sides."""
    from matplotlib.collections import EllipseCollection, LineCollection
    pos, vel, radius, angle, t = _frame(f, k)
    (x0, x1), (y0, y1) = _extent(f, pos, radius, info)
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
    if info["domain"].get("y_boundary", "walls") == "walls" and periodic:
        for y in (y0, y1):
            ax.axhline(y, color="0.3", lw=2)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0 - 0.02 * (y1 - y0), y1 + 0.02 * (y1 - y0))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return disks, t


def _vlim(f):
    v = f[f"{GRAINS}/velocity/value"]
    last = v[-1][:, 0] if v.shape[1] else np.zeros(1)
    m = float(np.max(np.abs(last))) or 1.0
    return -m, m


def snapshot_figure(f, info, k=-1):
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(6.4, 6.0), constrained_layout=True)
    disks, t = _draw_grains(ax, f, info, k, _vlim(f))
    fig.colorbar(disks, ax=ax, label="stream-wise velocity $v_x$ [m/s]", shrink=0.8)
    ax.set_title(f"{info['name']}: {f[GRAINS]['position/value'].shape[1]} grains, t = {t:.4g} s")
    return fig


LABELS = {"velocity_x": "$V_x$ [m/s]", "temperature": "granular temperature [m$^2$/s$^2$]",
          "solid_fraction": "solid fraction [-]", "spin": "spin [rad/s]"}


def profiles_figure(f, info):
    if "observables/profiles/velocity_x/value" not in f:
        return None
    plt = _mpl()
    p = f["observables/profiles"]
    edges = p["y_edges"][()]
    y = 0.5 * (edges[1:] + edges[:-1])
    times = p["velocity_x/time"][()]
    complete = p["complete/value"][()] if "complete" in p else np.ones(len(times), int)
    fig, axes = plt.subplots(1, 4, figsize=(12, 4.2), sharey=True, constrained_layout=True)
    last = int(np.flatnonzero(complete)[-1]) if complete.any() else len(times) - 1
    for ax, q in zip(axes, LABELS):
        values = p[f"{q}/value"][()]
        for k in range(len(times)):
            if k != last:
                ax.plot(values[k], y, color="0.8", lw=0.8)
        ax.plot(values[last], y, "o-", ms=3, color="C0")
        ax.set_xlabel(LABELS[q])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    fig.suptitle(f"{info['name']}: profiles averaged over {p.attrs['window']:g} s ending at t = {times[last]:.4g} s "
                 f"({p['samples/value'][last]} samples; earlier windows in grey)")
    return fig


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
    fig.suptitle(f"{info['name']}: impact force ({summary})")
    return fig


def write_movie(f, info, stem: Path) -> list[Path]:
    """Every snapshot as an animation: GIF through pillow, MP4 where ffmpeg exists."""
    from matplotlib import animation
    plt = _mpl()
    n_frames = f[f"{GRAINS}/position/value"].shape[0]
    vlim = _vlim(f)
    fig, ax = plt.subplots(figsize=(5.0, 5.0), constrained_layout=True)

    def draw(k):
        ax.clear()
        _, t = _draw_grains(ax, f, info, k, vlim)
        ax.set_title(f"{info['name']}, t = {t:.4g} s")
        return []

    anim = animation.FuncAnimation(fig, draw, frames=n_frames, blit=False)
    out = [stem.with_suffix(".gif")]
    anim.save(out[0], writer=animation.PillowWriter(fps=8), dpi=80)
    if animation.writers.is_available("ffmpeg"):
        out.append(stem.with_suffix(".mp4"))
        anim.save(out[1], writer=animation.FFMpegWriter(fps=8), dpi=100)
    plt.close(fig)
    return out
