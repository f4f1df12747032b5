"""Figures of the stress output (called from plot.py's plot_file):

- NAME_stress.png       P, shear stress, mu_eff and Z across y (/observables/stress): the last
                        complete window in colour, the earlier ones in grey
- NAME_wall_stress.png  each wall's normal and shear stress against time (/observables/wall_stress)
- NAME_force_chains.png the grains of the last snapshot with contacts and every grain pair's
                        contact drawn as a line between the centres, its width in proportion
                        to the normal force (/contacts; the pair's mean of its two sides)
"""
from __future__ import annotations

import numpy as np

STRESS = "observables/stress"
WALLS = "observables/wall_stress"
GRAINS = "particles/grains"


def figures(f, info):
    """(name, figure or None) of each stress figure of the open file `f`."""
    return [("stress", stress_figure(f, info)), ("wall_stress", wall_figure(f, info)),
            ("force_chains", force_chain_figure(f, info))]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def stress_figure(f, info):
    if f"{STRESS}/pressure/value" not in f:
        return None
    plt = _plt()
    s = f[STRESS]
    edges = s["y_edges"][()]
    y = 0.5 * (edges[1:] + edges[:-1])
    times = s["pressure/time"][()]
    complete = s["complete/value"][()]
    last = int(np.flatnonzero(complete)[-1]) if complete.any() else len(times) - 1
    panels = (("pressure", "pressure P [N/m]"), ("shear_stress", r"shear stress $\tau$ [N/m]"),
              ("mu_eff", r"$\mu_{eff} = \tau / P$"), ("coordination", "coordination Z"))
    fig, axes = plt.subplots(1, 4, figsize=(12, 4.2), sharey=True, constrained_layout=True)
    for ax, (q, label) in zip(axes, panels):
        values = s[f"{q}/value"][()]
        for k in range(len(times)):
            if k != last:
                ax.plot(values[k], y, color="0.8", lw=0.8)
        ax.plot(values[last], y, "o-", ms=3, color="C0")
        ax.axvline(s[f"cell_{q}/value"][last], color="C1", lw=1, ls="--", label="cell")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    axes[0].legend()
    fig.suptitle(f"{info['name']}: stress averaged over {s.attrs['window']:g} s ending at t = {times[last]:.4g} s "
                 f"({s['samples/value'][last]} samples; cell mu_eff {s['cell_mu_eff/value'][last]:.3g}, "
                 f"I {s['cell_inertial_number/value'][last]:.3g})")
    return fig


def wall_figure(f, info):
    if f"{WALLS}/normal_stress/value" not in f:
        return None
    plt = _plt()
    w = f[WALLS]
    t = w["normal_stress/time"][()]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), constrained_layout=True)
    for ax, q, label in ((axes[0], "normal_stress", "normal stress [N/m]"),
                         (axes[1], "shear_stress", "shear stress [N/m]")):
        v = w[f"{q}/value"][()]
        for k, name in enumerate(("bottom", "top")[:v.shape[1]]):
            ax.plot(t, v[:, k], lw=0.6, label=f"{name} wall (mean {v[:, k].mean():.3g})")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"{info['name']}: the grains' stress on the walls at every sample")
    return fig


def force_chain_figure(f, info):
    if "contacts/frame_step" not in f or not len(f["contacts/frame_step"]):
        return None
    from matplotlib.collections import EllipseCollection, LineCollection
    c = f["contacts"]
    counts = c["frame_count"][()]
    k = int(np.flatnonzero(counts)[-1]) if counts.any() else len(counts) - 1
    step = int(c["frame_step"][k])
    snaps = f[f"{GRAINS}/position/step"][()]
    at = np.flatnonzero(snaps == step)
    if not len(at):
        return None
    pos, radius = f[f"{GRAINS}/position/value"][at[-1]], f[f"{GRAINS}/radius/value"][at[-1]]
    rows = slice(int(c["frame_start"][k]), int(c["frame_start"][k] + counts[k]))
    ida, idb, fn = c["id"][rows], c["partner"][rows], c["fn"][rows]
    # each grain pair once (the mean of its two sides' F_n), drawn centre to centre by the
    # nearest periodic image in x
    pair = (idb >= 0) & (ida < idb)
    force = {}
    for a, b, v in zip(ida[idb >= 0], idb[idb >= 0], fn[idb >= 0]):
        force.setdefault((min(a, b), max(a, b)), []).append(v)
    a, b = ida[pair], idb[pair]
    fmean = np.array([np.mean(force[(x, y)]) for x, y in zip(a, b)])
    lx = f[f"{GRAINS}/box/edges"][0] if "box/edges" in f[GRAINS] else np.inf
    d = pos[b] - pos[a]
    if np.isfinite(lx):
        d[:, 0] -= lx * np.round(d[:, 0] / lx)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 6.0), constrained_layout=True)
    ax.add_collection(EllipseCollection(2 * radius, 2 * radius, np.zeros_like(radius), units="xy", offsets=pos,
                                        offset_transform=ax.transData, facecolors="0.92", edgecolors="0.6",
                                        linewidths=0.3))
    if len(a):
        width = 4.0 * np.clip(fmean, 0, None) / max(float(fmean.max()), 1e-300)
        ax.add_collection(LineCollection(np.stack([pos[a], pos[a] + d], 1), linewidths=width, colors="C3"))
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{info['name']}: force chains at t = {float(c['frame_time'][k]):.4g} s "
                 f"({len(a)} pairs, largest F_n {fmean.max() if len(a) else 0:.3g} N)")
    return fig
