"""The compiled step loop's entry points for DCDEM, without and with walls
(physics/steploop.py): their own module, so that a DEM scene never imports the DCDEM kernels."""
import numpy as np
from numba import njit

from ..contact.law import law_of
from .bundles import History, Lists, Rows, Surface, Walls
from .steploop import build_lists, steps, sums_of
from .steploop_walls import wall_list
from .dcdem import pair_forces_of
from .walls import dcdem_wall_forces


@njit(inline="always")
def dcdem_call(args, old, new, dt, force, torque, out):
    """dcdem.dcdem_forces: the loop's force call, on arrays (as steploop.dem_call). (The pair
    kernel places its arcs in scratch of its own: only the wall kernel reads Surface.placed.)"""
    pair_forces_of(Rows(*args[0]), Surface(*args[1]), Lists(*args[2]), law_of(args[3]), History(*old), History(*new),
                   dt, sums_of(force, torque, out))


@njit(inline="always")
def dcdem_walls_call(args, old, new, dt, force, torque, out):
    """dcdem.dcdem_forces_walls, the pair forces on arrays."""
    args[1][3][:] = 0  # Surface.placed: the wall kernel has placed no grain's points this step
    rows, surface, walls, law = Rows(*args[0]), Surface(*args[1]), Walls(*args[3]), law_of(args[4])
    old, new, sums = History(*old), History(*new), sums_of(force, torque, out)
    pair_forces_of(rows, surface, Lists(*args[2]), law, old, new, dt, sums)
    dcdem_wall_forces(rows, surface, walls, law, old, new, dt, sums)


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
