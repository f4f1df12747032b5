"""The compiled step loop's entry points for DCDEM, without and with walls
(physics/steploop.py): their own module, so that a DEM scene never imports the DCDEM kernels."""
import numpy as np
from numba import njit

from .steploop import build_lists, steps, sums_of
from .steploop_walls import wall_list
from .dcdem import dcdem_forces, dcdem_forces_walls


@njit(inline="always")
def dcdem_call(args, old, new, dt, force, torque, out):
    rows, surface, lists, law = args
    surface[3][:] = 0  # Surface.placed: no point is placed at the start of a step
    dcdem_forces(rows, surface, lists, law, old, new, dt, sums_of(force, torque, out))


@njit(inline="always")
def dcdem_walls_call(args, old, new, dt, force, torque, out):
    rows, surface, lists, walls, law = args
    surface[3][:] = 0
    dcdem_forces_walls(rows, surface, lists, walls, law, old, new, dt, sums_of(force, torque, out))


@njit(inline="always")
def new_surface(surface, n_all):
    """The Surface of a build's assembled rows, as Assembled's: points unset (the kernels
    place those they read, every step) and no point placed."""
    n_p = surface[0].shape[1]
    return (np.empty((n_all, n_p, 2)), surface[1], surface[2], np.zeros(n_all, np.uint8), surface[4], surface[5],
            surface[6])


@njit(inline="always")
def dcdem_build(build, motion, images, args, s):
    """The loop's list build for dcdem_steps (steploop.build_lists, with forces.py's DCDEM
    packs) and its surface: the new force bundles, and `made` (its wall list empty)."""
    rows, surface, lists, law = args
    motion, images, rows, lists, made = build_lists(build, motion, images, s, True)
    surface = new_surface(surface, len(images.pos))
    return motion, images, (rows, surface, lists, law), (*made, np.empty(0, np.int64))


@njit(inline="always")
def dcdem_walls_build(build, motion, images, args, s):
    """dcdem_build, then the wall list (steploop_walls.wall_list, DEM's)."""
    rows, surface, lists, walls, law = args
    motion, images, rows, lists, made = build_lists(build, motion, images, s, True)
    surface = new_surface(surface, len(images.pos))
    near = wall_list(build, motion, walls[0])
    return motion, images, (rows, surface, lists, (walls[0], near), law), (*made, near)


@njit(cache=True)
def dcdem_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows, surface,
                lists, law):
    return steps(dcdem_call, dcdem_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace,
                 build, (rows, surface, lists, law))


@njit(cache=True)
def dcdem_walls_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows,
                      surface, lists, walls, law):
    return steps(dcdem_walls_call, dcdem_walls_build, n, moved, plan, motion, images, wall, forces, hists, out, buf,
                 books, trace, build, (rows, surface, lists, walls, law))
