"""Recorders: what a run writes or keeps, each with a trigger (recorders/base.py).

    EnergyLedger    the energy books (every Simulation has one, `sim.ledger`)
    Snapshots       every grain, every output.snapshot_every seconds (H5MD file)
    Checkpoints     the full state at every periodic snapshot and at the end
    Profiles        binned profiles across y, time-averaged over windows
    Stress          binned stress tensor and contact network, wall stresses
    ImpactRecorder  the two grains of an impact, every step

Triggers: Periodic (every N steps), EveryTime (every t seconds of simulated time),
FromStep, AtStart, AtEnd, combined with |.
"""
from .base import NEVER, AtEnd, AtStart, EveryTime, FromStep, Periodic, Recorder, Trigger, Windowed

# imported on first use: a run imports only the recorders its scene asks for (and h5py only
# with a file to write)
_RECORDERS = {"Checkpoints": "checkpoints", "EnergyLedger": "energy", "ImpactRecorder": "impact",
              "Profiles": "profiles", "Snapshots": "snapshots", "Stress": "stress"}
__all__ = ["NEVER", "AtEnd", "AtStart", "EveryTime", "FromStep", "Periodic", "Recorder", "Trigger", "Windowed", *_RECORDERS]


def __getattr__(name):
    if name in _RECORDERS:
        import importlib
        value = getattr(importlib.import_module(f".{_RECORDERS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pdcdem.recorders' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
