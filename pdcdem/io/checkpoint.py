"""Checkpoints: the full state at the last snapshot, enough to continue bit for bit.

NAME.checkpoint.h5 (one file, replaced at every snapshot):
  attrs                    format = "pdcdem-checkpoint", format_version, step, time, dt,
                           build_step (of the last neighbour-list build), n_grains, scene_toml,
                           code_version, writer, ranks, snapshot_file, complete = 1 (set last)
  /grains/<field>          [id] in global-id order: gid, pos, vel, angle, spin, radius, mass,
                           inertia, force, torque (the forces of the last step: a restart does
                           not recompute them, so velocity Verlet continues bit for bit),
                           pos_ref (position at the last list build: a restart rebuilds that
                           build's halo and lists and keeps its rebuild schedule),
                           h_n (tangential springs per grain); wall grains (rough walls)
                           have infinite mass and inertia
  attrs boundary_*         a pressure-controlled wall's y, v and y at the last build
  /grains/history/<field>  partner, point, xi, weight: the springs of all grains, h_n[i] of them for
                           grain i, in id order (compressed-row layout, no empty slots)
  /recorders/<name>/...    recorder state (profile window sums, ...)

It is written collectively (mpio, or per-rank part files in NAME.checkpoint.parts/s<step>/
joined by virtual datasets) to NAME.checkpoint.h5.tmp, and rank 0 renames it over the
previous checkpoint only once every rank has closed it: a crash mid-checkpoint leaves the
previous one intact. Surface points are not stored: they are rigid in this version and
rebuilt from position and angle (store them once grains deform).
"""
from __future__ import annotations

import os
import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from .collective import H5Set, id_blocks

FORMAT, FORMAT_VERSION = "pdcdem-checkpoint", 3  # 3: the springs' weights (grains/history/weight)
# checkpoint field -> (Grains attribute, per-grain shape, dtype)
FIELDS = {
    "gid": ("gid", (), np.int64), "pos": ("pos", (2,), np.float64), "vel": ("vel", (2,), np.float64),
    "angle": ("angle", (), np.float64), "spin": ("spin", (), np.float64),
    "radius": ("radius", (), np.float64), "mass": ("mass", (), np.float64),
    "inertia": ("inertia", (), np.float64), "force": ("force", (2,), np.float64),
    "torque": ("torque", (), np.float64), "pos_ref": ("pos_ref", (2,), np.float64),
    "h_n": ("h_n", (), np.int32),  # h_n last: the slots follow it
}
HISTORY = {"partner": ("h_partner", np.int64), "point": ("h_point", np.int32), "xi": ("h_xi", np.float64),
           "weight": ("h_w", np.float64)}
# scene keys a restart may change: they do not alter the trajectory
MAY_CHANGE = ("time.t_end", "scene.description", "output.", "parallel.", "guards.")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the cause."""


def checkpoint_path(h5_path: Path) -> Path:
    h5_path = Path(h5_path)
    return h5_path.with_name(h5_path.stem + ".checkpoint.h5")


def write_checkpoint(path: Path, sim, kind: str, recorders: dict, snapshot_file: str):
    """Collective. `recorders`: name -> {key: scalar or array}. Scalars become attributes and
    must be equal on every rank; arrays must have the same shape on every rank, and rank 0's
    values are stored."""
    path = Path(path)
    g, strips = sim.grains, sim.strips
    k_max = int(strips.max([float(g.h_n.max()) if len(g) else 0.0])[0])
    cols = [np.asarray(getattr(g, src), np.float64).reshape(len(g), int(np.prod(shape)))
            for src, shape, _ in FIELDS.values()]
    cols += [np.asarray(getattr(g, src)[:, :k_max], np.float64) for src, _ in HISTORY.values()]
    width = sum(c.shape[1] for c in cols)
    table = np.hstack(cols) if len(g) else np.zeros((0, width))
    n_total = int(strips.sum([len(g)])[0])
    rows, offset = id_blocks(strips, table, n_total)

    parts = path.with_name(path.stem + ".parts")
    step_parts = parts / f"s{sim.step_count:010d}"
    tmp = path.with_name(path.name + ".tmp")
    hset = H5Set(tmp, strips, kind, sim.comm, parts=step_parts)
    hset.clear()
    with hset.open("w") as h:
        h.attrs("/", {"format": FORMAT, "format_version": FORMAT_VERSION, "step": sim.step_count,
                      "time": sim.t, "dt": sim.dt, "build_step": sim.build_step, "n_grains": n_total, "scene_toml": sim.scene.to_toml(),
                      "code_version": __version__, "writer": kind, "ranks": strips.size,
                      "snapshot_file": snapshot_file, "complete": 0})
        if getattr(sim, "boundary", None) is not None:  # a moving wall's state (the same on every rank)
            h.attrs("/", {f"boundary_{k}": v for k, v in sim.boundary.state().items()})
        h.set_block(offset, len(rows), n_total)
        col = 0
        for name, (_, shape, dtype) in FIELDS.items():
            w = int(np.prod(shape))
            h.put_rows(f"grains/{name}", rows[:, col:col + w].reshape((len(rows),) + shape), dtype)
            col += w
        h_n = rows[:, col - 1].astype(np.int64)  # the last field's column
        used = np.arange(k_max)[None, :] < h_n[:, None]
        s_offset, s_total = strips.exscan(int(used.sum()))
        h.set_block(s_offset, int(used.sum()), s_total)
        for name, (_, dtype) in HISTORY.items():
            h.put_rows(f"grains/history/{name}", rows[:, col:col + k_max][used], dtype)
            col += k_max
        for rec, state in recorders.items():
            scalars = {k: v for k, v in state.items() if np.ndim(v) == 0}
            h.attrs(f"recorders/{rec}", scalars)
            for key, value in state.items():
                if np.ndim(value):
                    h.put_global(f"recorders/{rec}/{key}", value, np.shape(value), np.asarray(value).dtype)
        h.attrs("/", {"complete": 1})
    if strips.rank == 0:
        os.replace(tmp, path)
        if parts.exists():  # part folders of older checkpoints (virtual writer)
            for old in parts.iterdir():
                if old != step_parts:
                    shutil.rmtree(old, ignore_errors=True)
    strips.max([0.0])  # every rank returns once the new checkpoint is in place


@dataclass
class Checkpoint:
    path: Path
    step: int
    time: float
    dt: float
    build_step: int    # the step of the last neighbour-list build
    scene_toml: str
    snapshot_file: str
    grains: dict       # field -> array, all grains in id order
    history: dict      # partner/point/xi, compressed rows
    recorders: dict    # name -> {key: value}
    boundary: dict = None  # a pressure wall's state: y, v, y_build (attributes boundary_*)

    def rows_for(self, mine: np.ndarray, n_points: int, slots: int):
        """Grains of the rows `mine` (indices into the id-ordered table), histories included."""
        from ..state import Grains
        h_n = self.grains["h_n"].astype(np.int64)
        if h_n.max(initial=0) > slots:
            raise CheckpointError(f"{self.path}: a grain has {h_n.max()} tangential springs, more than "
                                  f"contact.history_slots = {slots} of this scene; raise it")
        start = np.cumsum(h_n) - h_n
        arrays = {src: self.grains[name][mine] for name, (src, *_) in FIELDS.items()}
        g = Grains(n_points, slots, len(mine), **arrays)
        g.h_partner[:] = -9
        for i, row in enumerate(mine):
            k = h_n[row]
            if k:
                sl = slice(start[row], start[row] + k)
                for name, (src, _) in HISTORY.items():
                    getattr(g, src)[i, :k] = self.history[name][sl]
        return g


def read_checkpoint(path: Path, scene=None, dt: float | None = None) -> Checkpoint:
    """Read and check a checkpoint (every rank reads the same file, so all reach the same verdict).
    Raises CheckpointError naming the cause: unreadable, truncated, incomplete, or made by
    another scene (keys listed) or time step."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"restart file {path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise CheckpointError(f"restart file {path} is not a readable HDF5 file ({_first_line(e)}); it may be "
                              "truncated or corrupt: use an earlier checkpoint or start afresh") from None
    try:
        with f:
            if "format" not in f.attrs and "grains" not in f and "particles" in f:
                raise CheckpointError(f"{path} is a snapshot file; restart from its checkpoint "
                                      f"{checkpoint_path(path).name} next to it")
            if f.attrs.get("format") != FORMAT:
                raise CheckpointError(f"{path} is not a pdcdem checkpoint (no format = '{FORMAT}' attribute)")
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                raise CheckpointError(f"{path}: checkpoint format version {f.attrs.get('format_version')}, "
                                      f"this pdcdem reads version {FORMAT_VERSION}")
            if int(f.attrs.get("complete", 0)) != 1:
                raise CheckpointError(f"{path}: checkpoint is incomplete (writing was interrupted)")
            n = int(f.attrs["n_grains"])
            grains, history = {}, {}
            for name, (_, shape, dtype) in FIELDS.items():
                grains[name] = _read(f, f"grains/{name}", (n,) + shape, path).astype(dtype)
            n_slots = int(grains["h_n"].sum())
            for name, (_, dtype) in HISTORY.items():
                history[name] = _read(f, f"grains/history/{name}", (n_slots,), path).astype(dtype)
            # a missing part file reads as fill values (-1, NaN): catch it here
            gid = grains["gid"]
            # wall grains have infinite mass and inertia (operations/walls.py)
            finite = all(np.isfinite(v).all() if k not in ("mass", "inertia") else not np.isnan(v).any()
                         for k, v in grains.items()) and np.isfinite(history["xi"]).all()
            if len(gid) and (gid[0] < 0 or np.any(np.diff(gid) <= 0) or not finite):
                raise CheckpointError(f"{path}: grain rows are missing or not finite (a part file of the "
                                      "virtual writer may be missing); the checkpoint is corrupt")
            recorders = {}
            for rec, group in f.get("recorders", {}).items():
                state = dict(group.attrs)
                for key, d in group.items():
                    state[key] = d[()]
                recorders[rec] = state
            boundary = {k[len("boundary_"):]: float(v) for k, v in f.attrs.items() if k.startswith("boundary_")}
            ck = Checkpoint(path, int(f.attrs["step"]), float(f.attrs["time"]), float(f.attrs["dt"]),
                            int(f.attrs["build_step"]), str(f.attrs["scene_toml"]), str(f.attrs["snapshot_file"]), grains, history, recorders,
                            boundary)
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"restart file {path} cannot be read ({_first_line(e)}); it may be truncated "
                              "or corrupt: use an earlier checkpoint or start afresh") from None
    if scene is not None:
        _same_scene(ck, scene)
    if dt is not None and dt != ck.dt:
        raise CheckpointError(f"{path}: written with dt = {ck.dt!r} s, this scene gives dt = {dt!r} s")
    return ck


def _read(f, name, shape, path):
    if name not in f:
        raise CheckpointError(f"{path}: dataset /{name} is missing; the checkpoint is incomplete")
    d = f[name]
    if d.shape != shape:
        raise CheckpointError(f"{path}: /{name} has shape {d.shape}, expected {shape}; the checkpoint is corrupt")
    return d[()]


def _same_scene(ck: Checkpoint, scene):
    from ..scene import SCHEMA, from_dict
    was = from_dict(tomllib.loads(ck.scene_toml), f"{ck.path}")
    diff = [k.path for k in SCHEMA if not k.path.startswith(MAY_CHANGE) and was[k.path] != scene[k.path]]
    if diff:
        shown = ", ".join(f"{k} = {was[k]!r} there, {scene[k]!r} here" for k in diff)
        raise CheckpointError(f"{ck.path} was written by a different scene: {shown}; only time.t_end and "
                              "output/parallel/guards keys may change on a restart")


def _first_line(e) -> str:
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
