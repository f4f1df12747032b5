"""Dense states on 2 ranks: the same bits as 1 rank with polydisperse grains and gravity, and
a compressed pack prepared on 2 ranks equal to the one prepared on 1.

Run: mpiexec -n 2 python -m pytest tests/test_dense_mpi.py -m mpi --with-mpi
"""
import numpy as np
import pytest
from mpi4py import MPI

from helpers import load, used_slots

from pdcdem.initial import from_scene
from pdcdem.simulation import Simulation

WORLD = MPI.COMM_WORLD
STATE = ("gid", "pos", "vel", "angle", "spin", "force", "torque", "h_n", "h_partner", "h_point", "h_xi", "h_w")
POLY = dict(grains__distribution="uniform", grains__radius_min=0.016, grains__radius_max=0.024, grains__count=120,
            domain__length_x=0.6, domain__length_y=0.6, initial__fluctuation=0.3, output__progress=False)


def differences(sim, ref, fields):
    got = sim.global_rows(fields)
    differ = None
    if ref is not None:
        want = ref.global_rows(fields)
        for rows in (got, want):
            for f in ("h_partner", "h_point", "h_xi", "h_w"):
                if f in rows:
                    rows[f] = used_slots(rows["h_n"].astype(int), rows[f])
        differ = [f for f in fields if not np.array_equal(got[f], want[f])]
    return WORLD.bcast(differ)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("method", ["dem", "dcdem"])
def test_polydisperse_grains_under_gravity_give_the_same_bits_on_two_ranks(method):
    # DCDEM with the paper's candidate radius ds collapses where gravity piles the grains on
    # the wall (overlap > ds loses the contact centre, docs/model.md): ds_plus_overlap holds
    extra = dict(dcdem__candidate_radius="ds_plus_overlap") if method == "dcdem" else {}
    s = load("shear_cell", scene__method=method, domain__gravity=[0.5, -9.81], **POLY, **extra)
    sim = Simulation(s, WORLD)
    ref = Simulation(s, MPI.COMM_SELF) if WORLD.rank == 0 else None
    for _ in range(3):
        sim.run(400)
        if ref is not None:
            ref.run(400)
        assert differences(sim, ref, STATE) == [], f"1 and 2 ranks differ at step {sim.step_count}"
    # the ledger's books too (gravity's row included)
    rows = WORLD.bcast(ref.ledger.rows[-1] if ref is not None else None)
    assert tuple(sim.ledger.rows[-1]) == tuple(rows)
    assert sim.ledger.gravity_work > 0


@pytest.mark.mpi(min_size=2)
def test_a_compressed_pack_is_the_same_on_two_ranks():
    s = load("lees_edwards_shear", scene__method="dem", grains__distribution="uniform", grains__radius_min=0.016,
             grains__radius_max=0.024, grains__count=60, domain__length_x=0.32, domain__length_y=0.32,
             initial__kind="compressed_pack", initial__target_fraction=0.86, output__progress=False)
    two = from_scene(s, WORLD)
    one = from_scene(s, MPI.COMM_SELF) if WORLD.rank == 0 else None
    same = WORLD.bcast(None if one is None else all(
        np.array_equal(getattr(one, f), getattr(two, f)) for f in ("pos", "vel", "radius", "angle")) and
        one.info == two.info)
    assert same
    assert two.info["coordination_no_rattlers"] > 4.0
