"""Pressure-controlled rough walls on 2 ranks: the same bits as 1 rank while the top wall
falls onto the pack and the flow shears, with the strip edges rebalanced under the moving
wall.

Run: mpiexec -n 2 python -m pytest tests/test_pressure_walls_mpi.py -m mpi --with-mpi
"""
import numpy as np
import pytest
from mpi4py import MPI
from helpers import used_slots

from pdcdem import scene as scn
from pdcdem.simulation import Simulation

WORLD = MPI.COMM_WORLD
STATE = ("gid", "pos", "vel", "angle", "spin", "force", "torque", "h_n", "h_partner", "h_point", "h_xi", "h_w")
SMALL = dict(grains__count=55, grains__radius=0.02, grains__distribution="monodisperse", domain__length_x=0.4, domain__length_y=0.38,
             domain__wall_pressure=500.0, domain__wall_damping=0.25, domain__wall_roughness_radius=0.02,
             domain__wall_roughness_spacing=None, domain__wall_velocity_bottom=-0.2,
             domain__wall_velocity_top=0.2, initial__fluctuation=0.2, output__progress=False,
             output__profiles=False)


def in_use(rows):
    if rows is not None:
        for f in ("h_partner", "h_point", "h_xi", "h_w"):
            rows[f] = used_slots(rows["h_n"].astype(int), rows[f])
    return rows


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("method,balance", [("dem", 25), ("dcdem", 0)])
def test_pressure_wall_and_rough_walls_give_the_same_bits_on_one_and_two_ranks(method, balance):
    s = scn.load("dense_plane_shear").with_values(scene__method=method, parallel__balance_every=balance,
                                                 **SMALL)
    sim = Simulation(s, WORLD)
    ref = Simulation(s, MPI.COMM_SELF) if WORLD.rank == 0 else None
    parts = 4 if method == "dem" else 2
    y0 = sim.boundary.y
    for _ in range(parts):
        sim.run(500)
        got = in_use(sim.global_rows(STATE))
        differ = None
        if ref is not None:
            ref.run(500)
            want = in_use(ref.global_rows(STATE))
            differ = {f: "differ" for f in STATE if not np.array_equal(got[f], want[f])}
            if (ref.boundary.y, ref.boundary.v) != (sim.boundary.y, sim.boundary.v):
                differ["wall"] = (ref.boundary.y, sim.boundary.y)
            if not np.array_equal(ref.boundary.force, sim.boundary.force):
                differ["wall force"] = (ref.boundary.force, sim.boundary.force)
        differ = WORLD.bcast(differ)
        assert not differ, f"1 and 2 ranks differ at step {sim.step_count}: {differ}"
    # the wall really moved (it fell onto the pack), the same on every rank
    assert y0 - sim.boundary.y > 0.03
    assert WORLD.allgather(sim.boundary.y)[0] == sim.boundary.y
    migrated = sim.strips.sum([sim.strips.counters["migrated"]])[0]
    assert migrated > 0
    if balance:  # the strips were rebalanced up to the wall, which had come down
        assert sim.strips.sum([sim.strips.counters["balances"]])[0] >= 1
        assert sim.strips.edges[-1] < 0.38 - 0.03 and np.array_equal(WORLD.allgather(sim.strips.edges)[0],
                                                                     sim.strips.edges)
