"""HDF5 output laid out after H5MD, written collectively, opened and closed per output so a
crash or a SIGTERM leaves a readable file.

/h5md                           version, creator (pdcdem and its version), author
/parameters                     attributes: the scene as TOML, dt, ranks, writer, versions
/particles/grains/box           dimension = 2, boundary, edges
/particles/grains/<field>/      step, time (hard links to position's), value [frame][id]...
                                fields: id, position, velocity, angle, spin, radius; rows in
                                global-id order, so the file does not depend on the ranks
/observables/profiles/<q>/      step, time, value [frame][bin] (see analysis/profiles.py)
/observables/stress/<q>/        step, time, value [frame][bin]... (analysis/stress.py)
/observables/wall_stress/<q>/   step, time, value [frame][wall]
/observables/<name>             impact traces and summaries (rank 0)
/contacts/                      output.contacts: every contact at each snapshot, rows of all
                                frames one after the other (frame_start, frame_count per frame)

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
from .collective import DISK, ENV, Disk, H5Set, has_mpio, id_blocks, writer_kind, writing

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
CONTACTS = "contacts"
STRESS = "observables/stress"
WALL_STRESS = "observables/wall_stress"


class OutputError(ValueError):
    """An output that cannot be written or continued; the message names the file and the fix."""


# bytes of the HDF5 objects an output adds besides its data (headers, links, attributes)
HEADER_BYTES = 16 * 1024
# series frames queued before a write (Output.series): a wall-stress frame is ~100 bytes, a
# stress window's ~20 kB at 25 bins
SERIES_BATCH = 64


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
            "hdf5_version": h5py.version.hdf5_version,
            # how the initial state was prepared (initial.kind = compressed_pack, file)
            **{f"prepared_{k}": v for k, v in (getattr(sim, "preparation", None) or {}).items()}}


class Output:
    """One run's file. Every method is collective: all ranks call it at the same step."""

    def __init__(self, path: Path, strips, comm, n_grains: int, parameters: dict, box=None,
                 writer: str | None = None, resume_step: int | None = None, log=None, disk: Disk = DISK):
        """disk: free space asked before each output, and the stall watchdog (collective.Disk)."""
        self.path = Path(path)
        self.strips, self.rank = strips, strips.rank
        self.n_grains = int(n_grains)
        self.kind = writer_kind(writer)
        self.disk = disk
        self.file = H5Set(self.path, strips, self.kind, comm, disk=disk)
        self.frames: list[tuple[int, float]] = []  # (step, time) of the snapshots, on every rank
        self._queued: list[tuple] = []  # series frames not yet in the file (series, flush)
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
    def of(cls, sim, path: Path, writer: str | None = None, resume_step: int | None = None,
           disk: Disk = DISK) -> "Output":
        kind = writer_kind(writer)
        n = int(sim.strips.sum([len(sim.grains)])[0])
        return cls(path, sim.strips, sim.comm, n, run_parameters(sim, kind), sim.box, kind, resume_step, sim.log,
                   disk)

    def _create(self, parameters: dict, box):
        self.file.check_space(HEADER_BYTES + sum(len(str(v)) for v in parameters.values()) if self.rank == 0 else 0)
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
        """Continue an existing file after a restart at `step`: drop what came after it.
        Every rank reads the same file, so all reach the same verdict on a bad one."""
        try:
            self._resume_read(step)
        except OutputError:
            raise
        except (OSError, KeyError, ValueError, RuntimeError) as e:
            text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise OutputError(f"the snapshot file {self.path} cannot be continued ({text}): it may be truncated or "
                              "corrupt; move it aside and restart with --new-snapshots to write a new one from the "
                              "checkpoint's step") from None
        self.file.sync()  # nobody opens it for writing while another rank still reads (file locks)
        self.file.check_space(HEADER_BYTES if self.rank == 0 else 0)
        with self.file.open("a") as h:
            for name in SNAPSHOT_FIELDS:
                for item in ("value", "step", "time"):
                    h.truncate(f"{GRAINS}/{name}/{item}", self._keep_snap)
            for group, names in self._series.items():
                for name in names:
                    for item in ("value", "step", "time"):
                        h.truncate(f"{group}/{name}/{item}", self._keep[group])
            h.attrs("parameters", {"restarted_at_steps": np.append(self._restarts, step),
                                   "ranks_after_restart": self.strips.size})
        self.file.sync()
        if self.rank == 0:  # the contact frames after the restart's step
            with h5py.File(self.path, "a") as f:
                for group in _contact_groups(f):
                    g = f[group]
                    keep = int(np.sum(g["frame_step"][:] <= step))
                    rows = int(g["frame_start"][keep - 1] + g["frame_count"][keep - 1]) if keep else 0
                    for name, d in g.items():
                        if isinstance(d, h5py.Dataset):
                            d.resize(keep if name.startswith("frame_") else rows, axis=0)
        self.file.sync()

    def _resume_read(self, step: int):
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
            keep = {}  # windowed series: frames to keep
            for group in (PROFILES, STRESS):
                keep[group] = 0
                if f"{group}/complete/value" in f:
                    p_step = f[f"{group}/complete/step"][:]
                    complete = f[f"{group}/complete/value"][:]
                    # a window cut short by the stop is continued by the restarted run
                    keep[group] = int(np.sum((p_step < step) | ((p_step == step) & (complete == 1))))
            if WALL_STRESS in f:  # per-sample series: the samples up to the checkpoint's step
                first = next(iter(f[WALL_STRESS].keys()))
                keep[WALL_STRESS] = int(np.sum(f[f"{WALL_STRESS}/{first}/step"][:] <= step))
            if keep_snap and GRAINS + "/position/value" in f:
                f[GRAINS + "/position/value"][keep_snap - 1]  # the frame it continues after must read
            self._series = {group: list(f[group].keys()) for group in keep if group in f}
            self._restarts = np.asarray(par.get("restarted_at_steps", np.zeros(0, np.int64)), np.int64)
        self._keep_snap, self._keep = keep_snap, keep
        self.frames = [(int(s), float(t)) for s, t in zip(snap[:keep_snap], times[:keep_snap])]

    # ---- snapshots
    def snapshot(self, step: int, t: float, fields: dict):
        """Append one frame of every grain (fields: this rank's arrays by Grains name)."""
        t0 = time.perf_counter()
        self.flush()
        rows, offset = id_blocks(self.strips, table_of(fields, SNAPSHOT_FIELDS), self.n_grains)
        cols = columns_of(rows, SNAPSHOT_FIELDS)
        first = not self.frames
        xmf = None
        if self.rank == 0:
            from .xdmf import xdmf_text
            xmf = xdmf_text(self.path.name, self.frames + [(int(step), float(t))], self.n_grains)
        self.file.check_space(rows.nbytes + (len(xmf) + HEADER_BYTES if self.rank == 0 else 0))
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
            write_xdmf(self.path, self.frames, self.n_grains, text=xmf)
        self.seconds += time.perf_counter() - t0

    # ---- contacts of a snapshot (output.contacts)
    def contacts(self, step: int, t: float, tables: dict | None, units: dict | None = None,
                 attrs: dict | None = None):
        """Collective: one frame of contact tables, {group: {field: array}} on rank 0 (None
        elsewhere), the rows of a group the same count for every field. Each group holds
        its fields' rows of all frames one after the other, and per frame frame_step,
        frame_time, frame_start (its first row) and frame_count; rank 0 writes with serial
        h5py once the collective opens have closed."""
        self.flush()
        if self.rank == 0 and tables is not None:
            with h5py.File(self.path, "a") as f:
                for group, fields in tables.items():
                    g = f.require_group(group)
                    n = len(next(iter(fields.values())))
                    start = int(g["frame_start"][-1] + g["frame_count"][-1]) if "frame_start" in g and \
                        len(g["frame_start"]) else 0
                    for name, value in (("frame_step", step), ("frame_time", t), ("frame_start", start),
                                        ("frame_count", n)):
                        _append(g, name, np.asarray([value], np.float64 if name == "frame_time" else np.int64))
                    for name, value in fields.items():
                        _append(g, name, np.asarray(value))
                        if units and units.get(name) and "unit" not in g[name].attrs:
                            g[name].attrs["unit"] = units[name]
                    g["frame_time"].attrs["unit"] = "s"
                    for key, value in (attrs or {}).get(group, {}).items():
                        g.attrs[key] = value
        self.file.sync()

    # ---- time series of small arrays that rank 0 holds (profiles, stress, wall stress)
    def series(self, group: str, step: int, t: float, values: dict, shapes: dict,
               static: dict | None = None, attrs: dict | None = None, units: dict | None = None,
               dtypes: dict | None = None):
        """Collective: one frame of group/<name>/{step,time,value} for each name of `shapes`;
        `values` holds the arrays on rank 0 (None elsewhere). step/time are shared links;
        `static`, `attrs` and `units` are written with the group's first frame.

        Frames are queued and reach the file in batches (`flush`): one collective open of the
        file costs tens of ms, and a wall-stress series has a frame every sample. Every rank
        queues the same frames, so all flush together: at SERIES_BATCH frames, before any
        other write to the file (snapshot, contacts, observable) and before a checkpoint
        (recorders/checkpoints.py), and when the recorders finish a run."""
        queued = self._queued[-1] if self._queued else None
        if queued is not None and queued[0] == group and queued[4] != shapes:
            self.flush()  # a frame of another shape: the batch of a group is one array per name
        self._queued.append((group, int(step), float(t), values, dict(shapes), static, attrs, units, dtypes))
        if len(self._queued) >= SERIES_BATCH:
            self.flush()

    def flush(self):
        """Collective: write the queued series frames (one open of the file for all)."""
        if not self._queued:
            return
        queued = self._queued
        size = sum(np.asarray(v).nbytes for q in queued if q[3] is not None for v in q[3].values())
        size += sum(np.asarray(v).nbytes for q in queued for v in (q[5] or {}).values())
        self.file.check_space(size + (HEADER_BYTES if self.rank == 0 else 0))
        groups = {}  # the frames of each group, in the order queued
        for q in queued:
            groups.setdefault(q[0], []).append(q)
        with self.file.open("a") as h:
            for group, frames in groups.items():
                _write_frames(h, group, frames)
        self._queued = []
    # ---- rank-0 results at the end (impact diagnostics)
    def observable(self, name: str, data: dict | None, attrs: dict | None = None, units: dict | None = None):
        """Collective: rank 0 writes `data` (others pass None) with serial h5py, after all
        collective opens have closed; every rank returns once the file is whole again.
        `units`: a `unit` attribute for the datasets it names."""
        self.flush()
        size = sum(np.asarray(v).nbytes for v in data.values()) if self.rank == 0 and data is not None else 0
        self.file.check_space(size + HEADER_BYTES if self.rank == 0 else 0)
        if self.rank == 0 and data is not None:
            with writing(self.path), h5py.File(self.path, "a") as f:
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


def _write_frames(h, group: str, frames: list):
    """The queued frames of one series group (Output.series), all of the same shapes."""
    _, _, _, values, shapes, static, attrs, units, dtypes = frames[0]
    names, k = list(shapes), len(frames)
    first = not h.exists(f"{group}/{names[0]}/step")
    h.append_global(f"{group}/{names[0]}/step", np.array([q[1] for q in frames]), (), np.int64, k)
    h.append_global(f"{group}/{names[0]}/time", np.array([q[2] for q in frames]), (), np.float64, k)
    for name in names:
        shape = shapes[name]
        dtype = (dtypes or {}).get(name, np.float64)
        rows = None if values is None else \
            np.stack([np.asarray(q[3][name], dtype).reshape(shape) for q in frames])
        h.append_global(f"{group}/{name}/value", rows, shape, dtype, k)
        if first and name != names[0]:
            h.link(f"{group}/{names[0]}/step", f"{group}/{name}/step")
            h.link(f"{group}/{names[0]}/time", f"{group}/{name}/time")
        if first and units and units.get(name):
            h.attrs(f"{group}/{name}/value", {"unit": units[name]})
    if first:
        for key, value in (static or {}).items():
            h.put_global(f"{group}/{key}", value, np.shape(value))
        h.attrs(group, attrs or {})


def _append(group, name: str, rows: np.ndarray):
    """Append rows along axis 0 to a resizable dataset of the group (created on first use)."""
    if name not in group:
        group.create_dataset(name, shape=(0,) + rows.shape[1:], maxshape=(None,) + rows.shape[1:],
                             dtype=rows.dtype, chunks=(4096,) + rows.shape[1:])
    d = group[name]
    d.resize(d.shape[0] + len(rows), axis=0)
    d[d.shape[0] - len(rows):] = rows


def _contact_groups(f) -> list:
    out = []
    if CONTACTS in f:
        f[CONTACTS].visititems(lambda name, obj: out.append(f"{CONTACTS}/{name}")
                               if isinstance(obj, h5py.Group) and "frame_step" in obj else None)
        if "frame_step" in f[CONTACTS]:
            out.append(CONTACTS)
    return out


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no login name in some containers
        return "unknown"
