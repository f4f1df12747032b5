"""The compiled step loop's entry point for DEM with walls (physics/steploop.py): its own
module, so that a scene without walls never imports the wall kernels."""
from numba import njit

import numpy as np

from ..contact.law import law_of
from .bundles import History, Lists, Rows, Walls
from .steploop import build_lists, pair_call, steps
from .walls import wall_candidates, wall_forces


@njit(inline="always")
def dem_walls_call(args, old, new, dt, force, torque, out):
    """walls.dem_forces_walls: the loop's force call on arrays, as steploop.dem_call."""
    walls_call(Rows(*args[0]), Lists(*args[1]), Walls(*args[2]), law_of(args[3]), History(*old), History(*new), dt,
               force, torque, out)


@njit(inline="always")
def walls_call(rows, lists, walls, law, old, new, dt, force, torque, out):
    pair_call(rows, lists, law, old, new, dt, force, torque, out)
    wall_forces(rows.pos, rows.vel, rows.spin, rows.radius, rows.mass, rows.gid, walls.lines, walls.near, law,
                old.count, old.partner, old.point, old.xi, old.weight, new.count, new.partner, new.point, new.xi,
                new.weight, force, torque, out.wall_force, out.wall_sum, out.stats, out.energy, out.contact_log,
                out.contact_count, dt)


@njit(inline="always")
def dem_walls_build(build, motion, images, args, s):
    """The loop's list build with walls (steploop.build_lists), then the wall list (wall_list).
    Returns the new force bundles and `made` with that list."""
    rows, lists, walls, law = args
    motion, images, rows, lists, made = build_lists(build, motion, images, s, False)
    near = wall_list(build, motion, walls[0])
    return motion, images, (rows, lists, (walls[0], near), law), (*made, near)


@njit(inline="always")
def wall_list(build, motion, lines):
    """NeighbourSchedule.build's wall list after the loop's build (DEM's and DCDEM's): the
    owned grains near a wall (wall_candidates), only the free ones beside rough walls
    (Boundary.is_free)."""
    m = motion
    near = wall_candidates(m.pos_ref, m.radius, lines, build.skin)
    if build.free_only:
        keep = np.empty(len(near), np.int64)
        k = 0
        for a in near:
            if np.isfinite(m.mass[a]):
                keep[k] = a
                k += 1
        near = keep[:k]
    return near


@njit(cache=True)
def dem_walls_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows, lists,
                    walls, law):
    return steps(dem_walls_call, dem_walls_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books,
                 trace, build, (rows, lists, walls, law))
