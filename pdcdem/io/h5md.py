"""HDF5 output laid out after H5MD, opened, written and closed per output so a crash leaves
a readable file.

/h5md                         version, creator (pdcdem and its version)
/parameters                   the scene as TOML, dt, ranks: the file says how it was made
/particles/grains/box         dimension = 2, boundary, edges
/particles/grains/<field>/    step, time, value (time series of snapshots, ordered by id)
/observables/<name>/...       traces and summaries (impact diagnostics, profiles, energy)
"""
from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np

from .. import __version__

SNAPSHOT_FIELDS = ("id", "position", "velocity", "angle", "spin", "radius")
_SOURCE = {"id": "gid", "position": "pos", "velocity": "vel", "angle": "angle", "spin": "spin",
           "radius": "radius"}


class Output:
    """One file per run. Rank 0 writes what was gathered to it; other ranks only take part in
    the gathers, so every rank makes the same calls in the same order."""

    def __init__(self, path: Path, sim):
        self.path = Path(path)
        self.rank = sim.strips.rank
        if self.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(self.path, "w") as f:
                h5 = f.create_group("h5md")
                h5.attrs["version"] = np.array([1, 1])
                creator = h5.create_group("creator")
                creator.attrs["name"], creator.attrs["version"] = "pdcdem", __version__
                h5.create_group("author").attrs["name"] = "pdcdem user"
                par = f.create_group("parameters")
                par.attrs["scene_toml"] = sim.scene.to_toml()
                par.attrs["scene_source"] = sim.scene.source
                par.attrs["dt"] = sim.dt
                par.attrs["ranks"] = sim.strips.size
                box = f.create_group("particles/grains/box")
                box.attrs["dimension"] = 2
                b = sim.box
                box.attrs["boundary"] = np.array(
                    ["periodic" if b.periodic_x else "none",
                     "periodic" if b.y_boundary == "lees_edwards" else "none"], dtype="S8")
                if math.isfinite(b.length_x):
                    box.create_dataset("edges", data=[b.length_x, b.length_y])

    def snapshot(self, sim):
        """Append the current state of all grains (collective gather, rank 0 writes)."""
        rows = sim.global_rows(tuple(_SOURCE[f] for f in SNAPSHOT_FIELDS))
        if rows is None:
            return
        with h5py.File(self.path, "a") as f:
            for field in SNAPSHOT_FIELDS:
                value = rows[_SOURCE[field]]
                group = f.require_group(f"particles/grains/{field}")
                if "value" not in group:
                    group.create_dataset("value", data=value[None], maxshape=(None,) + value.shape,
                                         chunks=(1,) + value.shape)
                    group.create_dataset("step", data=[sim.step_count], maxshape=(None,))
                    group.create_dataset("time", data=[sim.t], maxshape=(None,))
                else:
                    k = group["step"].shape[0]
                    for name, v in (("value", value), ("step", sim.step_count), ("time", sim.t)):
                        group[name].resize(k + 1, axis=0)
                        group[name][k] = v

    def observable(self, name: str, data: dict, attrs: dict | None = None):
        """Write a group of arrays (rank 0 only; the caller has already gathered them)."""
        if self.rank != 0:
            return
        with h5py.File(self.path, "a") as f:
            if name in f.require_group("observables"):
                del f["observables"][name]
            group = f["observables"].create_group(name)
            for key, value in data.items():
                group.create_dataset(key, data=np.asarray(value))
            for key, value in (attrs or {}).items():
                group.attrs[key] = value


class Snapshots:
    """Recorder: a snapshot at the start, every `every` seconds of simulated time, and at
    the end. Decided from the step count alone, so all ranks agree."""

    def __init__(self, output: Output, every: float | None):
        self.output, self.every = output, every
        self.last_step = None

    def _write(self, sim):
        self.output.snapshot(sim)
        self.last_step = sim.step_count

    def start(self, sim):
        self._write(sim)

    def after_step(self, sim):
        if self.every and sim.step_count >= self._due(sim):
            self._write(sim)

    def _due(self, sim) -> int:
        """First step at or after the next multiple of `every` past the last snapshot."""
        k = math.floor(self.last_step * sim.dt / self.every + 1e-9) + 1
        return max(self.last_step + 1, math.ceil(k * self.every / sim.dt - 1e-9))

    def finish(self, sim):
        if self.last_step != sim.step_count:
            self._write(sim)
