"""Shared by the output tests: in-process runs through the CLI's own assembly (prepare_run),
a recorder that asks for a stop on one rank, and a dataset-by-dataset file comparison."""
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np

from pdcdem.__main__ import finish_run, prepare_run
from pdcdem.io import collective
from pdcdem.recorders import Periodic, Recorder

WRITERS = ["virtual"] + (["mpio"] if collective.has_mpio() else [])

# a short shear cell, stirred so that many tangential springs are alive: ~130 steps, 4 snapshots,
# 3 profile windows (10 samples each)
SHEAR = ["time.t_end=0.03", "initial.fluctuation=0.2", "output.snapshot_every=0.01", "output.profile_every=0.001",
         "output.profile_window=0.01", "output.progress=false"]


class StopAt(Recorder):
    """Asks for a stop on one rank only after `step`, as a SIGTERM delivered to one rank would."""

    def __init__(self, step, rank):
        super().__init__(Periodic(step))
        self.step, self.rank = step, rank

    def record(self, sim):
        if sim.step_count == self.step and sim.strips.rank == self.rank:
            sim.request_stop()


def run(comm, scene, overrides, out=None, restart=None, writer=None, stop=None, monkeypatch=None):
    """One run as `python -m pdcdem run` makes it; returns the prepared run after finishing."""
    if writer and monkeypatch is not None:
        monkeypatch.setenv(collective.ENV, writer)
    args = SimpleNamespace(scene=scene, overrides=list(overrides), out=None if out is None else Path(out),
                           restart=restart)
    r = prepare_run(args, comm)
    if stop is not None:
        r.sim.add_recorder(StopAt(*stop))
    r.sim.run()
    finish_run(r)
    return r


def datasets(path) -> dict:
    """Every dataset of a file (virtual ones resolved) under each of its names (hard links too)."""
    out = {}

    def walk(group, prefix):
        for name, obj in group.items():
            if isinstance(obj, h5py.Dataset):
                out[prefix + name] = obj[()]
            else:
                walk(obj, prefix + name + "/")

    with h5py.File(path, "r") as f:
        walk(f, "")
    return out


def assert_same_datasets(a, b, skip=()):
    da, db = datasets(a), datasets(b)
    assert sorted(da) == sorted(db), set(da) ^ set(db)
    for name in da:
        if any(name.startswith(s) for s in skip):
            continue
        x, y = da[name], db[name]
        assert x.dtype == y.dtype and x.shape == y.shape, (name, x.dtype, y.dtype, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
