"""The guard: a collective check at the end of every step, with the same verdict, and the
same message, on every rank.

The step's last pass over the grains (the velocity Verlet correction, or physics/guard.py's
own pass) fills the guard's buffer and says whether anything needs a closer look; on more
than one rank one collective reduces it, together with the step's statistics and the
largest displacement the next drift gives (for the neighbour schedule's rebuild test). The
message is only formatted when there is something to say.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics.bundles import ST_LOST_CENTRE, ST_MAX_OVERLAP, ST_MAX_OVERLAP_GID, ST_MAX_POINTS, STATS_SIZE
from ..physics.guard import (GF_ALARM, GF_LOST_CENTRE, GF_MAX_POINTS, GF_MOVED, GF_NONFINITE, GF_OVERFLOW, GF_OVERLAP,
                             GF_STOP, GUARD_FLAGS, guard_pass, next_sheared2)


class SimulationError(RuntimeError):
    """A run stopped by a guard; raised identically on every rank."""


class Guard:
    """The per-step check of a Simulation: non-finite state, overlap beyond
    guards.max_overlap_fraction, spring-history overflow, a requested stop (collective), and
    the one-time warning of lost contact centres (DCDEM)."""

    def __init__(self, sim):
        self.sim = sim
        self.buf = np.zeros(STATS_SIZE + GUARD_FLAGS)
        self.overlap_limit = float(sim.scene["guards.max_overlap_fraction"])
        self.warned_lost_centre = False

    def check(self):
        """Collective, on the final state of the step: sets sim.stats (reduced) and
        sim.stop_requested, the neighbour schedule's predicted displacement, and raises
        SimulationError on every rank if the state is bad."""
        sim = self.sim
        g, stats, checked, buf = sim.grains, sim._stats_local, sim._checked, self.buf
        if checked is None:  # not taken by the velocity Verlet correction (semi-implicit Euler, a start)
            checked = guard_pass(len(g), g.pos, g.vel, g.spin, g.force, g.torque, sim.integrator.kick[0], g.pos_ref,
                                 sim.dt, stats, float(sim.stop_signal), self.overlap_limit, self.warned_lost_centre,
                                 buf)
        sim._checked = None
        alarm, moved = checked
        nb = sim.neighbours
        sheared = self.next_sheared(sim) if nb.predicts_sheared else None
        if sim.strips.size > 1:
            if sheared is not None:  # a ring's rebuild test reads the sheared one, not the plain one
                buf[STATS_SIZE + GF_MOVED] = sheared
            walls = sim.boundary if getattr(sim.boundary, "reduced_by_guard", False) else None
            if walls is None:
                buf = sim.strips.guard_reduction(buf, STATS_SIZE)
            else:  # the fixed walls' total force in the same collective (Boundary.reduced_by_guard)
                buf, total = sim.strips.guard_reduction(buf, STATS_SIZE, sim.wall_sum)
                walls.take_total(total)
            flags = buf[STATS_SIZE:]
            alarm, moved = flags[GF_ALARM], flags[GF_MOVED]
            stats = buf[:STATS_SIZE]
            stats[ST_MAX_OVERLAP], stats[ST_MAX_POINTS] = flags[GF_OVERLAP], flags[GF_MAX_POINTS]
            if sheared is not None:
                sheared, moved = moved, math.inf  # (the plain displacement was not reduced)
        sim.stats = stats
        nb.predicted_move = math.sqrt(moved)  # for the next step's rebuild test
        # a Lees-Edwards cell's, for the next step only (the compiled loop does not keep it)
        nb.predicted_sheared = None if sheared is None else (sim.step_count + 1, math.sqrt(sheared))
        if alarm:
            self.alarm(buf[STATS_SIZE:])

    def next_sheared(self, sim) -> float:
        """This rank's squared displacement relative to the shear flow after the next drift
        (NeighbourSchedule._sheared_due's D, at that step's time)."""
        g, box, nb = sim.grains, sim.plan.box, sim.neighbours
        strain = box.shear_rate * ((sim.step_count + 1) * sim.dt - nb.t_build)  # as the step computes sim.t - t_build
        return next_sheared2(len(g), g.pos, g.vel, g.force, sim.integrator.kick[0], g.pos_ref, sim.dt, strain,
                             0.5 * box.length_y)

    def alarm(self, flags):
        """What the guard stops on (or warns of), from the reduced flags: the same on every rank."""
        sim = self.sim
        stats, limit = sim._stats_local, self.overlap_limit
        sim.stop_requested = bool(flags[GF_STOP])
        where = f"step {sim.step_count} (t = {sim.t:.6g} s)"
        if flags[GF_NONFINITE]:
            bad = self.first_bad_gid()
            raise SimulationError(f"{where}: non-finite position, velocity or force on grain {bad}; "
                                  "lower dt (time.steps_per_collision) or check the contact parameters")
        if flags[GF_OVERLAP] > limit:
            mine = stats[ST_MAX_OVERLAP] == flags[GF_OVERLAP]
            gid, rank = sim.strips.locate(stats[ST_MAX_OVERLAP_GID] if mine else math.inf)
            raise SimulationError(f"{where}: grain {int(gid)} (rank {rank}) overlaps by {flags[GF_OVERLAP]:.3g} of its "
                                  f"radius, beyond "
                                  f"guards.max_overlap_fraction = {limit} (small-deformation limit); "
                                  "stiffen contact.k_n or lower the impact speed")
        if flags[GF_OVERFLOW]:
            raise SimulationError(f"{where}: a grain has more tangential springs than "
                                  f"contact.history_slots = {sim.slots}; raise it")
        if flags[GF_LOST_CENTRE] and not self.warned_lost_centre:
            self.warned_lost_centre = True
            sim.log(f"warning: {where}: {int(sim.stats[ST_LOST_CENTRE])} grain pairs overlap by more than "
                    "the candidate radius ds (dcdem.candidate_radius = 'ds', the paper's rule), so their contact "
                    "centre has no partner points and the pair force drops (docs/model.md §12); the default "
                    "dcdem.candidate_radius = 'ds_plus_overlap' keeps it")

    def first_bad_gid(self) -> str:
        """Collective: the smallest global id with a non-finite state (else force), and its rank."""
        sim = self.sim
        g = sim.grains
        # a bad state first (its neighbours' forces follow from it), then a bad force
        for fields in (np.c_[g.pos, g.vel, g.angle, g.spin], np.c_[g.force, g.torque]):
            bad = ~np.isfinite(fields).all(axis=1)
            gid, rank = sim.strips.locate(float(g.gid[bad].min()) if bad.any() else math.inf)
            if math.isfinite(gid):
                return f"{int(gid)} (rank {rank})"
        return "(not found)"
