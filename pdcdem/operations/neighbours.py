"""The neighbour schedule: Verlet lists and halos (neighbours.skin), rebuilt only when a
grain may have come within reach of one not in its list.

Lists and halos are built with the reach widened by the skin and kept until a grain has
moved half of it, a decision taken collectively, so every rank rebuilds at the same step.
Only a build folds grains into the cell, migrates them and balances the strips; in between,
the halo copies are refreshed in place every step. The schedule depends on the trajectory
alone, and a checkpoint stores the positions of the last build, so a restarted run rebuilds
(and folds) exactly where the uninterrupted one does.

What the force computation reads is left on the Simulation: `asm` (owned and halo grains),
`lists` (pair_lists), `plan` (the halo's refresh plan) and, with walls, `wall_near`.
"""
from __future__ import annotations

import time

import numpy as np

from ..physics.integrate import kick_factors
from ..physics.neighbours import entry_owners, max_displacement, sheared_displacement, spatial_order
from ..state import Assembled

# default Verlet skin, in units of the smallest radius: fewer rebuilds against longer lists
SKIN_RADII = 0.3
# steps between spatial sorts of the owned grains (at the next list build; LAMMPS's atom sort
# default): grains mix slowly, and a sort gathers every field of every grain
SORT_EVERY = 1000
# Lees-Edwards: the streaming along x the halo's periodic images cover between builds, in
# skins (more images against fewer builds forced by the flow alone)
STREAM_SKINS = 16


def pair_lists(lists):
    """(start, index, owner, touching) from neighbour_lists' (start, index): the owner of
    each entry and a buffer for the entries that may touch (the pair kernels read the
    lists flat)."""
    start, index = lists
    return start, index, entry_owners(start), np.empty(len(index), np.int64)


class NeighbourSchedule:
    """Owns the Verlet schedule of a Simulation: `skin`, the step of the last build
    (`build_step`, `t_build`), the number of builds (`rebuilds`, the same on every rank) and
    the largest displacement since the build that the guard predicted for the next drift
    (`predicted_move`, exact: the guard's pass uses the drift's own operations)."""

    def __init__(self, sim, skin: float | None, min_radius: float):
        self.sim = sim
        self.skin = float(SKIN_RADII * min_radius if skin is None else skin)
        self.balance_every = sim.scene["parallel.balance_every"]
        self.rebuilds = 0
        self.balanced_at = self.sorted_at = 0
        self.predicted_move = None
        # a Lees-Edwards cell's D after the next drift (guard.next_sheared), with the step it is for
        self.predicted_sheared = None
        self.build_step, self.t_build = 0, 0.0

    @property
    def predicts_sheared(self) -> bool:
        """The guard predicts the sheared rebuild test's D (a Lees-Edwards cell whose grains
        only drift between the guard and the test: no barostat rescale, no test fault)."""
        sim = self.sim
        return sim.strips.ring and sim.boundary is None and sim.fault is None

    def start(self, build_step: int = 0):
        """Sort, build the halo and lists of the positions at `build_step` (pos_ref) and
        refresh the halo: at the start, and at a restore with the checkpoint's last build."""
        sim = self.sim
        self.predicted_move = self.predicted_sheared = None
        self.balanced_at = sim.step_count
        self.sort()
        # a barostat restored from a checkpoint: the halo of its last build, in that build's box
        box, built = sim.strips.box, getattr(sim.boundary, "build_box", None)
        if built is not None:
            sim.strips.box = built
        self.build(build_step)
        sim.strips.box = box
        self.refresh()

    def after_move(self):
        """Rebuild the lists and the halo if a grain has moved too far (folding, migrating and
        balancing then), else refresh the halo copies in place; surface points follow."""
        sim = self.sim
        t0 = time.perf_counter()
        lists = sim.timers["neighbours"]
        if self.rebuild_due():
            self.rebuild()
        self.refresh()
        sim.timers["halo"] += time.perf_counter() - t0 - (sim.timers["neighbours"] - lists)

    def rebuild_due(self) -> bool:
        """Collective: some grain may have come within reach of one not in its list. A pair's
        distance changes by at most the two grains' displacements since the build, plus, across
        the Lees-Edwards seam, the growth of dX; the lists hold pairs up to one skin beyond reach.
        The largest displacement is the one the last guard reduced (its pass predicted this
        drift with the drift's own operations, so it is exact); after a restore it is reduced
        here."""
        sim = self.sim
        if self.skin == 0.0 or sim.strips.edges_moved:
            return True
        if sim.strips.ring:
            self.predicted_move = None
            predicted, self.predicted_sheared = self.predicted_sheared, None
            return self._sheared_due(predicted[1] if predicted and predicted[0] == sim.step_count else None)
        moved, self.predicted_move = self.predicted_move, None
        if moved is None:
            g = sim.grains
            moved = sim.strips.max([max_displacement(g.pos, g.pos_ref, len(g))])[0]
        extra = 0.0
        if sim.boundary is not None:  # a wall-grain distance changes by both displacements too
            moved = max(moved, sim.boundary.moved)
            # a barostat's cell: this step's affine rescale (not in the guard's prediction) and
            # the seam copies' y shift by the change of L_y since the build
            extra = getattr(sim.boundary, "rescale_margin", 0.0)
        seam = abs(sim.strips.seam_growth(sim.plan.box, sim.t, self.t_build)) if sim.strips.ring else 0.0
        return 2.0 * moved + seam + extra > self.skin

    def _sheared_due(self, d: float | None = None) -> bool:
        """The rebuild test of a Lees-Edwards cell, in sheared coordinates. A grain's motion
        since the build is split into the affine shear flow gamma_dot (y_ref - L_y/2) dt_b
        along x and the rest, of largest size D (reduced over the ranks). Two grains within
        reach at t were within reach + 2 D + gamma_dot dt_b |dy| at the build, |dy| < reach
        + 2 D; a seam copy follows the same flow (dX grows at gamma_dot L_y, the flow's jump
        across the cell), so the seam adds nothing. The streaming itself, up to gamma_dot
        (L_y/2 + skin) dt_b along x, is what the halo's periodic x images must cover
        (x_margin beyond their reach): the lists then last while the grains' motion relative
        to the flow is small, not while the flow carries the top and bottom rows half a skin
        (which in fast shear was every step or two). d: D as the last guard reduced it
        (guard.next_sheared, exact), else reduced here."""
        sim = self.sim
        g, box = sim.grains, sim.plan.box
        dt_b = sim.t - self.t_build
        strain = abs(box.shear_rate * dt_b)
        if d is None:
            d = sim.strips.max([sheared_displacement(g.pos, g.pos_ref, len(g), box.shear_rate * dt_b,
                                                     0.5 * box.length_y)])[0]
        # a barostat's cell: its rescale this step and the seam copies' y shift, and dX's
        # growth beyond the flow's gamma_dot L_y dt_b of the build's height
        extra = getattr(sim.boundary, "rescale_margin", 0.0)
        extra += abs(sim.strips.seam_growth(box, sim.t, self.t_build) - box.le_velocity * dt_b)
        near = 2.0 * d + strain * (sim.reach + self.skin + 2.0 * d) + extra
        stream = d + strain * (0.5 * box.length_y + self.skin) + extra
        return near > self.skin or stream > self.x_margin

    @property
    def x_margin(self) -> float:
        """How far beyond the halo's reach the periodic x images are taken (Lees-Edwards: the
        streaming a grain may do between builds, STREAM_SKINS skins, at most what keeps a grain
        from meeting two images of one neighbour); 0 otherwise."""
        sim = self.sim
        if not sim.strips.ring:
            return 0.0
        return max(0.0, min(STREAM_SKINS * self.skin, 0.5 * sim.box.length_x - sim.reach - self.skin))

    def rebuild(self):
        sim = self.sim
        g = sim.grains
        sim.strips.follow_height()  # a barostat's cell: the strips span its current height
        sim.strips.apply_box(g, sim.t)
        every = self.balance_every
        if every and sim.step_count - self.balanced_at >= every:  # at the same builds on every rank
            self.balanced_at = sim.step_count
            sim.strips.balance(g.pos[:, 1], 1.0 + sim.contact_points)
        sim.grains = sim.strips.migrate(g)
        if sim.step_count - self.sorted_at >= SORT_EVERY:
            self.sort()
        sim.grains.pos_ref[:] = sim.grains.pos
        self.build(sim.step_count)

    def sort(self):
        """Put the owned grains in spatial order (rows of cells one reach high), so that
        neighbours sit close in memory: the kernels' reads of a neighbour then mostly hit the
        cache. Forces are summed in global-id order, so the order of the rows changes no result."""
        sim = self.sim
        g = sim.grains
        self.sorted_at = sim.step_count
        if len(g) > 1:
            sim.grains = g.take(spatial_order(g.pos, sim.reach + self.skin))

    def build(self, step: int):
        """Halo and neighbour lists for the positions at the build of `step` (pos_ref), into
        new assembled arrays; a restore calls it with the checkpoint's last build."""
        sim = self.sim
        g = sim.grains
        self.build_step, self.t_build = step, step * sim.dt
        sim.strips.x_margin = self.x_margin
        alone = sim.strips.alone and len(g)
        t0 = time.perf_counter()
        lists = None
        if alone:  # halo, assembled rows and lists in one kernel
            sim.plan, sim.asm, lists = sim.strips.build_alone(g, self.t_build, sim.margin + self.skin,
                                                              sim.reach + self.skin)
        elif len(g):  # the halo's exchange, then the same in one kernel
            sim.plan, received = sim.strips.exchange_halo(g, self.t_build)
            t0 = time.perf_counter()
            sim.asm, lists = sim.strips.assemble_linked(g, sim.plan, received, sim.margin + self.skin,
                                                        sim.reach + self.skin)
        else:  # no grains here: the halo (its exchange is collective), no lists
            sim.plan, halo, _ = sim.strips.build_halo(g, self.t_build)
            t0 = time.perf_counter()
            sim.asm = Assembled.around(g, halo)
        # the rows are fixed until the next build: the kicks' h/m and h/J per grain now
        integrator = sim.integrator
        integrator.kick = kick_factors(0.5 * sim.dt if integrator.verlet else sim.dt, g.mass, g.inertia)
        if len(sim.walls):  # the owned grains the wall kernels loop over
            from ..physics.walls import wall_candidates
            sim.wall_near = wall_candidates(g.pos_ref, g.radius, sim.walls, self.skin)
            if sim.boundary is not None:  # not the wall grains on the wall lines
                sim.wall_near = sim.boundary.is_free(sim.wall_near, g.mass)
        # pair_lists' (start, index, owner, touching)
        sim.lists = None if lists is None else (*lists, np.empty(len(lists[1]), np.int64))
        self.rebuilds += 1
        sim.timers["neighbours"] += time.perf_counter() - t0

    def adopt(self, made, steps, folds: int):
        """The list builds the compiled loop made itself at `steps` (physics/steploop.py
        build_lists, NeighbourSchedule.rebuild's operations on one rank alone, the sort left to
        Python): the last one's arrays, `made`, become the schedule's as build() leaves them,
        with the counts and the balance schedule every build keeps (on one rank the balance
        itself moves nothing). The kicks' factors and the walls' rows are those of the same rows."""
        sim = self.sim
        g = sim.grains
        src, shift, *rows, vel_jump, start, index, owner, touching, slot, kept, damping, near = made
        every = self.balance_every
        for s in steps:
            if every and s - self.balanced_at >= every:
                self.balanced_at = int(s)
        s = int(steps[-1])
        self.build_step, self.t_build = s, s * sim.dt
        sim.plan, sim.asm = sim.strips.alone_plan(g, self.t_build, src, shift, rows)
        sim.lists = (start, index, owner, touching)
        if len(sim.walls):
            sim.wall_near = near
        sim.strips.counters["x_folds"] += folds
        self.rebuilds += len(steps)
        sim.forces.adopt(sim, vel_jump, slot, kept, damping)

    def refresh(self):
        """Halo copies from their owners' current state (the force kernels then place the rigid
        surface points of the grains they need from position and angle)."""
        sim = self.sim
        sim.strips.refresh_halo(sim.plan, sim.asm, sim.t)
