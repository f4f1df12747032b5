"""Impact diagnostics of a two-grain collision (paper Figs. 7-10, 14; docs/model.md).

Forces are those on grain 2 (gid 1), split along the line of centres: n points from grain 2
towards grain 1, F_n = -F.n (> 0 pushes the grains apart), F_t = F.t with t = (-n_y, n_x).
Velocity changes (restitution, tangential change) are taken along the line of centres at
maximum overlap, with relative velocities of grain 1 with respect to grain 2.
"""
from __future__ import annotations

import numpy as np


def traces(rows: list) -> dict:
    """Time series of the pair from the recorder's rows: (t, [2 grains x (gid, pos, vel,
    spin, force, torque, points in contact, radius, mass)]) per step."""
    t = np.array([r[0] for r in rows])
    a = np.stack([r[1] for r in rows])  # (steps, 2 grains, cols)
    x1, x2 = a[:, 0, 1:3], a[:, 1, 1:3]
    sep = x1 - x2
    d = np.linalg.norm(sep, axis=1)
    n = sep / d[:, None]
    tan = np.c_[-n[:, 1], n[:, 0]]
    f2 = a[:, 1, 6:8]
    f1 = a[:, 0, 6:8]
    return {
        "time": t,
        "normal_force": -np.sum(f2 * n, 1),
        "tangential_force": np.sum(f2 * tan, 1),
        "overlap": a[:, 0, 10] + a[:, 1, 10] - d,
        "normal": n,
        "points_in_contact_1": a[:, 0, 9],
        "points_in_contact_2": a[:, 1, 9],
        "force_sum": np.linalg.norm(f1 + f2, axis=1),  # pair-force asymmetry (0 for DEM)
        "velocity_1": a[:, 0, 3:5], "velocity_2": a[:, 1, 3:5],
        "spin_1": a[:, 0, 5], "spin_2": a[:, 1, 5],
    }

def contact_window(t, overlap, force):
    """Start and end of contact. By overlap zero crossings (linearly interpolated) when the
    overlap is positive during contact (DEM), else by the span where the force acts."""
    touching = np.flatnonzero(np.abs(force) > 0)
    if len(touching) == 0:
        return np.nan, np.nan
    i0, i1 = touching[0], touching[-1]

    def crossing(i, j):
        if overlap[i] == overlap[j]:
            return t[j]
        return t[i] + (t[j] - t[i]) * (0.0 - overlap[i]) / (overlap[j] - overlap[i])

    start = crossing(i0 - 1, i0) if i0 > 0 and overlap[i0 - 1] <= 0 < overlap[i0] else t[i0]
    end = crossing(i1, i1 + 1) if i1 + 1 < len(t) and overlap[i1] > 0 >= overlap[i1 + 1] else t[i1]
    return start, end


def summarise(tr: dict, first_rows: np.ndarray) -> dict:
    """Restitution, contact duration, peak forces, points in contact, momentum error."""
    m1, m2 = first_rows[0, 11], first_rows[1, 11]
    t = tr["time"]
    start, end = contact_window(t, tr["overlap"], tr["normal_force"])
    i_end = len(t) - 1
    v_rel_0 = tr["velocity_1"][0] - tr["velocity_2"][0]
    v_rel_1 = tr["velocity_1"][i_end] - tr["velocity_2"][i_end]
    # normal and tangent of the contact at maximum overlap: the line of centres turns a little
    # while oblique grains slide, and mid-contact is the symmetric choice
    n0 = tr["normal"][int(np.argmax(tr["overlap"]))]
    t0 = np.array([-n0[1], n0[0]])
    p0 = m1 * tr["velocity_1"][0] + m2 * tr["velocity_2"][0]
    p1 = m1 * tr["velocity_1"][i_end] + m2 * tr["velocity_2"][i_end]
    contact_over = bool(np.isfinite(end) and end < t[-1])
    return {
        "restitution": float(-(v_rel_1 @ n0) / (v_rel_0 @ n0)) if contact_over else float("nan"),
        "contact_start": float(start),
        "contact_duration": float(end - start),
        "peak_normal_force": float(np.max(tr["normal_force"])),
        "peak_tangential_force": float(np.max(np.abs(tr["tangential_force"]))),
        "peak_overlap": float(np.max(tr["overlap"])),
        "max_points_in_contact": int(np.max(tr["points_in_contact_2"])),
        "tangential_velocity_change": float((v_rel_1 - v_rel_0) @ t0),
        "spin_1": float(tr["spin_1"][-1]), "spin_2": float(tr["spin_2"][-1]),
        "momentum_error": float(np.linalg.norm(p1 - p0) / np.linalg.norm(p0)),
        "max_force_asymmetry": float(np.max(tr["force_sum"])),
    }
