"""Recorders: what a run writes or keeps, each with a trigger (recorders/base.py).

    EnergyLedger    the energy books (every Simulation has one, `sim.ledger`)
    Snapshots       every grain, every output.snapshot_every seconds (H5MD file)
    Checkpoints     the full state at every periodic snapshot and at the end
    Profiles        binned profiles across y, time-averaged over windows
    ImpactRecorder  the two grains of an impact, every step

Triggers: Periodic (every N steps), EveryTime (every t seconds of simulated time),
FromStep, AtStart, AtEnd, combined with |.
"""
from .base import NEVER, AtEnd, AtStart, EveryTime, FromStep, Periodic, Recorder, Trigger
from .checkpoints import Checkpoints
from .energy import EnergyLedger
from .impact import ImpactRecorder
from .profiles import Profiles
from .snapshots import Snapshots

__all__ = ["NEVER", "AtEnd", "AtStart", "EveryTime", "FromStep", "Periodic", "Recorder", "Trigger", "Checkpoints",
           "EnergyLedger", "ImpactRecorder", "Profiles", "Snapshots"]
