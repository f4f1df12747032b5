"""Structure-of-arrays storage of grains and their surface points, keyed by global id.

`Grains` holds the grains a rank owns, with everything that must travel when a grain
migrates (state, tangential-spring history, the position at the last neighbour-list build)
and their surface points, which do not travel: they are valid where the force kernels
placed them this step (from position and angle, physics/surface.py: the arcs a pair reads,
whole grains at a wall), and hold an older step's (or nothing) elsewhere. `Halo` holds
read-only copies of other grains (from neighbour strips or periodic images). `Assembled` keeps owned and halo grains in one set of arrays, the ones
the force kernels read, allocated at each list build and updated in place between builds.
Rows can be packed into one float64 matrix per message (ids are exact below 2**53).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .physics import history

# field -> (per-grain shape, dtype); shapes with "P" use the number of surface points,
# "K" the number of history slots
OWNED = {
    "gid": ((), np.int64), "pos": ((2,), np.float64), "vel": ((2,), np.float64),
    "angle": ((), np.float64), "spin": ((), np.float64), "radius": ((), np.float64),
    "mass": ((), np.float64), "inertia": ((), np.float64),
    "force": ((2,), np.float64), "torque": ((), np.float64),
    "points": (("P", 2), np.float64),
    "h_n": ((), np.int32), "h_partner": (("K",), np.int64), "h_point": (("K",), np.int32),
    "h_xi": (("K",), np.float64), "h_w": (("K",), np.float64),
    "pos_ref": ((2,), np.float64),  # position at the last neighbour-list build
}
HALO = ("gid", "pos", "vel", "angle", "spin", "radius", "mass", "points")


def resized(a: np.ndarray, n: int, fill=0) -> np.ndarray:
    """`a` with n rows: a prefix view of a's own memory when that holds n rows (so a shrink
    then a regrowth move nothing), else a new array with 5% room to grow. Rows beyond a's
    old length are set to `fill`."""
    old = len(a)
    if n <= old:
        return a[:n]
    base = a.base
    if (base is not None and base.ndim == a.ndim and base.shape[1:] == a.shape[1:] and base.dtype == a.dtype
            and base.flags.c_contiguous and base.ctypes.data == a.ctypes.data and len(base) >= n):
        out = base[:n]
    else:
        out = np.empty((n + n // 20 + 16,) + a.shape[1:], a.dtype)[:n]
        out[:old] = a
    out[old:] = fill
    return out


def _shape(spec, n_points, slots):
    return tuple(n_points if s == "P" else slots if s == "K" else s for s in spec)


class _Rows:
    FIELDS: dict = {}

    def __init__(self, n_points: int, slots: int, n: int = 0, **arrays):
        self.n_points, self.slots = n_points, slots
        for name, (spec, dtype) in self.FIELDS.items():
            arr = arrays.get(name)
            if arr is None:
                arr = np.zeros((n,) + _shape(spec, n_points, slots), dtype)
            setattr(self, name, np.ascontiguousarray(arr, dtype))

    def __len__(self):
        return len(self.gid)

    def _like(self, **arrays):
        return type(self)(self.n_points, self.slots, **arrays)

    def take(self, index) -> "_Rows":
        return self._like(**{f: getattr(self, f)[index] for f in self.FIELDS})

    def replaced(self, leave, arrivals: "_Rows", skip=()) -> "_Rows":
        """These rows with the rows `leave` (ascending) gone and `arrivals` added, in place:
        arrivals, then the last rows, fill the holes, and the rest of the arrivals go at the
        end, so only the rows that leave, arrive or fill a hole move (gathering every field
        of every grain at each list build was most of a 2-rank DCDEM step's halo part). Row
        order is free: the kernels sum forces in global-id order. Fields in `skip` are only
        resized (placed anew by the kernels)."""
        n, m = len(self), len(arrivals)
        n_new = n - len(leave) + m
        holes = leave[leave < n_new]
        tail = np.setdiff1d(np.arange(n_new, n), leave, assume_unique=True)  # kept rows past the new end
        n_in = min(m, len(holes))  # arrivals that fill holes; the tail fills the others
        for f in self.FIELDS:
            a = getattr(self, f)
            if f not in skip:
                new = getattr(arrivals, f)
                a[holes[:n_in]] = new[:n_in]
                a[holes[n_in:]] = a[tail]
            a = resized(a, n_new)
            if f not in skip:
                a[n:] = new[n_in:]
            setattr(self, f, a)
        return self

    # one float64 row per grain, for buffer-based MPI messages (math.prod, not np.prod: these
    # run for every field at each migration, and np.prod of a tuple costs ~5 us)
    def width(self, skip=()) -> int:
        """Columns of a packed row (pack) without the fields `skip`."""
        return sum(math.prod(_shape(s, self.n_points, self.slots)) for f, (s, _) in self.FIELDS.items()
                   if f not in skip)

    def pack(self, index=None, skip=()) -> np.ndarray:
        """The rows `index` as one float64 matrix, without the fields `skip`."""
        rows = self if index is None else self.take(index)
        cols = [getattr(rows, f).reshape(len(rows), math.prod(_shape(spec, self.n_points, self.slots)))
                for f, (spec, _) in self.FIELDS.items() if f not in skip]  # explicit widths: 0 rows cannot use -1
        return np.ascontiguousarray(np.hstack(cols), dtype=np.float64)

    def unpack(self, buf: np.ndarray, skip=()) -> "_Rows":
        """Rows from pack(..., skip); the fields `skip` are zero."""
        n, arrays, col = len(buf), {}, 0
        for f, (spec, dtype) in self.FIELDS.items():
            if f in skip:
                continue
            shape = _shape(spec, self.n_points, self.slots)
            w = math.prod(shape)
            arrays[f] = buf[:, col:col + w].reshape((n,) + shape).astype(dtype)
            col += w
        return self._like(n=n, **arrays)


class Grains(_Rows):
    FIELDS = OWNED

    @classmethod
    def create(cls, pos, vel, radius, mass, inertia, gid=None, angle=None, spin=None,
               n_points=0, slots=16) -> "Grains":
        n = len(pos)
        g = cls(n_points, slots, n,
                pos=pos, vel=vel, radius=radius, mass=mass, inertia=inertia,
                gid=np.arange(n) if gid is None else gid,
                angle=np.zeros(n) if angle is None else angle,
                spin=np.zeros(n) if spin is None else spin)
        g.h_partner[:] = -9
        g.pos_ref[:] = g.pos
        return g

    def empty_history(self):
        return history.empty(len(self), self.slots)

    def set_history(self, hist):
        self.h_n, self.h_partner, self.h_point, self.h_xi, self.h_w = hist


class Halo(_Rows):
    FIELDS = {f: OWNED[f] for f in HALO}


@dataclasses.dataclass
class Assembled:
    """Owned grains (rows [0, n_own)) followed by halo grains, as the force kernels read them.

    Allocated at a list build; the owned grains' fields of HALO then become views of the first
    rows, so integrating them updates these arrays, and the halo rows are refreshed in place."""
    n_own: int
    gid: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    angle: np.ndarray
    spin: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    points: np.ndarray

    @classmethod
    def around(cls, own: Grains, halo: Halo) -> "Assembled":
        """Owned and halo rows in new arrays, the owned grains' fields rebound to views of them.
        Surface points are left unset (rigid: placed from position and angle after each build
        and step), which spares copying every point at each build."""
        n_all = len(own) + len(halo)
        fields = [np.concatenate([getattr(own, f), getattr(halo, f)]) for f in HALO[:-1]]
        asm = cls(len(own), *fields, np.empty((n_all, own.n_points, 2)))
        for f in HALO:
            setattr(own, f, getattr(asm, f)[:len(own)])
        return asm

    def __len__(self):
        return len(self.gid)
