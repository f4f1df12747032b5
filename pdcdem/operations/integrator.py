"""The integrators: one time step of the grains, calling the neighbour schedule and the
force computation of the Simulation between the drift and the last kick.

Velocity Verlet feeds the dashpots and springs a predicted v(t+dt), not the half-step
velocity: it predicts with the old forces and corrects once the new ones are known. Without
this the scheme is leapfrog (the same positions as semi-implicit Euler) and restitution is
off by ~1% at 50 steps per collision. Semi-implicit Euler kicks with the forces of the
current state (computed at the end of the last step), then drifts.
"""
from __future__ import annotations

import time

from ..physics.integrate import kick_correct, kick_drift, predict


class Integrator:
    """One step of `sim` (time.integrator): `kick` holds the kicks' h/m and h/J per grain,
    set by the neighbour schedule at each build (the rows are fixed between builds).
    step() returns the perf_counter time it ended (the guard's timer starts there)."""

    def __init__(self, sim, kind: str):
        self.sim = sim
        self.kind = kind
        self.verlet = kind == "velocity_verlet"
        self.kick = None
        self.step = self._verlet_step if self.verlet else self._euler_step

    def _verlet_step(self):
        sim = self.sim
        t0 = time.perf_counter()
        dt = sim.dt
        g = sim.grains
        predict(len(g), g.pos, g.angle, g.vel, g.spin, g.force, g.torque, *self.kick, dt)
        self._moved(sim, t0)
        g = sim.grains
        # the old forces for the correction: the arrays themselves, the new ones go to
        # last step's spare pair (cheaper than copying them)
        f_old, t_old = g.force, g.torque
        g.force, g.torque = sim._spare_forces(len(g))
        sim.compute_forces(dt)
        if sim.boundary is not None:  # the wall's force, then its velocity (before the guard's prediction)
            sim.boundary.after_forces()
        sim._forces_spare = (f_old, t_old)
        t1 = time.perf_counter()
        guard = sim.guard
        sim._checked = kick_correct(len(g), g.vel, g.spin, g.force, g.torque, f_old, t_old, *self.kick,
                                    g.pos, g.pos_ref, dt, sim._stats_local, float(sim.stop_signal),
                                    guard.overlap_limit, guard.warned_lost_centre, guard.buf)
        t2 = time.perf_counter()
        sim.timers["integrate"] += t2 - t1
        return t2

    @staticmethod
    def _moved(sim, t0):
        """After the drift: a moving wall drifts with the grains, the step and time advance,
        then the neighbour schedule (a refresh of the halo, or a rebuild)."""
        if sim.boundary is not None:
            sim.boundary.drift()
        sim.step_count += 1
        sim.t = sim.step_count * sim.dt
        if sim.fault is not None:
            sim.fault.apply(sim)
        sim.timers["integrate"] += time.perf_counter() - t0
        sim.neighbours.after_move()

    def _euler_step(self):
        sim = self.sim
        t0 = time.perf_counter()
        g = sim.grains
        dt = sim.dt
        kick_drift(len(g), g.pos, g.angle, g.vel, g.spin, g.force, g.torque, *self.kick, dt)
        self._moved(sim, t0)
        sim.compute_forces(dt)
        if sim.boundary is not None:
            sim.boundary.after_forces()
        return time.perf_counter()
