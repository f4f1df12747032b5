"""The compiled step loop's entry point for DEM with walls (physics/steploop.py): its own
module, so that a scene without walls never imports the wall kernels."""
from numba import njit

from .steploop import steps
from .walls import dem_forces_walls


@njit(inline="always")
def dem_walls_call(args, old, new, dt, sums):
    rows, lists, walls, law = args
    dem_forces_walls(rows, lists, walls, law, old, new, dt, sums)


@njit(cache=True)
def dem_walls_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, rows, lists, walls,
                    law):
    return steps(dem_walls_call, n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace,
                 (rows, lists, walls, law))
