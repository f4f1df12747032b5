"""The compiled step loop's entry points for DCDEM, without and with walls
(physics/steploop.py): their own module, so that a DEM scene never imports the DCDEM kernels."""
import math

from numba import njit

from .steploop import (Books, Images, Motion, Outputs, Plan, begin_forces, book, drift, finish, pick, sums_of,
                       take_seam)
from .dcdem import dcdem_forces, dcdem_forces_walls


@njit(cache=True)
def dcdem_steps(n, moved, plan, motion, images, forces, hists, out, buf, books, trace, rows, surface, lists, law):
    plan, motion, images, out, books = Plan(*plan), Motion(*motion), Images(*images), Outputs(*out), Books(*books)
    placed = surface[3]  # Surface.placed: no point is placed at the start of a step
    done, alarm, taken = 0, 0, 0
    for k in range(n):
        s = plan.step0 + k + 1
        (f_old, t_old), (f_new, t_new) = pick(k, forces[0], forces[1]) if plan.verlet else (forces[0], forces[0])
        old, new = pick(k, hists[0], hists[1])
        if k > 0 or not plan.resume:
            if drift(plan, motion, images, f_old, t_old, moved, s):
                return done, moved, alarm, taken, True
        begin_forces(out)
        placed[:] = 0
        dcdem_forces(rows, surface, lists, law, old, new, plan.dt, sums_of(f_new, t_new, out))
        take_seam(plan, books, out, k)
        alarm, moved2 = finish(plan, motion, out, f_new, t_new, f_old, t_old, buf)
        moved = math.sqrt(moved2)
        done = k + 1
        if alarm:
            break
        taken = book(books, out, motion, trace, f_new, t_new, k, s, taken)
    return done, moved, alarm, taken, False


@njit(cache=True)
def dcdem_walls_steps(n, moved, plan, motion, images, forces, hists, out, buf, books, trace, rows, surface, lists,
                      walls, law):
    plan, motion, images, out, books = Plan(*plan), Motion(*motion), Images(*images), Outputs(*out), Books(*books)
    placed = surface[3]
    done, alarm, taken = 0, 0, 0
    for k in range(n):
        s = plan.step0 + k + 1
        (f_old, t_old), (f_new, t_new) = pick(k, forces[0], forces[1]) if plan.verlet else (forces[0], forces[0])
        old, new = pick(k, hists[0], hists[1])
        if k > 0 or not plan.resume:
            if drift(plan, motion, images, f_old, t_old, moved, s):
                return done, moved, alarm, taken, True
        begin_forces(out)
        placed[:] = 0
        dcdem_forces_walls(rows, surface, lists, walls, law, old, new, plan.dt, sums_of(f_new, t_new, out))
        take_seam(plan, books, out, k)
        alarm, moved2 = finish(plan, motion, out, f_new, t_new, f_old, t_old, buf)
        moved = math.sqrt(moved2)
        done = k + 1
        if alarm:
            break
        taken = book(books, out, motion, trace, f_new, t_new, k, s, taken)
    return done, moved, alarm, taken, False
