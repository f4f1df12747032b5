"""The lock of a run's output: OUT/NAME.lock, held (flock) by rank 0 for the whole run.

Two runs writing one snapshot file would interleave their frames, so a second run into the
same output (a fresh run or a restart) is refused while the first holds the lock, with the
first run's pid, host, start time and command in the message. The kernel drops a flock when
its holder ends, however it ends (SIGKILL too), so a stale lock file never blocks a new run;
the file itself stays (deleting it would race with a run that has just opened it).
"""
from __future__ import annotations

import errno
import os
import socket
import sys
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no lock (said once)
    fcntl = None


class LockError(ValueError):
    """The output is in use by another run, or its folder cannot be written."""


def _command() -> str:
    argv = list(sys.argv)
    if argv and argv[0].endswith("__main__.py"):
        argv[0] = "python -m pdcdem"
    return " ".join(argv)


def lock_path(h5_path: Path) -> Path:
    h5_path = Path(h5_path)
    return h5_path.with_name(h5_path.stem + ".lock")


class OutputLock:
    """Take with `acquire()` (raises LockError naming the holder), drop with `release()`."""

    def __init__(self, h5_path: Path):
        self.path = lock_path(h5_path)
        self.fd = None
        self.note = None  # a warning to print when the file system cannot lock

    def acquire(self):
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise LockError(f"cannot write in the output folder {self.path.parent} "
                            f"({e.strerror or e}): choose another -o, or make it writable") from None
        if fcntl is None:
            self.fd, self.note = fd, f"note: cannot lock {self.path} on this system: make sure no other run writes there"
            return self
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                holder = _read(fd)
                os.close(fd)
                raise LockError(f"the output {self.path.with_suffix('.h5')} is in use by another run "
                                f"({holder or 'holder unknown'}; lock {self.path}): wait for it to end, "
                                "or choose another -o") from None
            # a file system without flock (some cluster file systems): run, but say so
            self.note = (f"note: the file system of {self.path.parent} cannot lock files ({e.strerror}): "
                         "make sure no other run writes into it")
        os.ftruncate(fd, 0)
        os.write(fd, (f"pid {os.getpid()} on {socket.gethostname()}, started "
                      f"{time.strftime('%Y-%m-%d %H:%M:%S')}: {_command()}\n").encode())
        self.fd = fd
        return self

    def release(self):
        if self.fd is not None:
            os.close(self.fd)  # drops the flock
            self.fd = None


def _read(fd) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return os.read(fd, 4096).decode(errors="replace").strip()
    except OSError:
        return ""


def claim_output(h5_path: Path, fresh: bool, overwrite: bool = False, new_snapshots: bool = False) -> OutputLock:
    """Rank 0, before anything is written: make the folder, take its lock, and refuse what
    would lose earlier results. A fresh run refuses a folder that holds an earlier run's
    files unless `overwrite`; a restart refuses a missing snapshot file (its earlier frames
    would be gone) unless `new_snapshots`. Raises LockError naming the file and the fix."""
    from .checkpoint import checkpoint_path
    h5_path = Path(h5_path)
    folder = h5_path.parent
    if folder.exists() and not folder.is_dir():
        raise LockError(f"the output folder {folder} is a file, not a folder: give -o a folder (new or existing)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise LockError(f"cannot make the output folder {folder} ({e.strerror or e}): choose another -o") from None
    lock = OutputLock(h5_path).acquire()
    try:
        if fresh and not overwrite:
            earlier = [p.name for p in (h5_path, checkpoint_path(h5_path), h5_path.with_suffix(".xmf"),
                                        h5_path.with_name(h5_path.name + ".parts")) if p.exists()]
            if earlier:
                raise LockError(f"{folder} holds the results of an earlier run ({', '.join(earlier)}): pass "
                                f"--overwrite to replace them, --restart {checkpoint_path(h5_path)} to continue "
                                "that run, or choose another -o")
        if not fresh and not h5_path.exists() and not new_snapshots:
            raise LockError(f"the snapshot file {h5_path} of this checkpoint is missing, so its earlier frames are "
                            "gone: put it back, or pass --new-snapshots to start a new snapshot file at the "
                            "checkpoint's step")
    except LockError:
        lock.release()
        raise
    return lock
