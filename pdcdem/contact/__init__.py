"""The contact law, composed of sub-models (after LAMMPS GRANULAR's `granular_model`).

One contact (a DEM grain pair, a DCDEM point pair, a grain or point against a wall) has an
overlap dx >= 0 along its normal, an approach speed v_n and a tangential slip speed v_t.
The law turns them into a normal force F_n and a tangential force F_t through one sub-model
per slot, each a module that declares its parameters (PARAMS) and the floats of history it
keeps per contact (HISTORY):

    normal      normal.py      elastic normal force and its stored energy
    damping     damping.py     normal dashpot (restitution) and the tangential dashpot ratio
    tangential  tangential.py  stick spring with a Coulomb cap

The geometry kernels (physics/dem.py, dcdem.py, walls.py) call only the composed functions
of `law.py` with the `Law` bundle, never a sub-model directly, so a new sub-model (Hertz
normal, rolling resistance, cohesion) is a new module plus its lines in `law.py`, and the
DEM and DCDEM geometry do not change. docs/developing.md shows how.
"""
from .law import HISTORY_SIZE, Law, damping_beta, law_from_scene, make_law

__all__ = ["HISTORY_SIZE", "Law", "damping_beta", "law_from_scene", "make_law"]
