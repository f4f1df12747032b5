"""The contact-force operation: the step's pair and wall forces by the one kernel the scene
declares (physics/dem.py dem_forces or physics/dcdem.py dcdem_forces), from named bundles.

The scene's method and boundary pick the kernel, and only that kernel is compiled (numba
compiles on the first call; a scene without walls never imports walls.py's). The
bundles that change only at a list build (rows, lists, walls) are packed once per build;
the spring lists and the sums are packed each step.
"""
from __future__ import annotations

import math

import numpy as np

from .contact import law_from_scene
from .contact.law import law_array
from .physics import history
from .physics.bundles import LOG_WIDTH, STATS_SIZE, History, Lists, Rows, Sums, Surface, Walls
from .physics.ledger import accumulator, body_force
from .physics.neighbours import spring_slots
from .state import resized

assert Sums._fields == ("force", "torque", "contact_points", "point_force", "point_alpha", "wall_force", "wall_sum",
                       "stats", "energy", "contact_log", "contact_count") and History._fields == ("count", "partner", "point", "xi", "weight")
MEASURES = ("paper", "partner", "symmetric")
CANDIDATES = ("ds", "ds_plus_overlap")
_NO_POINTS = (np.zeros((0, 1, 2)), np.zeros((0, 1)))
_NO_LOG = (np.zeros((0, LOG_WIDTH)), np.zeros(1, np.int64))
_NO_SLOTS = np.zeros(0, np.int32)
LOG_SPARE = 64  # contact-log rows beyond n_own x history slots (a full spring list still logs)


class ContactForces:
    """Owns the contact law, the kernel and the spring-list buffers; `compute(sim, dt)`
    writes the owned grains' force and torque, their new spring lists, the wall reactions
    and the step's statistics and energy terms on `sim`."""

    def __init__(self, scene, n_points: int, slots: int):
        self.law = law_from_scene(scene.contact)
        self.dcdem = scene.is_dcdem
        self.n_points, self.slots = n_points, slots
        self._law_t = law_array(self.law)
        self.walls = scene["domain.y_boundary"] == "walls"
        g_x, g_y = (float(x) for x in scene["domain.gravity"])
        self.gravity = (g_x, g_y) if (g_x, g_y) != (0.0, 0.0) else None
        if self.dcdem:
            from .physics import dcdem
            from .physics.surface import point_table
            self.kernel = dcdem.dcdem_forces_walls if self.walls else dcdem.dcdem_forces
            self.point_table = point_table(n_points)  # the kernels place the points from it
            self.weight_exponent = float(scene["dcdem.weight_exponent"])
            self.measure = MEASURES.index(scene["dcdem.overlap_measure"])
            self.candidate = CANDIDATES.index(scene["dcdem.candidate_radius"])
        elif self.walls:
            from .physics.walls import dem_forces_walls
            self.kernel = dem_forces_walls
        else:
            from .physics.dem import dem_forces
            self.kernel = dem_forces
        self._packed_for = (None, None, None)  # (asm, lists, wall_near) the packs below are of
        self._spare_history = None
        self._stats, self._energy = np.zeros(STATS_SIZE), accumulator()
        # the contact log (bundles.LOG_COLUMNS): kept at the steps a recorder with
        # wants_contacts is due, and for the initial forces when the scene writes contacts
        # (the first snapshot's); `log_step` the step whose contacts `log` holds
        self.log_first = bool(scene["output.contacts"])
        self.log, self.log_count, self.log_step = _NO_LOG[0], 0, None
        self._recorders, self._loggers = None, []

    def margin(self, r_max: float) -> float:
        """How far beyond contact (R_A + R_B) two grains interact: DCDEM's candidate search
        reaches ds past the surface, with either candidate radius (ds + overlap grows beyond ds
        only once the grains overlap, that is inside R_A + R_B)."""
        if not self.dcdem:
            return 0.0
        return 2 * math.pi * r_max / self.n_points

    def _pack(self, sim):
        asm, lists, near = sim.asm, sim.lists, getattr(sim, "wall_near", None)
        if self._packed_for[0] is asm and self._packed_for[1] is lists and self._packed_for[2] is near:
            return
        self._packed_for = (asm, lists, near)
        n_own = len(sim.grains)
        vel_jump = np.concatenate([np.zeros(n_own), sim.plan.vel_jump]) if len(sim.plan.vel_jump) else \
            np.zeros(len(asm))
        self._rows = tuple(Rows(n_own=n_own, pos=asm.pos, vel=asm.vel, angle=asm.angle, spin=asm.spin,
                                radius=asm.radius, mass=asm.mass, gid=asm.gid, vel_jump=vel_jump))
        if lists is not None:
            start, index, owner, touching = lists
            # the DEM kernel's spring map lives as long as the lists it indexes
            slot = _NO_SLOTS if self.dcdem else spring_slots(start, index, asm.gid)
            self._lists = tuple(Lists(owner=owner, index=index, touching=touching, slot=slot,
                                      kept=np.zeros(0 if self.dcdem else n_own, np.int32),
                                      damping=np.full(0 if self.dcdem else len(index), np.nan)))
        self._walls = (tuple(Walls(lines=sim.walls, near=near)),) if self.walls else ()

    def adopt(self, sim, vel_jump, slot, kept, damping):
        """_pack's bundles of a list build the compiled loop made (NeighbourSchedule.adopt), with
        the DEM kernel's spring map as the loop's steps since that build left it (DCDEM's
        slot, kept and damping: _pack's empty ones)."""
        asm, lists, near = sim.asm, sim.lists, getattr(sim, "wall_near", None)
        self._packed_for = (asm, lists, near)
        self._rows = (len(sim.grains), asm.pos, asm.vel, asm.angle, asm.spin, asm.radius, asm.mass, asm.gid, vel_jump)
        start, index, owner, touching = lists
        self._lists = (owner, index, touching, slot, kept, damping)
        self._walls = ((sim.walls, near),) if self.walls else ()

    def compute(self, sim, dt_hist: float):
        g, asm = sim.grains, sim.asm
        n_own = len(g)
        # the step's outputs, reused: the entry kernels empty them first (bundles.begin_step);
        # sim.energy_terms and the guard's statistics are read within the step
        stats, energy = self._stats, self._energy
        new = self._fresh_history(n_own)
        if len(sim.contact_points) != n_own:
            sim.contact_points = np.zeros(n_own, np.int64)
        if not n_own:
            stats[:] = 0.0
            energy[:] = 0
            sim.wall_force[:] = 0.0
            sim.wall_sum[:] = 0
        else:
            self._pack(sim)
            point_force, point_alpha = self._point_buffers(sim, n_own) if self.dcdem else _NO_POINTS
            log = self._log_buffers(sim, n_own)
            # in Sums' order (checked above; built positionally: the keyword form costs ~1 us a step)
            sums = (g.force, g.torque, sim.contact_points, point_force, point_alpha, sim.wall_force, sim.wall_sum, stats,
                    energy, log[0], log[1])
            old_t = (g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w)  # History's order
            if self.dcdem:
                sim.point_force, sim.point_alpha = point_force, point_alpha
                # surface points are placed by the kernels, for the grains that need them this step
                surface = tuple(Surface(points=asm.points, table_c=self.point_table[0], table_s=self.point_table[1],
                                        placed=np.zeros(len(asm), np.uint8), weight_exponent=self.weight_exponent,
                                        measure=self.measure, candidate=self.candidate))
                self.kernel(self._rows, surface, self._lists, *self._walls, self._law_t, old_t, new, dt_hist, sums)
            else:
                # the energy of the springs of contacts that ended this step goes to the ledger in
                # both the pair and the wall kernel (history.note_dropped)
                self.kernel(self._rows, self._lists, *self._walls, self._law_t, old_t, new, dt_hist, sums)
            if self.gravity is not None:  # a body force, after the contacts: m g on each owned grain
                body_force(n_own, g.vel, g.mass, *self.gravity, g.force, energy)
            if len(log[0]):
                self.log, self.log_count, self.log_step = log[0], int(log[1][0]), sim.step_count
        if not n_own and self._wants_log(sim):  # no grains here: an empty log of this step
            self.log, self.log_count, self.log_step = _NO_LOG[0], 0, sim.step_count
        if sim.strips.ring:  # grains folded through the Lees-Edwards seam at this step's build
            sim.strips.take_seam_energy(energy)
        old = (g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w)
        g.set_history(new)
        self._spare_history = old  # cleared and reused as the next step's new lists
        return stats, energy

    def _fresh_history(self, n_own):
        """Empty spring lists for this step: last step's old lists with their counts cleared
        (far cheaper than new n x slots arrays each step)."""
        spare, self._spare_history = self._spare_history, None
        if spare is None:
            return history.empty(n_own, self.slots)
        # after a migration the count changed: the spare lists resized in their own memory
        # where it holds them, new rows empty (history.empty's values)
        if len(spare[0]) != n_own:
            spare = tuple(resized(a, n_own, fill) for a, fill in zip(spare, history.EMPTY_FILL))
        return spare  # its counts are cleared by the kernel (bundles.begin_step)

    def _wants_log(self, sim) -> bool:
        step = sim.step_count
        if (self.log_first and step == 0) or getattr(sim.boundary, "wants_contacts", False):  # (a barostat: every step)
            return True
        # recorders are added (or removed) between steps; a count would miss one replaced by another
        if sim.recorders != self._recorders:
            self._recorders = list(sim.recorders)
            self._loggers = [r for r in sim.recorders if getattr(r, "wants_contacts", False)]
        for r in self._loggers:
            if r.next_step == step or (r.trigger.at_end and step == sim.n_steps):
                return True
        return False

    def _log_buffers(self, sim, n_own):
        """The contact log for this step if a recorder reads it (else empty: the kernels then
        skip it). Its rows: at most one per spring slot, plus a spare. Uninitialised: the
        kernels write every column of the rows they count and contact_log reads only those
        (the barostat asks for the log every step, so zeroing it would be per-step work)."""
        if not self._wants_log(sim):
            return _NO_LOG
        return np.empty((n_own * self.slots + LOG_SPARE, LOG_WIDTH)), np.zeros(1, np.int64)

    def contact_log(self, sim):
        """This rank's contact-log rows of the current step (bundles.LOG_COLUMNS), or None if
        this step's contacts were not logged; raises if the log overflowed."""
        if self.log_step != sim.step_count:
            return None
        return self.log[:min(self.log_count, len(self.log))], self.log_count > len(self.log)

    @staticmethod
    def _point_buffers(sim, n_own):
        """Per-point forces are kept only for scenes that record them (impact diagnostics)."""
        if any(getattr(r, "wants_point_forces", False) for r in sim.recorders):
            n_p = sim.n_points
            return np.zeros((n_own, n_p, 2)), np.zeros((n_own, n_p))
        return _NO_POINTS
