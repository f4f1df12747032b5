"""Horizontal strips: each rank owns the grains with y in [edges[r], edges[r+1]).

Strips span the whole periodic x length, so x periodicity is rank-local (periodic images are
made here without messages). In y the ranks form a chain (walls, open) or a ring
(Lees-Edwards), whose closing link carries the shift dX(t) and the velocity jump. One rank
is the same code: its ring neighbour is itself.

All messages are buffer-based (numpy rows packed by `state`), never pickled objects.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from mpi4py import MPI

from ..state import Grains, Halo


class DecompositionError(ValueError):
    pass


@dataclasses.dataclass(frozen=True)
class Box:
    """The cell: x periodic over length_x (or open), y open, walled or Lees-Edwards."""
    length_x: float
    length_y: float
    periodic_x: bool
    y_boundary: str          # none | walls | lees_edwards
    shear_rate: float = 0.0  # lees_edwards only

    @property
    def le_velocity(self) -> float:
        """Velocity jump of the image one cell up: gamma_dot * L_y."""
        return self.shear_rate * self.length_y

    def le_shift(self, t: float) -> float:
        """dX(t) = gamma_dot L_y t (mod L_x): x offset of the image one cell up."""
        return math.fmod(self.le_velocity * t, self.length_x)


def wrap_x(x, length):
    """Map x into [0, L) with at most one add/subtract per crossing (exact, rank-independent)."""
    x = np.where(x >= length, x - length, x)
    return np.where(x < 0.0, x + length, x)


class Strips:
    def __init__(self, comm, box: Box, reach: float, y_range: tuple[float, float] | None = None):
        """reach: interaction range (largest centre distance at which grains interact)."""
        self.comm, self.box, self.reach = comm, box, reach
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        if box.periodic_x and box.length_x <= 2.0 * reach:
            raise DecompositionError(
                f"domain.length_x = {box.length_x} m is not more than twice the interaction range "
                f"{reach:.4g} m: a grain would meet two images of one neighbour; make the cell longer")
        if box.y_boundary == "none":
            lo, hi = y_range if y_range else (0.0, 1.0)
        else:
            lo, hi = 0.0, box.length_y
        self.set_edges(np.linspace(lo, hi, self.size + 1))
        self.ring = box.y_boundary == "lees_edwards"
        self.halo_seconds = 0.0

    # ---- geometry
    def set_edges(self, edges: np.ndarray):
        edges = np.asarray(edges, float).copy()
        if self.box.y_boundary == "none":
            edges[0], edges[-1] = -np.inf, np.inf
        height = np.diff(edges)
        if self.size > 1 and np.min(height) < self.reach:
            k = int(np.argmin(height))
            raise DecompositionError(
                f"strip {k} is {height[k]:.4g} m high, less than the interaction range {self.reach:.4g} m: "
                f"use fewer ranks (at most {int(self.box.length_y / self.reach)} for this cell)")
        self.edges = edges

    def owner(self, y: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.edges, y, side="right") - 1, 0, self.size - 1)

    def apply_box(self, g: Grains, t: float):
        """Fold grains that left the cell back in: x periodic wrap, Lees-Edwards y seam."""
        if self.ring:
            dx_le, u = self.box.le_shift(t), self.box.le_velocity
            for sign, mask in ((-1.0, g.pos[:, 1] >= self.box.length_y), (1.0, g.pos[:, 1] < 0.0)):
                if mask.any():
                    self._shift(g, mask, sign * dx_le, sign * self.box.length_y, sign * u)
        if self.box.periodic_x:
            old = g.pos[:, 0].copy()
            g.pos[:, 0] = wrap_x(g.pos[:, 0], self.box.length_x)
            moved = g.pos[:, 0] != old
            if moved.any() and g.n_points:
                g.points[moved, :, 0] += (g.pos[moved, 0] - old[moved])[:, None]

    def _shift(self, g, mask, dx, dy, du):
        g.pos[mask, 0] += dx
        g.pos[mask, 1] += dy
        g.vel[mask, 0] += du
        if g.n_points:
            g.points[mask, :, 0] += dx
            g.points[mask, :, 1] += dy

    # ---- migration: every grain goes to the rank whose strip holds it
    def migrate(self, g: Grains) -> Grains:
        if self.size == 1:
            return g
        dest = self.owner(g.pos[:, 1])
        order = np.argsort(dest, kind="stable")
        counts = np.bincount(dest, minlength=self.size).astype(np.int64)
        width = g.width()
        recv_counts = np.empty(self.size, np.int64)
        self.comm.Alltoall(counts, recv_counts)
        send = g.pack(order)
        recv = np.empty((int(recv_counts.sum()), width))
        self.comm.Alltoallv([send, (counts * width, None), MPI.DOUBLE],
                            [recv, (recv_counts * width, None), MPI.DOUBLE])
        return g.unpack(recv)

    # ---- halo: copies of grains within reach of this strip, from the neighbour strips
    def halo(self, g: Grains, t: float) -> Halo:
        t0 = MPI.Wtime()
        parts = []
        if self.ring or self.size > 1:
            parts += self._exchange_y(g, t)
        local = Halo.concat([Halo(g.n_points, g.slots, **{f: getattr(g, f) for f in Halo.FIELDS})] + parts,
                            g.n_points, g.slots)
        images = self._x_images(local) if self.box.periodic_x else None
        halo = Halo.concat(parts + ([images] if images is not None else []), g.n_points, g.slots)
        self.halo_seconds += MPI.Wtime() - t0
        return halo

    def _exchange_y(self, g: Grains, t: float) -> list[Halo]:
        y = g.pos[:, 1]
        lo, hi = self.edges[self.rank], self.edges[self.rank + 1]
        parts = []
        # down: my bottom layer goes to the strip below; up: my top layer to the strip above
        for direction in (-1, +1):
            dest = self.rank + direction
            source = self.rank - direction
            seam_out = dest < 0 or dest >= self.size
            seam_in = source < 0 or source >= self.size
            if not self.ring:
                dest = dest if not seam_out else MPI.PROC_NULL
                source = source if not seam_in else MPI.PROC_NULL
            else:
                dest %= self.size
                source %= self.size
            if dest == MPI.PROC_NULL:
                send = np.zeros((0, 0))
            else:
                sel = np.flatnonzero(y < lo + self.reach) if direction < 0 else np.flatnonzero(y >= hi - self.reach)
                rows = Halo(g.n_points, g.slots, **{f: getattr(g, f)[sel] for f in Halo.FIELDS})
                if seam_out:
                    rows = self._through_seam(rows, t, up=direction < 0)
                send = rows.pack()
            recv = self._sendrecv(send, dest, source, g, tag=10 + direction)
            if recv is not None:
                parts.append(Halo(g.n_points, g.slots).unpack(recv))
        return parts

    def _through_seam(self, rows: Halo, t: float, up: bool) -> Halo:
        """Image of rows one cell up (+L_y, +dX, +U) or down, for the Lees-Edwards link."""
        s = 1.0 if up else -1.0
        old_x = rows.pos[:, 0].copy()
        rows.pos[:, 0] = wrap_x(rows.pos[:, 0] + s * self.box.le_shift(t), self.box.length_x)
        rows.pos[:, 1] += s * self.box.length_y
        rows.vel[:, 0] += s * self.box.le_velocity
        if rows.n_points:
            rows.points[:, :, 0] += (rows.pos[:, 0] - old_x)[:, None]
            rows.points[:, :, 1] += s * self.box.length_y
        return rows

    def _sendrecv(self, send, dest, source, g, tag):
        width = Halo(g.n_points, g.slots).width()
        if dest == self.rank and source == self.rank:
            return send if len(send) else None  # a ring of one rank sends to itself
        n_send = np.array([len(send)], np.int64)
        n_recv = np.zeros(1, np.int64)
        self.comm.Sendrecv(n_send, dest=dest, sendtag=tag, recvbuf=n_recv, source=source, recvtag=tag)
        if source == MPI.PROC_NULL:
            n_recv[0] = 0
        recv = np.empty((int(n_recv[0]), width))
        sendbuf = send if len(send) else np.empty((0, width))
        self.comm.Sendrecv(np.ascontiguousarray(sendbuf), dest=dest, sendtag=tag + 100,
                           recvbuf=recv, source=source, recvtag=tag + 100)
        return recv if source != MPI.PROC_NULL and len(recv) else None

    def _x_images(self, rows: Halo) -> Halo | None:
        """Periodic images across the x seam of owned and received grains within reach."""
        L, x = self.box.length_x, rows.pos[:, 0]
        out = []
        for shift, sel in ((L, np.flatnonzero(x < self.reach)), (-L, np.flatnonzero(x >= L - self.reach))):
            if len(sel):
                img = rows.take(sel)
                img.pos[:, 0] += shift
                if img.n_points:
                    img.points[:, :, 0] += shift
                out.append(img)
        return Halo.concat(out, rows.n_points, rows.slots) if out else None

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

    def gather_rows(self, rows: np.ndarray) -> np.ndarray | None:
        """All ranks' rows (n_i, w) on rank 0, else None."""
        rows = np.ascontiguousarray(rows, np.float64)
        if self.size == 1:
            return rows.copy()
        counts = self.comm.gather(rows.size, root=0)
        if self.rank == 0:
            out = np.empty(sum(counts))
            self.comm.Gatherv(rows.ravel(), [out, counts], root=0)
            return out.reshape(-1, rows.shape[1]) if rows.ndim == 2 else out
        self.comm.Gatherv(rows.ravel(), None, root=0)
        return None
