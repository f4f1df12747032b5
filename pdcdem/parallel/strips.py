"""Horizontal strips: each rank owns the grains with y in [edges[r], edges[r+1]).

Strips span the whole periodic x length, so x periodicity is rank-local (periodic images are
made here without messages). In y the ranks form a chain (walls, open) or a ring
(Lees-Edwards), whose closing link carries the shift dX(t) and the velocity jump. One rank
is the same code: its ring neighbour is itself.

The halo is fixed when the neighbour lists are built (`build_halo`, with the reach widened by
the Verlet skin) and refreshed in place every step in between (`refresh_halo`); folding,
migration and load balance happen only at builds, so between them a grain may stray up to
half the skin out of its strip and out of the cell.

All messages are buffer-based (numpy rows packed by `state` and `rows`), never pickled objects.
The 1-rank and N-rank runs give the same bits because a halo row is an exact copy, images are
made by the same arithmetic on every rank count, and the kernels sum forces in global-id order.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from mpi4py import MPI

from ..physics.ledger import EN_SEAM_FOLD, EN_SEAM_FOLD_TOP, accumulator, seam_fold_energy
from ..physics.neighbours import build_alone, build_linked, wrap_x_count
from ..state import HALO, Assembled, Grains, Halo
from .rows import (STATE_WIDTH, STATIC_WIDTH, copy_images, pack_state, pack_static, reduce_gathered, seam_wrap, strip_of,
                   unpack_state, unpack_with_images, x_images)


class DecompositionError(ValueError):
    """A decomposition refused on every rank alike (bad scene or rank count)."""


class StripError(RuntimeError):
    """A broken state seen by one rank only (the command line then aborts all ranks)."""


@dataclasses.dataclass(frozen=True)
class Box:
    """The cell: x periodic over length_x (or open), y open, walled or Lees-Edwards."""
    length_x: float
    length_y: float
    periodic_x: bool
    y_boundary: str          # none | walls | lees_edwards
    shear_rate: float = 0.0  # lees_edwards only
    # a cell whose height changes (operations/barostat.py): dX grows at gamma_dot L_y with the
    # L_y of the time, so the box of each height carries the unwrapped shift `shift_at` it had
    # at time `t_at`, from which its own L_y takes over (0, 0: a fixed height, dX = gamma_dot L_y t)
    shift_at: float = 0.0
    t_at: float = 0.0

    @property
    def le_velocity(self) -> float:
        """Velocity jump of the image one cell up: gamma_dot * L_y."""
        return self.shear_rate * self.length_y

    def le_unwrapped(self, t: float) -> float:
        """dX(t) not folded into [0, L_x): shift_at + gamma_dot L_y (t - t_at)."""
        return self.shift_at + self.le_velocity * (t - self.t_at)

    def le_shift(self, t: float) -> float:
        """dX(t) = gamma_dot L_y t (mod L_x): x offset of the image one cell up (with a changing
        height, the integral of gamma_dot L_y, mod L_x)."""
        return math.fmod(self.le_unwrapped(t), self.length_x)

    def with_height(self, length_y: float, t: float) -> "Box":
        """The box of height length_y from time t on, its Lees-Edwards shift continuous at t."""
        return dataclasses.replace(self, length_y=length_y, shift_at=self.le_unwrapped(t), t_at=t)


def wrap_x(x, length):
    """Map x into [0, L) with at most one add/subtract per crossing (exact, rank-independent)."""
    x = np.where(x >= length, x - length, x)
    return np.where(x < 0.0, x + length, x)


_PLACED = ("points",)  # per-grain fields the kernels recompute at every step, not migrated state


class Strips:
    """The decomposition of one cell over the ranks of `comm` (the only owner of that comm).

    counters: local tallies since the start, for diagnostics and tests: `migrated` grains
    sent to another strip, `x_folds` and `le_folds` grains folded back across the periodic x
    seam and the Lees-Edwards seam, `balances` edge moves. `le_momentum` is the x momentum the
    seam's velocity jump gave to the folded grains (sum of m du), so the momentum of a
    Lees-Edwards cell can be balanced exactly.
    """

    def __init__(self, comm, box: Box, reach: float, y_range: tuple[float, float] | None = None):
        """reach: halo width, the interaction range (largest centre distance at which grains
        interact) plus the Verlet skin."""
        self.comm, self.box, self.reach = comm, box, reach
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        if box.periodic_x and box.length_x <= 2.0 * reach:
            raise DecompositionError(
                f"domain.length_x = {box.length_x} m is not more than twice the interaction range "
                f"{reach:.4g} m (with neighbours.skin): a grain would meet two images of one neighbour; make the "
                "cell longer or the skin smaller")
        if box.y_boundary == "none":
            lo, hi = y_range if y_range else (0.0, 1.0)
        else:
            lo, hi = 0.0, box.length_y
        self.y_span = (lo, hi)  # what the strips divide (open y: the grains' extent at the start)
        self.ring = box.y_boundary == "lees_edwards"
        # the height of a moving top wall (operations/walls.py), or None: balance splits [0, y_top]
        self.y_top = None
        # how far beyond the reach the periodic x images are taken: the streaming a grain of a
        # Lees-Edwards cell may do along x between builds (operations/neighbours.py), else 0
        self.x_margin = 0.0
        self.set_edges(np.linspace(lo, hi, self.size + 1))
        self._edges_moved = False
        self.counters = dict.fromkeys(("migrated", "x_folds", "le_folds", "balances"), 0)
        self.le_momentum = 0.0
        self.seam_energy = accumulator()  # this step's folds (EN_SEAM_FOLD rows), until taken
        self.halo_seconds = 0.0     # building and exchanging the halo
        self.migrate_seconds = 0.0  # migration and load balance
        self.wait_seconds = 0.0     # of those two, blocked in MPI (messages, the peer's progress)
        self._gathered = {}  # guard_reduction's buffers, by (buffer length, bins)

    # ---- geometry
    def set_edges(self, edges: np.ndarray):
        edges = np.asarray(edges, float).copy()
        if self.box.y_boundary == "none":
            edges[0], edges[-1] = -np.inf, np.inf
        height = np.diff(edges)
        if self.size > 1 and np.min(height) < self.reach:
            k = int(np.argmin(height))
            opened = self.box.y_boundary == "none"
            lo, hi = self.y_span if opened else (edges[0], edges[-1])  # walls: up to a moving top wall
            most = largest_strip_count(lo, hi, self.reach, opened)
            raise DecompositionError(
                f"{self.size} strips: strip {k} is {height[k]:.4g} m high, less than the interaction range "
                f"{self.reach:.4g} m (2 R_max + candidate margin + neighbours.skin), so a grain could reach past "
                f"its neighbour strip; use at most {most} rank{'s' if most > 1 else ''} for this cell ({hi - lo:.4g} m of y), a taller "
                "cell or a smaller neighbours.skin")
        self.edges = edges

    @property
    def edges_moved(self) -> bool:
        """The edges moved since the last migration (the same on every rank: `balance` is collective)."""
        return self._edges_moved

    def owner(self, y: np.ndarray) -> np.ndarray:
        return strip_of(y, self.edges)

    def apply_box(self, g: Grains, t: float):
        """Fold grains that left the cell back in: x periodic wrap, Lees-Edwards y seam (at a
        list build; the force kernels then place the surface points from the new positions)."""
        if not self.ring:  # x folds only, counted in one pass
            if self.box.periodic_x:
                self.counters["x_folds"] += wrap_x_count(g.pos, self.box.length_x)
            return
        vx_old = g.vel[:, 0].copy()
        up, down, wrapped = self._fold(g.pos, g.vel, t)
        for sign, mask, row in ((-1.0, up, EN_SEAM_FOLD_TOP), (1.0, down, EN_SEAM_FOLD)):
            n = int(np.count_nonzero(mask))
            if n:
                self.counters["le_folds"] += n
                self.le_momentum += sign * self.box.le_velocity * float(g.mass[mask].sum())
                seam_fold_energy(np.flatnonzero(mask), g.mass, vx_old, g.vel[:, 0], self.seam_energy, row)
        self.counters["x_folds"] += int(np.count_nonzero(wrapped))

    def take_seam_energy(self, energy: np.ndarray):
        """Add the kinetic energy the seam gave the grains folded this step (apply_box) to a
        step's ledger accumulator, and clear it."""
        for row in (EN_SEAM_FOLD, EN_SEAM_FOLD_TOP):
            if self.seam_energy[row].any():
                energy[row] += self.seam_energy[row]
                self.seam_energy[row] = 0

    def folded(self, pos: np.ndarray, vel: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Copies of pos and vel folded into the cell as `apply_box` folds the grains (for
        output: the grains themselves fold only at list builds)."""
        pos, vel = pos.copy(), vel.copy()
        self._fold(pos, vel, t)
        return pos, vel

    def _fold(self, pos, vel, t):
        """Fold in place; returns the masks of the rows moved down and up through the
        Lees-Edwards seam and across the x seam."""
        none = np.zeros(len(pos), bool)
        up = down = none
        if self.ring:
            dx_le, u, ly = self.box.le_shift(t), self.box.le_velocity, self.box.length_y
            up, down = pos[:, 1] >= ly, pos[:, 1] < 0.0
            for sign, mask in ((-1.0, up), (1.0, down)):
                if mask.any():
                    pos[mask, 0] += sign * dx_le
                    pos[mask, 1] += sign * ly
                    vel[mask, 0] += sign * u
        wrapped = none
        if self.box.periodic_x:
            old = pos[:, 0].copy()
            pos[:, 0] = wrap_x(pos[:, 0], self.box.length_x)
            wrapped = pos[:, 0] != old
        return up, down, wrapped

    # ---- load balance
    def balance(self, y: np.ndarray, work: np.ndarray) -> bool:
        """Move the strip edges (collectively) so that each strip holds about the same estimated
        work; y and work are this rank's grains' heights and work estimates (e.g. 1 + contact
        points). The walls / the Lees-Edwards seam stay at y = 0 and L_y (a moving top wall
        at y_top: the top edge follows it); strips keep at least the interaction range. Rank 0 computes the edges from the summed work histogram
        and broadcasts them, so every rank has the same bits. Returns True if they moved;
        grains then migrate to their new owners at the next `migrate`."""
        if self.size == 1 or self.box.y_boundary == "none":
            return False  # open y (impact scenes) keeps its edges
        t0 = MPI.Wtime()
        lo, hi = self.edges[0], self.edges[-1] if self.y_top is None else self.y_top
        n_bins = max(64 * self.size, int(math.ceil(8.0 * (hi - lo) / self.reach)))
        hist = np.histogram(np.clip(y, lo, hi), bins=n_bins, range=(lo, hi), weights=work)[0]
        total = np.empty_like(hist) if self.rank == 0 else None
        self.comm.Reduce(hist, total, op=MPI.SUM, root=0)
        edges = balanced_edges(total, lo, hi, self.size, self.reach) if self.rank == 0 else np.empty(self.size + 1)
        self.comm.Bcast(edges, root=0)
        moved = not np.array_equal(edges, self.edges)
        if moved:
            self.set_edges(edges)
            self.counters["balances"] += 1
            self._edges_moved = True  # the next migration may send grains past a neighbour
        self.migrate_seconds += MPI.Wtime() - t0
        return moved

    # ---- migration: every grain goes to the rank whose strip holds it
    def migrate(self, g: Grains) -> Grains:
        """Send the grains that left this strip, with all their state, points and tangential
        histories, to their new owners. In one step a grain moves far less than a strip
        height, so it goes to a neighbour strip: one non-blocking exchange per neighbour.
        After `balance` moved the edges, grains may go to any rank (one all-to-all)."""
        if self.size == 1:
            return g
        t0 = MPI.Wtime()
        dest = self.owner(g.pos[:, 1])
        leave = np.flatnonzero(dest != self.rank)
        if self._edges_moved:
            self._edges_moved = False
            recv = self._migrate_anywhere(g, dest, leave)
        else:
            recv = self._migrate_to_neighbours(g, dest, leave)
        self.counters["migrated"] += len(leave)
        if len(leave) or len(recv):
            # in place, moving only the rows that leave, arrive or fill a hole; surface points are
            # neither sent nor copied: migration happens at a list build, after which the force
            # kernels place them anew
            g = g.replaced(leave, g.unpack(recv, skip=_PLACED), skip=_PLACED)
        self.migrate_seconds += MPI.Wtime() - t0
        return g

    def _neighbours(self) -> list[int]:
        """The distinct ranks of the strips below and above (one rank twice in a ring of 2)."""
        near = [self.rank + d for d in (-1, 1)]
        near = [r % self.size for r in near] if self.ring else [r for r in near if 0 <= r < self.size]
        return [r for r in dict.fromkeys(near) if r != self.rank]

    def _migrate_to_neighbours(self, g, dest, leave) -> np.ndarray:
        width = g.width(skip=_PLACED)
        near = self._neighbours()
        # (a comparison per neighbour: np.setdiff1d and np.isin cost ~0.1 ms a build each)
        to = dest[leave]
        stray = np.ones(len(to), bool)
        for r in near:
            stray &= to != r
        if stray.any():
            a = leave[np.argmax(stray)]
            # one rank only sees this: not a DecompositionError (refused on every rank alike),
            # so the command line ends all ranks (MPI Abort) instead of waiting for this one
            raise StripError(
                f"rank {self.rank}: grain {g.gid[a]} at y = {g.pos[a, 1]:.6g} m left strip {self.rank} "
                f"[{self.edges[self.rank]:.6g}, {self.edges[self.rank + 1]:.6g}) for strip {dest[a]}, beyond the "
                "neighbour strips, in one step: the state is broken (lower dt or check the input)")
        requests = []
        for r in near:
            send = g.pack(leave[to == r], skip=_PLACED)
            requests.append(self.comm.Isend(send, dest=r, tag=_MIGRATE_TAG))
        parts, t0 = [], MPI.Wtime()
        for r in near:
            status = MPI.Status()
            message = self.comm.Mprobe(source=r, tag=_MIGRATE_TAG, status=status)
            buf = np.empty((status.Get_count(MPI.DOUBLE) // width, width))
            message.Recv(buf)
            parts.append(buf)
        MPI.Request.Waitall(requests)
        self.wait_seconds += MPI.Wtime() - t0
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _migrate_anywhere(self, g, dest, leave) -> np.ndarray:
        leave = leave[np.argsort(dest[leave], kind="stable")]
        counts = np.bincount(dest[leave], minlength=self.size).astype(np.int64)
        recv_counts = np.empty(self.size, np.int64)
        width = g.width(skip=_PLACED)
        send = g.pack(leave, skip=_PLACED)
        t0 = MPI.Wtime()
        self.comm.Alltoall(counts, recv_counts)
        recv = np.empty((int(recv_counts.sum()), width))
        self.comm.Alltoallv([send, (counts * width, None), MPI.DOUBLE],
                            [recv, (recv_counts * width, None), MPI.DOUBLE])
        self.wait_seconds += MPI.Wtime() - t0
        return recv

    # ---- halo: copies of grains within reach of this strip, from the neighbour strips
    def build_halo(self, g: Grains, t_build: float) -> tuple["HaloPlan", Halo, np.ndarray]:
        """Fix the halo for the neighbour lists built now: the grains of the neighbour strips
        within reach of this strip (through the Lees-Edwards seam where the ring closes) and
        the periodic x images of those and of the owned grains within reach of the x seam,
        all chosen by the positions at the build (g.pos_ref; a restart rebuilds the halo of
        the uninterrupted run from them). Returns the plan for `refresh_halo`, the halo's
        fixed fields (gid, radius, mass; the rest is written by each refresh) and the halo's
        positions at the build, for the list build. One exchange of static rows (rows.py)
        with each neighbour strip."""
        t0 = MPI.Wtime()
        plan = HaloPlan(t_build, box=self.box)
        received = self._build_y(g, plan) if (self.ring or self.size > 1) else np.empty((0, STATIC_WIDTH))
        fields = [received[:, 0].astype(np.int64), received[:, 1], received[:, 2], received[:, 3:5]]
        jump = self._seam_jumps(plan, len(g), len(received))
        if self.box.periodic_x:
            plan.image_src, plan.image_shift, *images = x_images(g.gid, g.radius, g.mass, g.pos_ref, *fields,
                                                                 self.box.length_x, self.reach + self.x_margin)
            fields = [np.concatenate([got, img]) for got, img in zip(fields, images)]
            jump = np.concatenate([jump, np.concatenate([np.zeros(len(g)), jump])[plan.image_src]])
        gid, radius, mass, ref = fields
        plan.n_halo = len(gid)
        plan.vel_jump = jump
        halo = Halo(g.n_points, g.slots, len(gid), gid=gid, radius=radius, mass=mass)
        self.halo_seconds += MPI.Wtime() - t0
        return plan, halo, ref

    def exchange_halo(self, g: Grains, t_build: float) -> tuple["HaloPlan", np.ndarray]:
        """build_halo's exchange alone (a strip with links): the plan of its sends and
        receives and the static rows received, for `assemble_linked`."""
        t0 = MPI.Wtime()
        plan = HaloPlan(t_build, box=self.box)
        received = self._build_y(g, plan)
        self.halo_seconds += MPI.Wtime() - t0
        return plan, received

    def assemble_linked(self, g: Grains, plan: "HaloPlan", received: np.ndarray, margin: float, cell_min: float):
        """The rest of a list build of a strip with links and grains, in one kernel
        (physics/neighbours.build_linked): the x images, the assembled rows (the owned grains'
        fields rebound to views of them) and the neighbour lists (margin, cell_min as
        neighbour_lists takes them); the same arrays as build_halo, Assembled.around and
        neighbour_lists. Returns (asm, (start, index, owner))."""
        t0 = MPI.Wtime()
        jump = self._seam_jumps(plan, len(g), len(received))
        src, shift, *rows, start, index, owner = build_linked(
            g.gid, g.pos, g.vel, g.angle, g.spin, g.radius, g.mass, g.pos_ref, received, self.box.periodic_x,
            self.box.length_x, self.image_reach, margin, cell_min)
        if self.box.periodic_x:
            plan.image_src, plan.image_shift = src, shift
            jump = np.concatenate([jump, np.concatenate([np.zeros(len(g)), jump])[src]])
        plan.n_halo = len(received) + len(src)
        plan.vel_jump = jump
        asm = _assembled(g, rows)
        self.halo_seconds += MPI.Wtime() - t0
        return asm, (start, index, owner)

    @property
    def alone(self) -> bool:
        """One rank without the Lees-Edwards ring: no strip links, the halo is the x images alone."""
        return self.size == 1 and not self.ring

    def build_alone(self, g: Grains, t_build: float, margin: float, cell_min: float):
        """On a rank `alone`: build_halo, Assembled.around and the neighbour lists (margin,
        cell_min as neighbour_lists takes them) in one kernel (physics/neighbours.build_alone),
        the same arrays. Returns (plan, asm, (start, index, owner))."""
        t0 = MPI.Wtime()
        src, shift, *rows, start, index, owner = build_alone(
            g.gid, g.pos, g.vel, g.angle, g.spin, g.radius, g.mass, g.pos_ref, self.box.periodic_x, self.box.length_x,
            self.image_reach, margin, cell_min)
        plan, asm = self.alone_plan(g, t_build, src, shift, rows)
        self.halo_seconds += MPI.Wtime() - t0
        return plan, asm, (start, index, owner)

    @property
    def image_reach(self) -> float:
        """How far from x = 0 and x = L_x a grain has its periodic x image (build_alone's reach)."""
        return self.reach + self.x_margin

    def alone_plan(self, g: Grains, t_build: float, src, shift, rows):
        """The plan and assembled rows of build_alone's arrays (image_src, image_shift, the
        assembled gid, pos, vel, angle, spin, radius, mass), the owned grains' fields rebound to
        views of them (also for the builds the compiled loop makes itself)."""
        plan = HaloPlan(t_build, box=self.box)
        plan.image_src, plan.image_shift = src, shift
        plan.n_halo = len(src)
        plan.vel_jump = np.zeros(len(src))
        return plan, _assembled(g, rows)

    def _seam_jumps(self, plan: "HaloPlan", n_own: int, n_received: int) -> np.ndarray:
        """The x velocity each received copy carries beyond its grain's: the Lees-Edwards
        jump +-gamma_dot L_y for the copies that came through the seam, else 0 (the force
        kernels book the work done at the seam from it, for the energy ledger)."""
        jump = np.zeros(n_received)
        for direction, source, row, buf in plan.recvs:
            if self.ring and not 0 <= self.rank - direction < self.size:
                first = row - n_own  # assembled rows count the owned ones first
                jump[first:first + len(buf)] = self._seam_move(direction, 0.0, 0.0)[2]
        return jump

    def _seam_move(self, direction: int, t: float, t_build: float,
                   built: Box | None = None) -> tuple[float, float, float]:
        """(dx, dy, du) of a copy sent through the Lees-Edwards link downwards (-1: the image
        one cell up) or upwards (+1), at time t for a halo built at t_build in the box
        `built` (default: the current one): dX grows continuously from dX(t_build) between
        builds, by the growth of the unwrapped shift when the height changed since."""
        s = -float(direction)
        box = self.box
        built = box if built is None else built
        shift = built.le_shift(t_build) + self.seam_growth(built, t, t_build)
        return s * shift, s * box.length_y, s * box.le_velocity

    def seam_growth(self, built: Box, t: float, t_build: float) -> float:
        """How far dX has grown since a build at t_build in the box `built`: gamma_dot L_y
        (t - t_build) while the box is that one, else the growth of the unwrapped shift."""
        box = self.box
        if box is built:
            return box.le_velocity * (t - t_build)
        return box.le_unwrapped(t) - built.le_unwrapped(t_build)

    def follow_height(self):
        """At a list build of a cell whose height changed (operations/barostat.py): the strip
        edges scaled to the box's L_y, each strip keeping its share of the height (refused,
        as any decomposition, if a strip falls below the interaction range)."""
        ly = self.box.length_y
        if self.ring and self.edges[-1] != ly:
            edges = self.edges * (ly / self.edges[-1])
            edges[0], edges[-1] = 0.0, ly
            self.set_edges(edges)

    def _links(self):
        """(direction, rank, through the Lees-Edwards seam) of the strips this one sends to:
        -1 my bottom layer to the strip below, +1 my top layer to the strip above."""
        for direction in (-1, +1):
            dest = self.rank + direction
            seam = not 0 <= dest < self.size
            if not seam or self.ring:
                yield direction, dest % self.size, seam

    def _build_y(self, g: Grains, plan: "HaloPlan") -> np.ndarray:
        y = g.pos_ref[:, 1]
        lo, hi = self.edges[self.rank], self.edges[self.rank + 1]
        sent, requests = {}, []
        for direction, dest, seam in self._links():
            sel = np.flatnonzero(y < lo + self.reach) if direction < 0 else np.flatnonzero(y >= hi - self.reach)
            dx, dy, _ = self._seam_move(direction, plan.t_build, plan.t_build) if seam else (0.0, 0.0, 0.0)
            wrap = seam_wrap(sel, g.pos_ref, dx, self.box.length_x) if seam else np.zeros(len(sel))
            buf = np.empty((len(sel), STATIC_WIDTH))
            pack_static(sel, wrap, g.gid, g.radius, g.mass, g.pos_ref, buf, dx, dy, seam)
            plan.sends.append((direction, dest, seam, sel, wrap, np.empty((len(sel), STATE_WIDTH))))
            sent[direction] = buf
            if dest != self.rank:
                requests.append(self.comm.Isend(buf, dest=dest, tag=_HALO_TAG + direction))
        parts, row, t0 = [], len(g), MPI.Wtime()
        for direction, source in self._sources():
            if source == self.rank:  # a ring of one rank sends to itself
                buf = sent[direction]
            else:
                status = MPI.Status()
                message = self.comm.Mprobe(source=source, tag=_HALO_TAG + direction, status=status)
                buf = np.empty((status.Get_count(MPI.DOUBLE) // STATIC_WIDTH, STATIC_WIDTH))
                message.Recv(buf)
            plan.recvs.append((direction, source, row, np.empty((len(buf), STATE_WIDTH))))
            row += len(buf)
            parts.append(buf)
        MPI.Request.Waitall(requests)
        self.wait_seconds += MPI.Wtime() - t0
        plan.messages = self._peer_messages(plan)
        return parts[0] if len(parts) == 1 else (np.concatenate(parts) if parts else np.empty((0, STATIC_WIDTH)))

    def _peer_messages(self, plan: "HaloPlan") -> list:
        """One refresh message each way per peer rank: the state buffers of the links to one
        peer (both links in a ring of two ranks) become views of one array, in direction
        order on both sides (a sender's link d is its receiver's link d). Two messages per
        peer cost the step two more mpi4py calls and a second matching for the same bytes."""
        messages = []
        for peer in dict.fromkeys(dest for _, dest, *_ in plan.sends if dest != self.rank):
            send = _joined(plan.sends, lambda s: s[1] == peer, 5)
            recv = _joined(plan.recvs, lambda r: r[1] == peer, 3)
            messages.append((peer, send, recv))
        # one peer sends every copy (its message's rows are the received rows in order, from
        # the first): the refresh's one Sendrecv (_refresh_one_peer)
        if len(messages) == 1 and plan.recvs and all(source == messages[0][0] for _, source, _, _ in plan.recvs) \
                and all(dest == messages[0][0] for _, dest, *_ in plan.sends):
            plan.one_peer = plan.recvs[0][2]
        return messages

    def _sources(self):
        """(direction, rank) of the messages this strip receives: direction -1 from the strip
        above, +1 from the strip below."""
        for direction in (-1, +1):
            source = self.rank - direction
            if 0 <= source < self.size or self.ring:
                yield direction, source % self.size

    def refresh_halo(self, plan: "HaloPlan", asm, t: float):
        """Write the current state of every halo copy into its row of `asm` (forward
        communication): the same send lists as at the build, the Lees-Edwards copies at the
        current dX(t) and with the velocity jump, then the periodic x images. One exchange
        of state rows with each neighbour rank (one message each way, both links of a ring of
        two ranks in it): a Sendrecv where one peer rank sends every copy, else non-blocking."""
        t0 = MPI.Wtime()
        if plan.one_peer is not None:
            self._refresh_one_peer(plan, asm, t)
        else:
            if plan.sends or plan.recvs:  # none on one rank with walls: x images only
                self._refresh_strips(plan, asm, t)
            copy_images(plan.image_src, plan.image_shift, len(asm) - len(plan.image_src),
                        asm.pos, asm.vel, asm.angle, asm.spin)
        self.halo_seconds += MPI.Wtime() - t0

    def _pack_sends(self, plan: "HaloPlan", asm, t: float) -> dict:
        """Pack the state rows of every link (the Lees-Edwards ones moved to dX(t)) into
        their buffers; returns them by direction."""
        sent = {}
        for direction, dest, seam, sel, wrap, buf in plan.sends:
            dx, dy, du = self._seam_move(direction, t, plan.t_build, plan.box) if seam else (0.0, 0.0, 0.0)
            pack_state(sel, wrap, asm.pos, asm.vel, asm.angle, asm.spin, buf, dx, dy, du, seam)
            sent[direction] = buf
        return sent

    def _refresh_one_peer(self, plan: "HaloPlan", asm, t: float):
        """The refresh of a strip whose copies all come from one other rank (two ranks, or
        the end strips of a chain): one Sendrecv instead of an Irecv, an Isend and a Waitall,
        and the received rows and the x images unpacked in one call. After the step's kernels
        the interpreter and MPI run cache-cold, so each call saved is ~10-20 us a step."""
        self._pack_sends(plan, asm, t)
        peer, send, recv = plan.messages[0]
        t1 = MPI.Wtime()
        self.comm.Sendrecv(send, peer, _REFRESH_TAG, recv, peer, _REFRESH_TAG)
        self.wait_seconds += MPI.Wtime() - t1
        unpack_with_images(recv, plan.one_peer, plan.image_src, plan.image_shift, len(asm) - len(plan.image_src),
                           asm.pos, asm.vel, asm.angle, asm.spin)

    def _refresh_strips(self, plan: "HaloPlan", asm, t: float):
        """The copies from the neighbour strips (and through a one-rank ring's seam, from this
        strip itself): one non-blocking exchange with each neighbour rank (plan.messages)."""
        # the receives first: a message that arrives before its receive is posted is copied twice
        requests = [self.comm.Irecv(recv, source=peer, tag=_REFRESH_TAG) for peer, _, recv in plan.messages]
        sent = self._pack_sends(plan, asm, t)
        requests += [self.comm.Isend(send, dest=peer, tag=_REFRESH_TAG) for peer, send, _ in plan.messages]
        t1 = MPI.Wtime()
        MPI.Request.Waitall(requests)
        self.wait_seconds += MPI.Wtime() - t1
        for direction, source, row, buf in plan.recvs:
            unpack_state(sent[direction] if source == self.rank else buf, row, asm.pos, asm.vel, asm.angle, asm.spin)

    # ---- collective helpers (every scheduling decision must be the same on all ranks)
    def sum(self, values) -> np.ndarray:
        buf = np.ascontiguousarray(values, np.float64)
        if self.size == 1:
            return buf.copy()
        out = np.empty_like(buf)
        self.comm.Allreduce(buf, out, op=MPI.SUM)
        return out

    def max(self, values) -> np.ndarray:
        buf = np.ascontiguousarray(values, np.float64)
        if self.size == 1:
            return buf.copy()
        out = np.empty_like(buf)
        self.comm.Allreduce(buf, out, op=MPI.MAX)
        return out

    def guard_reduction(self, buf: np.ndarray, n_sum: int, bins: np.ndarray | None = None):
        """The per-step guard's one collective: buf[:n_sum] summed over the ranks (in rank
        order: the same bits on every rank), buf[n_sum:] maxed. An Allgather of one short
        buffer. One rank: the buffer itself (the caller owns it). With `bins` (integer bins,
        as exact_sum's: the fixed walls' sums) their exact sum rides in the same message and
        (reduced buf, summed bins) is returned. The arrays returned are this call's buffers,
        reused by the next call of the same sizes (as one rank's are the caller's own): a
        step reads them before the next step's reduction."""
        if self.size == 1:
            return buf if bins is None else (buf, bins.copy())
        n = len(buf)
        n_bins = 0 if bins is None else bins.size
        key = (n, n_bins)
        if key not in self._gathered:  # the integers' bits travel as doubles and are summed as integers
            send = np.empty(n + n_bins)
            every = np.empty((self.size, n + n_bins))
            self._gathered[key] = (send, every, every[:, n:].view(np.int64), np.empty(n), np.empty(n_bins, np.int64))
        send, every, every_bins, reduced, summed = self._gathered[key]
        send[:n] = buf
        if bins is not None:
            send[n:] = np.ascontiguousarray(bins, np.int64).ravel().view(np.float64)
        self.comm.Allgather(send, every)
        reduce_gathered(every, n_sum, n, reduced, every_bins, summed)
        if bins is None:
            return reduced
        return reduced, summed.reshape(bins.shape)

    def exact_sum(self, bins: np.ndarray) -> np.ndarray:
        """Integer bins (the energy ledger's exact sums) summed over the ranks: integer
        addition is exact, so any reduction order gives the same bits. One rank: a copy."""
        if self.size == 1:
            return bins.copy()
        out = np.empty_like(bins)
        self.comm.Allreduce(bins, out, op=MPI.SUM)
        return out

    def locate(self, value: float) -> tuple[float, int]:
        """The smallest of the ranks' values and the rank that holds it (inf: none)."""
        if self.size == 1:
            return float(value), 0
        out = np.empty(self.size)
        self.comm.Allgather(np.array([value], np.float64), out)
        r = int(np.argmin(out))
        return float(out[r]), r

    def gather_rows(self, rows: np.ndarray) -> np.ndarray | None:
        """All ranks' rows (n_i, w) on rank 0, else None."""
        rows = np.ascontiguousarray(rows, np.float64)
        if self.size == 1:
            return rows.copy()
        counts = np.empty(self.size, np.int64) if self.rank == 0 else None
        self.comm.Gather(np.array([rows.size], np.int64), counts, root=0)
        if self.rank == 0:
            out = np.empty(int(counts.sum()))
            self.comm.Gatherv(rows.ravel(), [out, counts], root=0)
            return out.reshape(-1, rows.shape[1]) if rows.ndim == 2 else out
        self.comm.Gatherv(rows.ravel(), None, root=0)
        return None

    # ---- for collective output (io/collective.py): id-ordered tables across ranks
    def exscan(self, n: int) -> tuple[int, int]:
        """(sum of n over the lower ranks, sum over all ranks): where this rank's rows start
        in a table shared by all ranks, and the table's length."""
        if self.size == 1:
            return 0, int(n)
        below = self.comm.exscan(int(n))
        return (below or 0), int(self.comm.allreduce(int(n)))

    def exchange_rows(self, rows: np.ndarray, dest: np.ndarray) -> np.ndarray:
        """Send rows[i] (float64, (n, w)) to rank dest[i] (Alltoallv); the rows received,
        in rank order. Every rank calls it, with or without rows."""
        rows = np.ascontiguousarray(rows, np.float64)
        if self.size == 1:
            return rows.copy()
        width = rows.shape[1]
        order = np.argsort(dest, kind="stable")
        counts = np.bincount(dest, minlength=self.size).astype(np.int64)
        recv_counts = np.empty(self.size, np.int64)
        self.comm.Alltoall(counts, recv_counts)
        recv = np.empty((int(recv_counts.sum()), width))
        self.comm.Alltoallv([np.ascontiguousarray(rows[order]), (counts * width, None), MPI.DOUBLE],
                            [recv, (recv_counts * width, None), MPI.DOUBLE])
        return recv


_HALO_TAG = 10     # + direction (-1, +1): the two halo messages of a list build
_MIGRATE_TAG = 20
_REFRESH_TAG = 30  # the state message of a step to each peer


@dataclasses.dataclass
class HaloPlan:
    """A halo fixed at a list build. sends: (direction, dest, through the seam, owned rows
    sent, their Lees-Edwards x wrap, state buffer); recvs: (direction, source, first
    assembled row, state buffer); image_src/image_shift: the assembled rows (owned or
    received) whose periodic x images fill the last rows, and their x shifts; vel_jump: the
    Lees-Edwards velocity jump each halo row carries (0 but for copies through the seam, at
    the build's L_y)."""
    t_build: float
    box: Box | None = None  # the box at the build (a barostat's cell changes height between builds)
    sends: list = dataclasses.field(default_factory=list)
    recvs: list = dataclasses.field(default_factory=list)
    image_src: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    image_shift: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    n_halo: int = 0
    vel_jump: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    # (peer rank, send array, receive array): the refresh's one message each way per peer,
    # whose arrays the sends' and recvs' state buffers are views of (Strips._peer_messages)
    messages: list = dataclasses.field(default_factory=list)
    # the first assembled row of the copies if one peer rank sends them all (its message then
    # fills the rows from there in order), else None
    one_peer: int | None = None


def _assembled(g: Grains, rows) -> Assembled:
    """The assembled rows of a one-kernel build (its gid, pos, vel, angle, spin, radius, mass:
    owned grains, then halo), with room for their surface points; the owned grains' fields
    become views of them."""
    asm = Assembled(len(g), *rows, np.empty((len(rows[0]), g.n_points, 2)))
    for f in HALO:
        setattr(g, f, getattr(asm, f)[:len(g)])
    return asm


def _joined(links: list, wanted, at: int) -> np.ndarray:
    """One state array for the links that are `wanted`, their buffers (tuple slot `at`)
    replaced in `links` by consecutive row views of it."""
    picked = [k for k, link in enumerate(links) if wanted(link)]
    joined = np.empty((sum(len(links[k][at]) for k in picked), STATE_WIDTH))
    row = 0
    for k in picked:
        n = len(links[k][at])
        links[k] = (*links[k][:at], joined[row:row + n], *links[k][at + 1:])
        row += n
    return joined


def largest_strip_count(lo: float, hi: float, reach: float, open_ends: bool = False) -> int:
    """The most strips that Strips can make over [lo, hi] (equal heights: the edges of
    np.linspace, the same arithmetic as the start) with every strip at least `reach` high.
    open_ends: the two end strips reach to -inf and +inf (open y), so only the inner ones
    count and two strips always fit."""
    def fits(n):
        height = np.diff(np.linspace(lo, hi, n + 1))
        if open_ends:
            height = height[1:-1]
        return n == 1 or len(height) == 0 or float(np.min(height)) >= reach
    n = max(1, int((hi - lo) / reach)) + 1 if math.isfinite(hi - lo) else 1
    while n > 1 and not fits(n):
        n -= 1
    return max(n, 2) if open_ends else n


def balanced_edges(work: np.ndarray, lo: float, hi: float, n_strips: int, min_height: float) -> np.ndarray:
    """Edges lo = e_0 < ... < e_n = hi that split a work histogram (equal bins over [lo, hi])
    into n strips of equal work (linear within a bin), then pushed apart so that every strip
    is at least min_height high (possible while hi - lo >= n * min_height)."""
    work = np.asarray(work, float)
    bins = np.linspace(lo, hi, len(work) + 1)
    # a small uniform floor keeps the cumulative work strictly increasing (empty bins, no work)
    floor = 1e-9 * max(float(work.sum()), 1.0) / len(work)
    cum = np.concatenate([[0.0], np.cumsum(work + floor)])
    targets = cum[-1] * np.arange(1, n_strips) / n_strips
    edges = np.concatenate([[lo], np.interp(targets, cum, bins), [hi]])
    h = min_height * (1.0 + 1e-9)
    for k in range(1, n_strips):
        edges[k] = max(edges[k], edges[k - 1] + h)
    for k in range(n_strips - 1, 0, -1):
        edges[k] = min(edges[k], edges[k + 1] - h)
    edges[0], edges[-1] = lo, hi
    return edges
