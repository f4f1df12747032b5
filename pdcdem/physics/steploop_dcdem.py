"""The compiled step loop's entry points for DCDEM, without and with walls
(physics/steploop.py): their own module, so that a DEM scene never imports the DCDEM kernels."""
from numba import njit

from .steploop import no_build, steps, sums_of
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


@njit(cache=True)
def dcdem_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows, surface,
                lists, law):
    return steps(dcdem_call, no_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace,
                 build, (rows, surface, lists, law))


@njit(cache=True)
def dcdem_walls_steps(n, moved, plan, motion, images, wall, forces, hists, out, buf, books, trace, build, rows,
                      surface, lists, walls, law):
    return steps(dcdem_walls_call, no_build, n, moved, plan, motion, images, wall, forces, hists, out, buf, books,
                 trace, build, (rows, surface, lists, walls, law))
