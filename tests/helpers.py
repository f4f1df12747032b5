"""Small builders shared by the tests: scenes with overrides, and runs with impact diagnostics."""
import math

from mpi4py import MPI

from pdcdem import scene as scn
from pdcdem.recorders import ImpactRecorder
from pdcdem.simulation import Simulation, contact_time


def used_slots(h_n, slots):
    """A spring-history field with the slots beyond each grain's count zeroed: those are not
    state (physics/history.py), so runs are compared on the slots in use."""
    import numpy as np
    out = np.array(slots, copy=True)
    out[np.arange(out.shape[1])[None, :] >= np.asarray(h_n)[:, None]] = 0
    return out


def load(name, **keys):
    """Built-in scene with overrides given as section__key=value."""
    return scn.load(name).with_values(**keys)


def run_impact(name="normal_impact", comm=MPI.COMM_SELF, tail=0.3, **keys):
    """Run an impact scene to the end of contact (t_end from the analytic t_c) and return
    (simulation, recorder); the recorder's summary has restitution, duration, peaks."""
    s = load(name, **keys)
    r1, r2 = s["initial.radii"]
    m1, m2 = (s["grains.density"] * math.pi * r * r * s["grains.thickness"] for r in (r1, r2))
    t_c = contact_time(s["contact.k_n"], s["contact.e_n"], m1 * m2 / (m1 + m2))
    t_end = s["initial.gap"] / s["initial.normal_speed"] + (1.0 + tail) * t_c
    sim = Simulation(s.with_values(time__t_end=t_end, output__progress=False), comm)
    rec = ImpactRecorder(s["output.surface_force_time"])
    sim.add_recorder(rec)
    sim.run()
    return sim, rec


class FakeComm:
    """Rank and size only: enough for the decomposition's checks made before any message."""

    def __init__(self, rank, size):
        self.rank, self.size = rank, size

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size
