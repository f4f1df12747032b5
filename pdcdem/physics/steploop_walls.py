"""The compiled step loop's entry point for DEM with walls (physics/steploop.py): its own
module, so that a scene without walls never imports the wall kernels."""
import math

from numba import njit

from .steploop import (Books, Images, Motion, Outputs, Plan, begin_forces, book, drift, finish, pick, sums_of,
                       take_seam)
from .walls import dem_forces_walls


@njit(cache=True)
def dem_walls_steps(n, moved, plan, motion, images, forces, hists, out, buf, books, trace, rows, lists, walls, law):
    plan, motion, images, out, books = Plan(*plan), Motion(*motion), Images(*images), Outputs(*out), Books(*books)
    done, alarm, taken = 0, 0, 0
    for k in range(n):
        s = plan.step0 + k + 1
        (f_old, t_old), (f_new, t_new) = pick(k, forces[0], forces[1]) if plan.verlet else (forces[0], forces[0])
        old, new = pick(k, hists[0], hists[1])
        if k > 0 or not plan.resume:
            if drift(plan, motion, images, f_old, t_old, moved, s):
                return done, moved, alarm, taken, True
        begin_forces(out)
        dem_forces_walls(rows, lists, walls, law, old, new, plan.dt, sums_of(f_new, t_new, out))
        take_seam(plan, books, out, k)
        alarm, moved2 = finish(plan, motion, out, f_new, t_new, f_old, t_old, buf)
        moved = math.sqrt(moved2)
        done = k + 1
        if alarm:
            break
        taken = book(books, out, motion, trace, f_new, t_new, k, s, taken)
    return done, moved, alarm, taken, False
