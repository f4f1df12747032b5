"""Initial grain states the scenes declare: an impact pair or a seeded random packing.

Every rank builds the same global state from the seed and keeps its own strip's grains.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from .scene import Scene, SceneError


def grain_mass(scene: Scene, radius: np.ndarray):
    rho = scene["grains.density"]
    if scene["grains.mass_model"] == "disk":
        mass = rho * np.pi * radius**2 * scene["grains.thickness"]
        return mass, 0.5 * mass * radius**2
    mass = 4.0 / 3.0 * np.pi * radius**3 * rho
    return mass, 0.4 * mass * radius**2


def impact_pair(scene: Scene):
    """Grain 1 (gid 0) moves at v_n along the line of centres (+x) and v_n tan(theta) across
    it; grain 2 (gid 1) is at rest. Grain 1 starts offset in y by what it drifts before
    touching, so the line of centres is exactly x at first contact."""
    r1, r2 = scene["initial.radii"]
    v_n = scene["initial.normal_speed"]
    v_t = v_n * math.tan(math.radians(scene["initial.impact_angle"]))
    gap = scene["initial.gap"]
    pos = np.array([[-(r1 + r2 + gap), -v_t * gap / v_n], [0.0, 0.0]])
    vel = np.array([[v_n, v_t], [0.0, 0.0]])
    return pos, vel, np.array([r1, r2])


@njit(cache=True)
def _random_sequential(n, radius, lx, ly, seed, max_tries):
    """Random sequential addition, periodic in x, with grains inside 0 < y < ly.

    Cells are at most sqrt(2) R wide, so each holds at most one centre: O(n) expected.
    """
    np.random.seed(seed)
    nx = int(math.ceil(lx / (math.sqrt(2.0) * radius)))
    ny = int(math.ceil(ly / (math.sqrt(2.0) * radius)))
    sx, sy = lx / nx, ly / ny
    reach_x = int(math.ceil(2.0 * radius / sx))
    reach_y = int(math.ceil(2.0 * radius / sy))
    grid = -np.ones((nx, ny), np.int64)
    pos = np.empty((n, 2))
    placed = 0
    tries = 0
    while placed < n and tries < max_tries:
        tries += 1
        x = lx * np.random.random()
        y = radius + (ly - 2.0 * radius) * np.random.random()
        cx = min(nx - 1, int(x / sx))
        cy = min(ny - 1, int(y / sy))
        ok = grid[cx, cy] < 0
        for i in range(cx - reach_x, cx + reach_x + 1):
            for j in range(max(0, cy - reach_y), min(ny, cy + reach_y + 1)):
                b = grid[i % nx, j]
                if ok and b >= 0:
                    ddx = pos[b, 0] - x
                    ddx -= lx * round(ddx / lx)  # nearest periodic image
                    if ddx * ddx + (pos[b, 1] - y) ** 2 < 4.0 * radius * radius:
                        ok = False
        if ok:
            grid[cx, cy] = placed
            pos[placed, 0] = x
            pos[placed, 1] = y
            placed += 1
    return pos[:placed]


def random_pack(scene: Scene):
    n, r = scene["grains.count"], scene["grains.radius"]
    lx, ly = scene["domain.length_x"], scene["domain.length_y"]
    fraction = n * np.pi * r * r / (lx * ly)
    if fraction > 0.55:
        raise SceneError(
            f"grains.count = {n} grains of radius {r} m fill {fraction:.3f} of the cell, more than a "
            f"random packing can place (about 0.55); lower grains.count or enlarge the cell")
    pos = _random_sequential(n, r, lx, ly, scene["scene.seed"], 2000 * n + 10000)
    if len(pos) < n:
        raise SceneError(f"could only place {len(pos)} of grains.count = {n} grains without overlap "
                         f"(seed {scene['scene.seed']}); lower grains.count or enlarge the cell")
    vel = np.zeros((n, 2))
    if scene["initial.velocity"] == "linear_shear":
        if scene["domain.y_boundary"] == "lees_edwards":
            vel[:, 0] = scene["domain.shear_rate"] * (pos[:, 1] - 0.5 * ly)
        else:
            vb, vt = scene["domain.wall_velocity_bottom"], scene["domain.wall_velocity_top"]
            vel[:, 0] = vb + (vt - vb) * pos[:, 1] / ly
    if scene["initial.fluctuation"] > 0:
        rng = np.random.default_rng(scene["scene.seed"])
        vel += rng.normal(0.0, scene["initial.fluctuation"], vel.shape)
    return pos, vel, np.full(n, r)


def check_no_overlap(pos, radius, length_x=None):
    """Refuse an initial state with overlapping grains, naming the first pair."""
    from .physics.neighbours import neighbour_lists
    n = len(pos)
    p = pos.copy()
    gid = np.arange(n)
    if length_x is not None:  # include periodic images across x
        near = np.flatnonzero(p[:, 0] < 4 * radius.max())
        p = np.vstack([p, p[near] + [length_x, 0.0]])
        gid = np.concatenate([gid, near])
        radius = np.concatenate([radius, radius[near]])
    start, index = neighbour_lists(p, radius, gid, n, len(p), 0.0, 2.0 * radius.max())
    for a in range(n):
        for b in index[start[a]:start[a + 1]]:
            d = np.hypot(*(p[b] - p[a]))
            raise SceneError(f"initial grains {a} and {gid[b]} overlap by {radius[a] + radius[b] - d:.3g} m; "
                             "move them apart (initial.gap) or lower grains.count")



@dataclasses.dataclass
class InitialState:
    """Grains to start from, global ids 0..N-1 in row order: positions pos (N, 2) [m],
    velocities vel (N, 2) [m/s], radii radius (N,) [m], and optionally angles angle (N,)
    [rad] and spins spin (N,) [rad/s] (zero if omitted). Masses and moments of inertia follow
    from the scene (grains.density, grains.mass_model). The arrays are taken as given:
    overlapping grains start pushing apart (the guards stop an overlap beyond
    guards.max_overlap_fraction)."""
    pos: np.ndarray
    vel: np.ndarray
    radius: np.ndarray
    angle: np.ndarray | None = None
    spin: np.ndarray | None = None

    def __post_init__(self):
        self.pos = np.array(self.pos, np.float64, ndmin=2)
        n = len(self.pos)
        self.vel = np.array(self.vel, np.float64, ndmin=2)
        self.radius = np.array(self.radius, np.float64, ndmin=1)
        shapes = {"pos": (n, 2), "vel": (n, 2), "radius": (n,)}
        for name in ("angle", "spin"):
            if getattr(self, name) is not None:
                setattr(self, name, np.array(getattr(self, name), np.float64, ndmin=1))
                shapes[name] = (n,)
        for name, shape in shapes.items():
            a = getattr(self, name)
            if a.shape != shape:
                raise ValueError(f"InitialState: {name} has shape {a.shape}, expected {shape} "
                                 f"(pos has {n} grains)")
            if not np.isfinite(a).all():
                raise ValueError(f"InitialState: {name} has non-finite values")
        if n == 0:
            raise ValueError("InitialState: no grains (pos is empty)")
        if not (self.radius > 0).all():
            raise ValueError("InitialState: every radius must be > 0")


def from_scene(s: Scene) -> InitialState:
    """The initial state the scene declares (initial.kind), checked for overlaps."""
    if s["initial.kind"] == "impact_pair":
        if s["domain.y_boundary"] != "none":
            raise SceneError(f"{s.source}: initial.kind = 'impact_pair' needs domain.y_boundary = 'none'")
        pos, vel, radius = impact_pair(s)
        check_no_overlap(pos, radius)
    else:
        if s["domain.y_boundary"] == "none":
            raise SceneError(f"{s.source}: initial.kind = 'random_pack' needs domain.y_boundary = "
                             "'walls' or 'lees_edwards'")
        pos, vel, radius = random_pack(s)
        check_no_overlap(pos, radius, s["domain.length_x"])
    return InitialState(pos, vel, radius)
