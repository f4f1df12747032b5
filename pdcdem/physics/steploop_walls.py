"""The compiled step loop's entry point for DEM with walls (physics/steploop.py): its own
module, so that a scene without walls never imports the wall kernels."""
from numba import njit

import numpy as np

from .steploop import build_lists, steps
from .walls import dem_forces_walls, wall_candidates


@njit(inline="always")
def dem_walls_call(args, old, new, dt, sums):
    rows, lists, walls, law = args
    dem_forces_walls(rows, lists, walls, law, old, new, dt, sums)


@njit(inline="always")
def dem_walls_build(build, motion, images, args, s):
    """The loop's list build with walls (steploop.build_lists), then NeighbourSchedule.build's
    wall list: the owned grains near a wall (wall_candidates), only the free ones beside rough
    walls (Boundary.is_free). Returns the new force bundles and `made` with that list."""
    rows, lists, walls, law = args
    motion, images, rows, lists, made = build_lists(build, motion, images, s)
    m = motion
    near = wall_candidates(m.pos_ref, m.radius, walls[0], build.skin)
    if build.free_only:
        keep = np.empty(len(near), np.int64)
        k = 0
        for a in near:
            if np.isfinite(m.mass[a]):
                keep[k] = a
                k += 1
        near = keep[:k]
    return motion, images, (rows, lists, (walls[0], near), law), (*made, near)


@njit(cache=True)
def dem_walls_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows, lists,
                    walls, law):
    return steps(dem_walls_call, dem_walls_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books,
                 trace, build, (rows, lists, walls, law))
