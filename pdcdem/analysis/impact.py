"""Impact diagnostics of a two-grain collision (paper Figs. 7-10, 14; docs/model.md).

Forces are those on grain 2 (gid 1), split along the line of centres: n points from grain 2
towards grain 1, F_n = -F.n (> 0 pushes the grains apart), F_t = F.t with t = (-n_y, n_x).
Velocity changes (restitution, tangential change) are taken along the line of centres at
maximum overlap, with relative velocities of grain 1 with respect to grain 2.
"""
from __future__ import annotations

import numpy as np

FIELDS = ("gid", "pos", "vel", "spin", "force", "torque")


class ImpactRecorder:
    wants_point_forces = True

    def __init__(self, surface_force_time: float):
        self.surface_force_time = surface_force_time
        self.rows = []
        self.surface = None
        self.surface_taken = False  # the same on every rank: _surface gathers collectively
        self.summary = None

    def start(self, sim):
        self._record(sim)

    def after_step(self, sim):
        self._record(sim)
        if not self.surface_taken and sim.t >= self.surface_force_time and sim.dcdem:
            self.surface_taken = True
            self._surface(sim)

    def _record(self, sim):
        g = sim.grains
        cp = sim.contact_points if len(sim.contact_points) == len(g) else np.zeros(len(g))
        cols = np.c_[g.gid, g.pos, g.vel, g.spin, g.force, g.torque, cp, g.radius, g.mass] if len(g) else np.zeros((0, 12))
        rows = sim.strips.gather_rows(cols)
        if rows is not None:
            rows = rows[np.argsort(rows[:, 0])]
            self.rows.append((sim.t, rows))

    def _surface(self, sim):
        """F_A^i and alpha_A^i along the surface of each grain at surface_force_time (Fig. 7-8)."""
        g = sim.grains
        cols = np.zeros((0, 5))
        if len(g):
            n_p = sim.n_points
            theta = g.angle[:, None] + 2 * np.pi * np.arange(n_p)[None, :] / n_p
            normal = np.stack([np.cos(theta), np.sin(theta)], -1)
            fn = -np.sum(sim.point_force * normal, -1)
            ft = sim.point_force[..., 1] * normal[..., 0] - sim.point_force[..., 0] * normal[..., 1]
            cols = np.c_[np.repeat(g.gid, n_p), theta.ravel(), fn.ravel(), ft.ravel(), sim.point_alpha.ravel()]
        rows = sim.strips.gather_rows(cols)
        if rows is not None:
            rows = rows[np.argsort(rows[:, 0], kind="stable")]  # by grain id, points in order
            self.surface = {"time": sim.t, "gid": rows[:, 0].astype(int), "angle": rows[:, 1],
                            "normal_force": rows[:, 2], "tangential_force": rows[:, 3], "alpha": rows[:, 4]}

    def traces(self) -> dict:
        t = np.array([r[0] for r in self.rows])
        a = np.stack([r[1] for r in self.rows])  # (steps, 2 grains, cols)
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

    def finish(self, sim):
        if sim.strips.rank != 0:
            return
        tr = self.traces()
        self.summary = summarise(tr, self.rows[0][1])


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
