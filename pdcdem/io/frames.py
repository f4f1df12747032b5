"""One frame of an earlier run's grains, from its snapshot file or its checkpoint, to start
a new run from (initial.kind = "file")."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .h5md import GRAINS

FIELDS = ("position", "velocity", "angle", "spin", "radius")
NAMES = {"position": "pos", "velocity": "vel", "angle": "angle", "spin": "spin", "radius": "radius"}


class FrameError(ValueError):
    """A file or frame that cannot start a run; the message names the key and the file."""


def read_frame(path, frame: int = -1) -> dict:
    """{pos, vel, angle, spin, radius (global-id order), step, time, source, scene_toml (of the
    run that wrote it)} of frame `frame`
    (python index, -1 the last) of a snapshot file, or of a checkpoint (its one state;
    `frame` is not used)."""
    path = Path(path)
    if not path.exists():
        raise FrameError(f"initial.file = '{path}' does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise FrameError(f"initial.file = '{path}' is not a readable HDF5 file") from None
    with f:
        is_checkpoint = f.attrs.get("format") == "pdcdem-checkpoint"
        if not is_checkpoint and f"{GRAINS}/position/value" not in f:
            raise FrameError(f"initial.file = '{path}' is neither a pdcdem snapshot file nor a checkpoint")
    if is_checkpoint:
        from .checkpoint import CheckpointError, read_checkpoint
        try:
            ck = read_checkpoint(path)
        except CheckpointError as e:
            raise FrameError(f"initial.file: {e}") from None
        g = ck.grains
        return {"pos": g["pos"], "vel": g["vel"], "angle": g["angle"], "spin": g["spin"], "radius": g["radius"],
                "step": ck.step, "time": ck.time, "source": f"{path} (checkpoint at step {ck.step})",
                "scene_toml": ck.scene_toml}
    with h5py.File(path, "r") as f:
        n_frames = f[f"{GRAINS}/position/value"].shape[0]
        if not -n_frames <= frame < n_frames:
            raise FrameError(f"initial.frame = {frame}: '{path}' has {n_frames} frames (0..{n_frames - 1}, or -1 "
                             "for the last)")
        out = {NAMES[name]: np.asarray(f[f"{GRAINS}/{name}/value"][frame], np.float64) for name in FIELDS}
        k = frame % n_frames
        out["step"] = int(f[f"{GRAINS}/position/step"][k])
        out["time"] = float(f[f"{GRAINS}/position/time"][k])
        out["source"] = f"{path} (frame {k}, step {out['step']})"
        out["scene_toml"] = str(f["parameters"].attrs.get("scene_toml", ""))
    return out
