"""Collective HDF5 writing of per-grain tables, by every rank, in one logical layout.

Rows first go to the rank that owns their id block (ids [N r/P, N (r+1)/P) on rank r) and
are sorted by id there, so each rank holds one contiguous slice of the id-ordered table: the
file is the same whatever the number of ranks, and a rank starts its slice at the exclusive
scan of the slice lengths.

Two ways to put the slices in a file (`writer_kind`):
- "mpio": every rank opens the file with h5py's mpio driver. Whatever changes the file's
  structure (create, resize, attributes, links) is called by all ranks with the same
  arguments; each rank writes its slice in one collective low-level write, and a rank with
  nothing to write still takes part with an empty selection (the high-level write would
  hang it; Dedalus `H5ParallelFileHandler` does the same).
- "virtual", where h5py has no MPI (wheel installs): each rank writes its slice to its own
  part file with serial h5py, and rank 0 writes the main file, whose per-grain datasets are
  virtual datasets over the parts (relative paths; an unlimited frame axis, so they grow as
  the parts grow; Dedalus `H5VirtualFileHandler`). Plain h5py reads the main file like an
  mpio one, as long as the part folder stays next to it.

Every method of `Handle` is called by all ranks in the same order with the same shapes;
data that only rank 0 holds (profiles, step, time) is passed as None elsewhere.

A full disk must not hang the ranks: once one rank's HDF5 call fails inside a collective
operation the others may wait in it for ever, and no reduction after it is ever reached. So
every output first asks `H5Set.check_space` (collective): rank 0 compares the folder's free
space with the output's size plus a margin and all ranks refuse it together (`NoSpace`)
before anything is written. A write that fails all the same (a quota, another program
filling the disk) raises `WriteFailed` on its rank alone; the command line then prints it and
ends every rank (MPI_Abort), as it does for any failure of one rank. With the mpio driver the
failing call may not return at all (HDF5 1.10 leaves the ranks waiting on each other in its
metadata flush): for that, `Disk.stall` arms a watchdog around each open file (`watchdog`: a
timer thread, and faulthandler's C thread as a backstop), which names the file and ends the
process when an output takes longer; the launcher then ends the other ranks.
"""
from __future__ import annotations

import contextlib
import errno
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

KINDS = ("mpio", "virtual")
ENV = "PDCDEM_HDF5_WRITER"  # auto | mpio | virtual


# free space an output leaves untouched besides its own bytes: HDF5's bookkeeping (object
# headers, chunk indexes, the metadata flushed at close) and the file system's blocks
SPACE_MARGIN = 256 * 1024
# the slowest write rate (bytes/s) the stall watchdog allows an output beyond Disk.stall
STALL_RATE = 1e6
# chunk size of a checksummed table (the checksum is per chunk)
CHECKSUM_CHUNK_BYTES = 1 << 20
SPACE_FRACTION = 0.1


class NoSpace(ValueError):
    """Refused on every rank before writing: the folder has too little free space."""


class WriteFailed(RuntimeError):
    """A write failed on this rank (the others may be waiting in a collective call)."""


def free_bytes(folder: Path) -> int:
    """Space a new file may take in `folder` (what `df` calls available), or in the nearest
    existing folder above it (where it will be made)."""
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return shutil.disk_usage(folder).free


@dataclass(frozen=True)
class Disk:
    """How outputs treat the disk. free: folder -> bytes a new file may take there, asked
    before each output (a test gives one that overstates it, so that the writes themselves
    reach a full disk); stall: seconds an open output may take before the watchdog ends the
    process (None: no watchdog)."""
    free: Callable[[Path], float] = free_bytes
    stall: float | None = None


DISK = Disk()


@contextlib.contextmanager
def watchdog(seconds: float | None, path: Path):
    """End the process if the block takes longer than `seconds`: a rank stuck in a collective
    HDF5 call never returns to Python. A timer thread says so and ends it (exit 2) where the
    stuck call lets go of the interpreter; faulthandler's C thread, which needs nothing of
    it, ends it a little later in any case (exit 1, every thread's traceback on stderr)."""
    if seconds is None:
        yield
        return
    import faulthandler
    import sys
    import threading

    def stalled():
        try:
            full = free_bytes(path.parent) < SPACE_MARGIN
        except OSError:
            full = False
        what = f"no space left on device writing {path}" if full else f"writing {path} has failed"
        sys.__stderr__.write(f"pdcdem: error: {what}: the output has stalled for {seconds:g} s (a write failed "
                             "inside a collective HDF5 call, and the ranks wait on each other there): ending the run "
                             "on every rank; the last complete checkpoint is kept\n")  # (one write: lines stay whole)
        sys.__stderr__.flush()
        os._exit(2)

    timer = threading.Timer(seconds, stalled)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(seconds + 30.0, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        timer.cancel()


def describe_failure(path: Path, e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    if getattr(e, "errno", None) == errno.ENOSPC or "No space left on device" in str(e):
        return f"no space left on device writing {path} ({text})"
    return f"could not write {path} ({text})"


@contextlib.contextmanager
def writing(path: Path):
    """Turn a failed write of `path` (h5py: OSError or RuntimeError) into WriteFailed naming it."""
    try:
        yield
    except (OSError, RuntimeError) as e:
        if isinstance(e, WriteFailed):
            raise
        raise WriteFailed(describe_failure(path, e)) from e


def has_mpio() -> bool:
    return bool(h5py.get_config().mpi)


def writer_kind(requested: str | None = None) -> str:
    """The writer to use: `requested`, else $PDCDEM_HDF5_WRITER, else mpio where h5py has MPI."""
    kind = requested or os.environ.get(ENV, "auto") or "auto"
    if kind == "auto":
        return "mpio" if has_mpio() else "virtual"
    if kind not in KINDS:
        raise ValueError(f"{ENV} = {kind!r}: expected auto, mpio or virtual")
    if kind == "mpio" and not has_mpio():
        raise ValueError(f"{ENV} = mpio, but this h5py has no MPI support (h5py.get_config().mpi is "
                         "False); use ./run setup for parallel HDF5, or the virtual writer")
    return kind


def id_blocks(strips, table: np.ndarray, n_total: int) -> tuple[np.ndarray, int]:
    """Send each row (column 0 = global id) to the rank owning its id block, sort by id.
    Returns (this rank's rows, their offset in the id-ordered table)."""
    size = strips.size
    gid = table[:, 0].astype(np.int64) if len(table) else np.zeros(0, np.int64)
    bounds = (np.arange(size + 1, dtype=np.int64) * n_total) // size
    dest = np.clip(np.searchsorted(bounds, gid, side="right") - 1, 0, size - 1)
    rows = strips.exchange_rows(table, dest)
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    offset, total = strips.exscan(len(rows))
    if total != n_total:
        raise RuntimeError(f"{total} grain rows to write, expected {n_total}")
    return rows, offset


class H5Set:
    """One HDF5 file written by all ranks, opened and closed per output so that a crash
    leaves the file as it was after the last output."""

    def __init__(self, path: Path, strips, kind: str, comm, parts: Path | None = None, disk: Disk = DISK,
                 checksum: bool = False):
        """disk: free space and watchdog (`Disk`); checksum: tables (put_rows, put_global)
        carry HDF5's Fletcher-32 checksum, so a changed byte fails the read instead of being read."""
        self.path, self.strips, self.kind, self.comm = Path(path), strips, kind, comm
        self.disk, self.checksum = disk, checksum
        self.rank = strips.rank
        # virtual: part files in a folder next to the main file, named relative to it
        self.parts = Path(parts) if parts else self.path.with_name(self.path.name + ".parts")
        self.part = self.parts / f"p{self.rank}.h5"

    def source_name(self, rank: int) -> str:
        return os.path.relpath(self.parts / f"p{rank}.h5", self.path.parent)

    def clear(self):
        """Start afresh: remove the main file's old part folder (rank 0, then all wait)."""
        if self.rank == 0:
            with writing(self.parts):
                self.path.parent.mkdir(parents=True, exist_ok=True)
                if self.parts.exists():
                    shutil.rmtree(self.parts)
                if self.kind == "virtual":
                    self.parts.mkdir(parents=True)
        self.sync()

    def sync(self):
        self.strips.max([0.0])

    def check_space(self, nbytes: float, what: Path | None = None):
        """Collective, before an output of about `nbytes` (this rank's share): NoSpace on
        every rank if the folder has less free space than all shares plus the margin."""
        free = float(self.disk.free(self.path.parent)) if self.rank == 0 else 0.0
        free, need = self.strips.sum([free, float(nbytes)])  # (only rank 0 adds the free space)
        margin = SPACE_MARGIN + SPACE_FRACTION * need
        self._need = need  # for the watchdog of the next open
        if free < need + margin:
            raise NoSpace(f"no space left on device writing {what or self.path}: {free / 1e6:.3g} MB free in "
                          f"{self.path.parent}, the output needs about {(need + margin) / 1e6:.3g} MB; nothing of "
                          "it was written, the files before it are intact")

    def _stall(self) -> float | None:
        """The watchdog's time for the next open: Disk.stall, plus 1 s per MB it writes (a slow
        disk is not a stalled one)."""
        if self.disk.stall is None:
            return None
        return self.disk.stall + getattr(self, "_need", 0.0) / STALL_RATE

    @contextlib.contextmanager
    def open(self, mode: str = "a"):
        if self.kind == "mpio":
            with watchdog(self._stall(), self.path), writing(self.path):
                f = h5py.File(self.path, mode, driver="mpio", comm=self.comm)
                try:
                    yield Handle(self, f, None)
                finally:
                    f.close()
            return
        with watchdog(self._stall(), self.path), writing(self.path):
            main = h5py.File(self.path, mode) if self.rank == 0 else None
            part = None
            try:
                part = h5py.File(self.part, mode)
                yield Handle(self, main, part)
            finally:
                for f in (part, main):
                    if f is not None:
                        f.close()
        self.sync()  # the set is complete on every rank when open() returns


class Handle:
    """What one output does to an open `H5Set`. Every method: all ranks, same order."""

    def __init__(self, hset: H5Set, main, part):
        self.set, self.main, self.part = hset, main, part
        self.mpio = hset.kind == "mpio"
        self.rank0 = hset.rank == 0
        self.block = None
        if self.mpio:
            self.xfer = h5py.h5p.create(h5py.h5p.DATASET_XFER)
            self.xfer.set_dxpl_mpio(h5py.h5fd.MPIO_COLLECTIVE)

    # ---- structure (mpio: every rank; virtual: rank 0 on the main file)
    def _structure(self):
        """The file whose structure this rank changes, or None."""
        return self.main

    def attrs(self, path: str, values: dict):
        f = self._structure()
        if f is not None:
            obj = f[path] if path in f else f.require_group(path)  # a group or a dataset
            for key, value in values.items():
                obj.attrs[key] = value

    def link(self, src: str, dst: str):
        """Hard link (H5MD: elements sampled together share step and time)."""
        f = self._structure()
        if f is not None and dst not in f:
            f[dst] = f[src]

    def exists(self, path: str) -> bool:
        """Same answer on every rank (mpio) or on rank 0 (virtual): only for rank-0 decisions."""
        f = self._structure()
        return f is not None and path in f

    # ---- small arrays that rank 0 holds (others pass None)
    def put_global(self, path: str, value, shape, dtype=np.float64):
        """A small array (at least 1-D; scalars go in attributes)."""
        if len(shape) == 0:
            raise ValueError("put_global needs a shape of at least one axis")
        f = self._structure()
        if f is None:
            return
        if path in f:
            del f[path]
        d = f.create_dataset(path, shape=tuple(shape), dtype=dtype, **self._filters(shape))
        self._write(d, (0,) * len(shape), None if value is None else np.asarray(value, dtype).reshape(shape))

    def append_global(self, path: str, value, shape=(), dtype=np.float64, frames: int = 1) -> int:
        """`frames` more frames of a (frames, *shape) dataset (value: their (frames, *shape)
        array on rank 0, or one frame's); returns the index of the first."""
        f = self._structure()
        if f is None:
            return -1
        if path not in f:
            f.create_dataset(path, shape=(0,) + tuple(shape), maxshape=(None,) + tuple(shape), dtype=dtype,
                             chunks=(max(1, 512 // max(1, int(np.prod(shape)))),) + tuple(shape))
        d = f[path]
        k = d.shape[0]
        d.resize(k + frames, axis=0)
        self._write(d, (k,) + (0,) * len(shape),
                    None if value is None else np.asarray(value, dtype).reshape((frames,) + tuple(shape)))
        return k

    def _write(self, dset, start, value):
        """mpio: collective write of `value` at `start` from rank 0 (others: empty selection);
        virtual: a plain write (only rank 0 gets here)."""
        if not self.mpio:
            if value is not None:
                dset[tuple(slice(s, s + n) for s, n in zip(start, value.shape))] = value
            return
        _collective_write(dset, start, value if (self.rank0 and value is not None) else None, self.xfer)

    def _filters(self, shape) -> dict:
        """Dataset options of a table of `shape`: the checksum (which needs chunks) if asked."""
        if not self.set.checksum or 0 in tuple(shape):
            return {}
        rows = max(1, min(int(shape[0]), CHECKSUM_CHUNK_BYTES // (8 * max(1, int(np.prod(shape[1:]))))))
        return {"fletcher32": True, "chunks": (rows,) + tuple(shape[1:])}

    # ---- per-grain tables (every rank writes its id block)
    def set_block(self, offset: int, n: int, n_total: int):
        """This rank's slice [offset, offset + n) of every per-grain table in this output."""
        self.block = (int(offset), int(n), int(n_total))
        if not self.mpio:  # rank 0 maps every part into the virtual datasets
            rows = self.set.strips.gather_rows(np.array([[offset, n]], float))
            self.layout = None if rows is None else rows.astype(np.int64)

    def append_rows(self, path: str, rows: np.ndarray, dtype=np.float64):
        """One more frame of a (frames, n_total, *w) dataset; this rank's rows at its offset."""
        offset, n, n_total = self.block
        rows = np.asarray(rows, dtype)
        shape = rows.shape[1:]
        if self.mpio:
            f = self.main
            if path not in f:
                # every element is written, so no fill pass (parallel HDF5 allocates early)
                f.create_dataset(path, shape=(0, n_total) + shape, maxshape=(None, n_total) + shape,
                                 chunks=(1, max(1, n_total)) + shape, dtype=dtype, fill_time="never")
            d = f[path]
            k = d.shape[0]
            d.resize(k + 1, axis=0)
            _collective_write(d, (k, offset) + (0,) * len(shape), rows[None] if n else None, self.xfer)
            return
        p = self.part
        if n:  # a rank without rows has no part dataset: the virtual one maps only the others
            if path not in p:
                p.create_dataset(path, shape=(0, n) + shape, maxshape=(None, n) + shape,
                                 chunks=(1, n) + shape, dtype=dtype)
            d = p[path]
            d.resize(d.shape[0] + 1, axis=0)
            d[-1] = rows
        if self.rank0 and path not in self.main:  # the first frame: map the parts, frame axis unlimited
            self._virtual(path, (1, n_total) + shape, (None, n_total) + shape, dtype, unlimited=True)

    def put_rows(self, path: str, rows: np.ndarray, dtype=np.float64):
        """A (n_total, *w) table; this rank's rows at its offset."""
        offset, n, n_total = self.block
        rows = np.asarray(rows, dtype)
        shape = rows.shape[1:]
        if self.mpio:
            d = self.main.create_dataset(path, shape=(n_total,) + shape, dtype=dtype, fill_time="never",
                                         **self._filters((n_total,) + shape))
            if n_total:  # (an empty dataset has no storage to write to; every rank knows n_total)
                _collective_write(d, (offset,) + (0,) * len(shape), rows if n else None, self.xfer)
            return
        if n_total == 0:  # nothing to map: a plain empty dataset
            if self.rank0:
                self.main.create_dataset(path, shape=(0,) + shape, dtype=dtype)
            return
        if n:
            self.part.create_dataset(path, data=rows.reshape((n,) + shape), dtype=dtype,
                                     **self._filters((n,) + shape))
        if self.rank0:
            self._virtual(path, (n_total,) + shape, None, dtype, unlimited=False)

    def _virtual(self, path, shape, maxshape, dtype, unlimited):
        layout = h5py.VirtualLayout(shape=shape, dtype=dtype, maxshape=maxshape)
        U = h5py.h5s.UNLIMITED
        for rank, (offset, n) in enumerate(self.layout):
            if n == 0:
                continue
            if unlimited:
                src = h5py.VirtualSource(self.set.source_name(rank), path, shape=(shape[0], n) + shape[2:],
                                         maxshape=(None, n) + shape[2:])
                layout[0:U, offset:offset + n] = src[0:U]
            else:
                src = h5py.VirtualSource(self.set.source_name(rank), path, shape=(n,) + shape[1:])
                layout[offset:offset + n] = src
        self.main.create_virtual_dataset(path, layout, fillvalue=_fill(dtype))

    def truncate(self, path: str, frames: int):
        """Drop frames >= `frames` of a time series (restart). Virtual datasets follow their parts."""
        for f in (self.main, self.part):
            if f is not None and path in f and not f[path].is_virtual and f[path].shape[0] > frames:
                f[path].resize(frames, axis=0)


def _fill(dtype):
    return np.nan if np.dtype(dtype).kind == "f" else -1


def _collective_write(dset, start, value, xfer):
    """Write `value` at `start` (or nothing, with an empty selection) as one collective call."""
    fspace = dset.id.get_space()
    if value is None or value.size == 0:
        fspace.select_none()
        mspace = h5py.h5s.create_simple((1,))
        mspace.select_none()
        value = np.zeros(1, dset.dtype)
    else:
        value = np.ascontiguousarray(value, dset.dtype)
        fspace.select_hyperslab(tuple(start), value.shape)
        mspace = h5py.h5s.create_simple(value.shape)
    dset.id.write(mspace, fspace, value, dxpl=xfer)
