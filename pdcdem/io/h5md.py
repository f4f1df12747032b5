"""HDF5 output laid out after H5MD, written collectively, opened and closed per output so a
crash or a SIGTERM leaves a readable file.

/h5md                           version, creator (pdcdem and its version), author
/parameters                     attributes: the scene as TOML, dt, ranks, writer, versions
/particles/grains/box           dimension = 2, boundary, edges
/particles/grains/<field>/      step, time (hard links to position's), value [frame][id]...
                                fields: id, position, velocity, angle, spin, radius; rows in
                                global-id order, so the file does not depend on the ranks
/observables/profiles/<q>/      step, time, value [frame][bin] (see analysis/profiles.py)
/observables/<name>             impact traces and summaries (rank 0)

Next to it: NAME.xmf (ParaView), NAME.checkpoint.h5 (restart, io/checkpoint.py) and, with
the virtual writer, NAME.h5.parts/ (the per-rank files its datasets point into).
"""
from __future__ import annotations

import getpass
import math
import time
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from .collective import ENV, H5Set, has_mpio, id_blocks, writer_kind

# H5MD element -> (Grains attribute, per-grain shape, dtype, unit)
SNAPSHOT_FIELDS = {
    "id": ("gid", (), np.int64, None),
    "position": ("pos", (2,), np.float64, "m"),
    "velocity": ("vel", (2,), np.float64, "m s-1"),
    "angle": ("angle", (), np.float64, "rad"),
    "spin": ("spin", (), np.float64, "rad s-1"),
    "radius": ("radius", (), np.float64, "m"),
}
GRAINS = "particles/grains"
PROFILES = "observables/profiles"


class OutputError(ValueError):
    """An existing output file that a restart cannot continue."""


def table_of(fields: dict, spec: dict) -> np.ndarray:
    """Per-grain arrays -> one float64 row per grain, in the order of `spec` (gid first)."""
    n = len(fields["gid"])
    cols = [np.asarray(fields[src], np.float64).reshape(n, int(np.prod(shape))) for src, shape, *_ in spec.values()]
    return np.hstack(cols) if n else np.zeros((0, sum(int(np.prod(s)) for _, s, *_ in spec.values())))


def columns_of(rows: np.ndarray, spec: dict) -> dict:
    """Inverse of `table_of`: element name -> array of its shape and dtype."""
    out, col = {}, 0
    for name, (_, shape, dtype, *_) in spec.items():
        w = int(np.prod(shape))
        out[name] = rows[:, col:col + w].reshape((len(rows),) + shape).astype(dtype)
        col += w
    return out


def run_parameters(sim, kind: str) -> dict:
    """What a file says about how it was made."""
    return {"scene_name": sim.scene["scene.name"], "scene_toml": sim.scene.to_toml(),
            "scene_source": sim.scene.source, "dt": sim.dt, "ranks": sim.strips.size, "writer": kind,
            "code_version": __version__, "h5py_version": h5py.__version__,
            "hdf5_version": h5py.version.hdf5_version}


class Output:
    """One run's file. Every method is collective: all ranks call it at the same step."""

    def __init__(self, path: Path, strips, comm, n_grains: int, parameters: dict, box=None,
                 writer: str | None = None, resume_step: int | None = None, log=None):
        self.path = Path(path)
        self.strips, self.rank = strips, strips.rank
        self.n_grains = int(n_grains)
        self.kind = writer_kind(writer)
        self.file = H5Set(self.path, strips, self.kind, comm)
        self.frames: list[tuple[int, float]] = []  # (step, time) of the snapshots, on every rank
        self.seconds = 0.0  # wall time spent writing snapshots
        self.log = log or (lambda text: None)
        if self.kind == "virtual":  # said once per run, by rank 0
            why = f"{ENV}=virtual" if has_mpio() else "h5py has no MPI support here"
            self.log(f"note: {why}: snapshots go to per-rank files in {self.file.parts.name}/ joined by "
                     f"virtual datasets in {self.path.name}")
        if resume_step is not None and self.path.exists():
            self._resume(resume_step, parameters)
        else:
            self._create(parameters, box)

    @classmethod
    def of(cls, sim, path: Path, writer: str | None = None, resume_step: int | None = None) -> "Output":
        kind = writer_kind(writer)
        n = int(sim.strips.sum([len(sim.grains)])[0])
        return cls(path, sim.strips, sim.comm, n, run_parameters(sim, kind), sim.box, kind, resume_step, sim.log)

    def _create(self, parameters: dict, box):
        self.file.clear()
        with self.file.open("w") as h:
            h.attrs("h5md", {"version": np.array([1, 1])})
            h.attrs("h5md/creator", {"name": "pdcdem", "version": __version__})
            h.attrs("h5md/author", {"name": _user()})
            h.attrs("parameters", dict(parameters, part_files=self.strips.size if self.kind == "virtual" else 0))
            if box is not None:
                h.attrs(f"{GRAINS}/box", {"dimension": 2, "boundary": np.array(
                    ["periodic" if box.periodic_x else "none",
                     "periodic" if box.y_boundary == "lees_edwards" else "none"], dtype="S8")})
                if math.isfinite(box.length_x):
                    h.put_global(f"{GRAINS}/box/edges", [box.length_x, box.length_y], (2,))
            else:
                h.attrs(f"{GRAINS}/box", {"dimension": 2, "boundary": np.array(["none", "none"], dtype="S8")})

    def _resume(self, step: int, parameters: dict):
        """Continue an existing file after a restart at `step`: drop what came after it."""
        with h5py.File(self.path, "r") as f:  # every rank reads; nobody writes yet
            par = f["parameters"].attrs
            was, parts = str(par.get("writer", "mpio")), int(par.get("part_files", 0))
            if was != self.kind or (was == "virtual" and parts != self.strips.size):
                how = f"{parts} per-rank files (restart it on {parts} ranks with {ENV}=virtual)" \
                    if was == "virtual" else "the mpio writer (restart it where h5py has MPI)"
                raise OutputError(f"{self.path} was written with {how}; this run would write "
                                  f"{self.kind}{' on %d ranks' % self.strips.size if self.kind == 'virtual' else ''}")
            snap = f[f"{GRAINS}/position/step"][:] if f"{GRAINS}/position/step" in f else np.zeros(0, int)
            times = f[f"{GRAINS}/position/time"][:] if len(snap) else np.zeros(0)
            keep_snap = int(np.sum(snap <= step))
            keep_prof = 0
            if f"{PROFILES}/complete/value" in f:
                p_step = f[f"{PROFILES}/complete/step"][:]
                complete = f[f"{PROFILES}/complete/value"][:]
                # a window cut short by the stop is continued by the restarted run
                keep_prof = int(np.sum((p_step < step) | ((p_step == step) & (complete == 1))))
            profile_series = list(f[PROFILES].keys()) if PROFILES in f else []
            restarts = np.asarray(par.get("restarted_at_steps", np.zeros(0, np.int64)), np.int64)
        self.file.sync()  # nobody opens it for writing while another rank still reads (file locks)
        with self.file.open("a") as h:
            for name in SNAPSHOT_FIELDS:
                for item in ("value", "step", "time"):
                    h.truncate(f"{GRAINS}/{name}/{item}", keep_snap)
            for name in profile_series:
                for item in ("value", "step", "time"):
                    h.truncate(f"{PROFILES}/{name}/{item}", keep_prof)
            h.attrs("parameters", {"restarted_at_steps": np.append(restarts, step),
                                   "ranks_after_restart": self.strips.size})
        self.frames = [(int(s), float(t)) for s, t in zip(snap[:keep_snap], times[:keep_snap])]

    # ---- snapshots
    def snapshot(self, step: int, t: float, fields: dict):
        """Append one frame of every grain (fields: this rank's arrays by Grains name)."""
        t0 = time.perf_counter()
        rows, offset = id_blocks(self.strips, table_of(fields, SNAPSHOT_FIELDS), self.n_grains)
        cols = columns_of(rows, SNAPSHOT_FIELDS)
        first = not self.frames
        with self.file.open("a") as h:
            h.set_block(offset, len(rows), self.n_grains)
            base = f"{GRAINS}/position"
            h.append_global(f"{base}/step", step, (), np.int64)
            h.append_global(f"{base}/time", t, ())
            for name, (_, _, dtype, unit) in SNAPSHOT_FIELDS.items():
                h.append_rows(f"{GRAINS}/{name}/value", cols[name], dtype)
                if first:
                    if name != "position":
                        h.link(f"{base}/step", f"{GRAINS}/{name}/step")
                        h.link(f"{base}/time", f"{GRAINS}/{name}/time")
                    if unit:
                        h.attrs(f"{GRAINS}/{name}/value", {"unit": unit})
            if first:
                h.attrs(f"{base}/time", {"unit": "s"})
        self.frames.append((int(step), float(t)))
        if self.rank == 0:
            from .xdmf import write_xdmf
            write_xdmf(self.path, self.frames, self.n_grains)
        self.seconds += time.perf_counter() - t0

    # ---- time series of small arrays that rank 0 holds (profiles)
    def series(self, group: str, step: int, t: float, values: dict, shapes: dict,
               static: dict | None = None, attrs: dict | None = None, units: dict | None = None,
               dtypes: dict | None = None):
        """Append one frame to group/<name>/{step,time,value} for each name of `shapes`;
        `values` holds the arrays on rank 0 (None elsewhere). step/time are shared links."""
        names = list(shapes)
        with self.file.open("a") as h:
            first = not h.exists(f"{group}/{names[0]}/step")
            h.append_global(f"{group}/{names[0]}/step", step, (), np.int64)
            h.append_global(f"{group}/{names[0]}/time", t, ())
            for name in names:
                shape = shapes[name]
                dtype = (dtypes or {}).get(name, np.float64)
                h.append_global(f"{group}/{name}/value", None if values is None else values[name], shape, dtype)
                if first and name != names[0]:
                    h.link(f"{group}/{names[0]}/step", f"{group}/{name}/step")
                    h.link(f"{group}/{names[0]}/time", f"{group}/{name}/time")
                if first and units and units.get(name):
                    h.attrs(f"{group}/{name}/value", {"unit": units[name]})
            if first:
                for key, value in (static or {}).items():
                    h.put_global(f"{group}/{key}", value, np.shape(value))
                h.attrs(group, attrs or {})

    # ---- rank-0 results at the end (impact diagnostics)
    def observable(self, name: str, data: dict | None, attrs: dict | None = None, units: dict | None = None):
        """Collective: rank 0 writes `data` (others pass None) with serial h5py, after all
        collective opens have closed; every rank returns once the file is whole again.
        `units`: a `unit` attribute for the datasets it names."""
        if self.rank == 0 and data is not None:
            with h5py.File(self.path, "a") as f:
                obs = f.require_group("observables")
                if name in obs:
                    del obs[name]
                group = obs.create_group(name)
                for key, value in data.items():
                    group.create_dataset(key, data=np.asarray(value))
                    if units and key in units:
                        group[key].attrs["unit"] = units[key]
                for key, value in (attrs or {}).items():
                    group.attrs[key] = value
        self.file.sync()


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no login name in some containers
        return "unknown"
