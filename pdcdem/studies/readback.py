"""Read back what a `pdcdem run` wrote: impact traces and summary, surface forces, snapshots,
binned profiles and the scene it ran. Only the H5MD-like layout of `pdcdem.io.h5md` is assumed."""
from __future__ import annotations

import tomllib
from pathlib import Path

import h5py
import numpy as np

PROFILES = "observables/profiles"


def read_run(path: Path) -> dict:
    """Everything a study uses from one run file, as plain numpy arrays."""
    out = {"path": Path(path)}
    with h5py.File(path, "r") as f:
        par = f["parameters"].attrs
        out["scene"] = tomllib.loads(par["scene_toml"])
        out["dt"] = float(par["dt"])
        out["ranks"] = int(par["ranks"])
        obs = f["observables"] if "observables" in f else {}
        if "impact" in obs:
            g = obs["impact"]
            out["trace"] = {k: g[k][()] for k in g}
            out["summary"] = {k: float(v) for k, v in g.attrs.items()}
        if "surface_force" in obs:
            g = obs["surface_force"]
            out["surface"] = {k: g[k][()] for k in g}
        if PROFILES in f:
            g = f[PROFILES]
            prof = {"y_edges": g["y_edges"][()]}
            for name in g:
                if isinstance(g[name], h5py.Group) and "value" in g[name]:
                    prof[name] = g[name]["value"][()]
                    prof["time"] = g[name]["time"][()]
            out["profiles"] = prof
        grains = f["particles/grains"]
        snap = {name: grains[name]["value"][()] for name in grains
                if isinstance(grains[name], h5py.Group) and "value" in grains[name]}
        if "position" in grains:
            snap["time"] = grains["position/time"][()]
            snap["step"] = grains["position/step"][()]
        out["snapshots"] = snap
    return out


def snapshot_at(run: dict, t: float) -> dict:
    """The snapshot nearest to time t (fields of all grains, ordered by id), with its time."""
    snap = run["snapshots"]
    k = int(np.argmin(np.abs(snap["time"] - t)))
    return {field: v[k] for field, v in snap.items()}


def grain_mass(run: dict, radius: np.ndarray):
    """Mass and moment of inertia of grains of a run, computed as the run computed them."""
    from .. import initial
    from ..scene import from_dict
    return initial.grain_mass(from_dict(run["scene"], str(run["path"])), np.asarray(radius, float))
