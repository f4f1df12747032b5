"""Standard DEM against analytic linear spring-dashpot results (docs/model.md §2-3)."""
import math

import numpy as np
import pytest
from helpers import run_impact

from pdcdem.simulation import contact_time


@pytest.mark.parametrize("e_n", [0.3, 0.8, 0.95])
@pytest.mark.parametrize("k_n", [1e5, 8e6])
@pytest.mark.parametrize("radius_2", [0.05, 0.025])  # mass ratios 1 and 4
def test_binary_impact_restitution_and_contact_time(e_n, k_n, radius_2):
    sim, rec = run_impact(scene__method="dem", contact__e_n=e_n, contact__k_n=k_n, contact__mu=0.0,
                          initial__radii=[0.05, radius_2], time__steps_per_collision=50.0)
    m1, m2 = (7850 * math.pi * r * r for r in (0.05, radius_2))
    t_c = contact_time(k_n, e_n, m1 * m2 / (m1 + m2))
    s = rec.summary
    assert s["restitution"] == pytest.approx(e_n, rel=5e-3)
    assert s["contact_duration"] == pytest.approx(t_c, rel=1e-2)


def test_semi_implicit_euler_restitution():
    sim, rec = run_impact(scene__method="dem", contact__e_n=0.8, contact__mu=0.0,
                          time__integrator="semi_implicit_euler", time__steps_per_collision=400.0)
    assert rec.summary["restitution"] == pytest.approx(0.8, rel=5e-3)


def test_elastic_frictionless_impact_conserves_energy():
    sim, rec = run_impact(scene__method="dem", contact__e_n=1.0, contact__mu=0.0,
                          time__steps_per_collision=200.0)
    tr = rec.traces()
    m = sim.grains.mass
    e0 = 0.5 * (m[0] * tr["velocity_1"][0] @ tr["velocity_1"][0] + m[1] * tr["velocity_2"][0] @ tr["velocity_2"][0])
    e1 = sim.kinetic_energy()
    assert abs(e1 - e0) / e0 < 1e-6


def test_clipped_tensile_force_restitution_matches_clipped_oscillator():
    """With clip_tensile the dashpot cannot pull, so e rises above the set value; compare
    with the clipped oscillator m x'' = -max(0, k x + c x') integrated finely (RK4)."""
    e_n, k_n = 0.8, 8e6
    sim, rec = run_impact(scene__method="dem", contact__e_n=e_n, contact__mu=0.0,
                          contact__clip_tensile=True, time__steps_per_collision=400.0)
    m = 7850 * math.pi * 0.05**2
    m_eff = m / 2
    beta = -2 * math.log(e_n) / math.sqrt(math.pi**2 + math.log(e_n) ** 2)
    c = beta * math.sqrt(m_eff * k_n)

    def acc(x, v):
        return -max(0.0, k_n * x + c * v) / m_eff

    x, v, h = 0.0, 0.15, contact_time(k_n, e_n, m_eff) / 1e5
    while x >= 0.0:
        k1 = (v, acc(x, v))
        k2 = (v + 0.5 * h * k1[1], acc(x + 0.5 * h * k1[0], v + 0.5 * h * k1[1]))
        k3 = (v + 0.5 * h * k2[1], acc(x + 0.5 * h * k2[0], v + 0.5 * h * k2[1]))
        k4 = (v + h * k3[1], acc(x + h * k3[0], v + h * k3[1]))
        x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    e_clipped = -v / 0.15
    assert e_clipped > e_n + 0.005  # the clip matters (about 0.808 for 0.8)
    assert rec.summary["restitution"] == pytest.approx(e_clipped, rel=2e-3)


def test_linear_and_angular_momentum_conserved_to_round_off():
    """Frictional oblique impact of unequal grains: spin is exchanged, momentum is not lost."""
    sim, rec = run_impact("oblique_impact", scene__method="dem", initial__radii=[0.05, 0.03],
                          initial__impact_angle=30.0, contact__e_n=0.7, contact__mu=0.3)
    tr = rec.traces()
    g = sim.grains
    m, J = g.mass, g.inertia
    assert abs(tr["spin_1"][-1]) > 0.1  # friction did act
    first = rec.rows[0][1]
    pos0, vel0 = first[:, 1:3], first[:, 3:5]
    p0 = (m[:, None] * vel0).sum(0)
    l0 = np.sum(m * (pos0[:, 0] * vel0[:, 1] - pos0[:, 1] * vel0[:, 0]))
    p1 = sim.momentum()
    scale = np.linalg.norm(p0)
    assert np.abs(p1[:2] - p0).max() / scale < 1e-13
    assert abs(p1[2] - l0) / (scale * 0.1) < 1e-12
    assert np.all(np.abs(J) > 0)


@pytest.mark.parametrize("e_n", [1.0, 0.6])
def test_full_sliding_oblique_impact_rigid_limit(e_n):
    """Equal disks in full sliding (tan theta >= 3 mu (1+e)): each grain's spin is
    omega R = 2 mu (1+e) (m*/m) v_n and the relative tangential velocity drops by mu (1+e) v_n.
    The rigid limit is that of a short contact: at k_n = 8 MN/m the line of centres turns by
    about 2.5 deg while the grains slide (3% less spin), so the test uses k_n = 800 MN/m.
    The tensile force is clipped: unclipped, the dashpot's pull at the end of contact still
    feeds the Coulomb cap mu |F_n| (as in LAMMPS gran/hooke) and adds ~4% spin at e = 0.6."""
    mu, v_n = 0.1, 0.6
    theta = 50.0
    assert math.tan(math.radians(theta)) >= 3 * mu * (1 + e_n)
    sim, rec = run_impact("oblique_impact", scene__method="dem", contact__e_n=e_n, contact__mu=mu,
                          contact__k_n=8e8, contact__clip_tensile=True, initial__impact_angle=theta,
                          time__steps_per_collision=200.0)
    s = rec.summary
    R = 0.05
    e = s["restitution"]  # a clipped dashpot restitutes a little more than e_n
    assert e == pytest.approx(e_n, abs=0.05)
    expected_spin = 2 * mu * (1 + e) * 0.5 * v_n / R
    assert abs(s["spin_1"]) == pytest.approx(expected_spin, rel=1e-2)
    assert abs(s["spin_2"]) == pytest.approx(expected_spin, rel=1e-2)
    assert abs(s["tangential_velocity_change"]) == pytest.approx(mu * (1 + e) * v_n, rel=1e-2)


def test_wall_candidates_are_the_grains_within_reach_of_a_wall():
    """The grains the wall kernels loop over: within R + skin of either wall, ascending."""
    from pdcdem.physics.walls import wall_candidates
    rng = np.random.default_rng(5)
    pos = rng.random((200, 2))
    radius = 0.01 + 0.02 * rng.random(200)
    walls = np.array([[0.0, 1.0, -0.5], [1.0, -1.0, 0.5]])
    skin = 0.005
    want = np.flatnonzero((pos[:, 1] < radius + skin) | ((pos[:, 1] - 1.0) * -1.0 < radius + skin))
    assert np.array_equal(wall_candidates(pos, radius, walls, skin), want) and len(want) > 5
    assert len(wall_candidates(pos, radius, np.zeros((0, 3)), skin)) == 0


def test_one_history_slots_key_serves_dem():
    """contact.history_slots bounds DEM's springs too, and the overflow names that key."""
    import pytest as _pytest
    from mpi4py import MPI as _MPI
    from pdcdem import scene as _scn
    from pdcdem.simulation import Simulation as _Sim, SimulationError
    s = _scn.load("shear_cell", ["scene.method=dem", "grains.count=420", "contact.history_slots=1",
                                 "time.t_end=2", "output.progress=false"])
    sim = _Sim(s, _MPI.COMM_SELF)
    assert sim.slots == 1
    with _pytest.raises(SimulationError, match="contact.history_slots = 1"):
        sim.run()


def test_equal_grains_bound_their_partners():
    """dem_partner_bound: n equal partners fit around a grain (evenly, at contact) with
    every overlap within f r, n + 1 do not even at their farthest; beyond f = 0.26 the
    bound grows, and from where it would reach 16 there is none."""
    from pdcdem.simulation import dem_partner_bound
    for f in (1e-9, 0.05, 0.2, 0.26):
        n = dem_partner_bound(f)
        assert n == 6
        assert 4.0 * math.sin(math.pi / n) >= 2.0 - f > 4.0 * math.sin(math.pi / (n + 1))
    assert dem_partner_bound(0.3) == 7
    assert dem_partner_bound(0.99) is None and dem_partner_bound(1.0) is None


def test_equal_grains_default_to_fewer_slots_with_the_same_bits():
    """An equal-grain DEM scene's default slots are its partner bound plus one per wall line
    (polydisperse scenes and a given contact.history_slots keep theirs), and a dense sheared
    pack runs bit for bit as with 16 slots."""
    from mpi4py import MPI as _MPI
    from pdcdem import bench, scene as _scn
    from pdcdem.simulation import InitialState, Simulation as _Sim
    n = bench.DENSE_QUICK
    pos, vel, radius = bench.dense_lattice(n)
    dt, _ = bench.warm_schedule(n)
    sims = {}
    for given in (None, 16):
        sets = bench._dense_overrides(n, "dem", None, dt, [f"contact.history_slots={given}"] if given else [])
        sims[given] = _Sim(_scn.load("lees_edwards_shear", sets), _MPI.COMM_SELF,
                           initial=InitialState(pos, vel, radius, None, None))
        sims[given].run(600)
    assert sims[None].slots == 6 and sims[16].slots == 16
    a, b = sims[None].grains, sims[16].grains
    assert a.h_n.max() >= 4  # the lists were well used
    for f in ("gid", "pos", "vel", "angle", "spin", "force", "torque", "h_n"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    dem = ["scene.method=dem", "output.progress=false"]
    assert _Sim(_scn.load("shear_cell", dem + ["grains.count=100"]), _MPI.COMM_SELF).slots == 8  # two walls
    assert _Sim(_scn.load("dense_plane_shear", dem), _MPI.COMM_SELF).slots == 16  # +-20% radii


def test_retired_keys_say_what_replaced_them():
    import pytest as _pytest
    from pdcdem import scene as _scn
    with _pytest.raises(_scn.SceneError, match="now contact.history_slots"):
        _scn.load("shear_cell", ["dcdem.history_slots=10"])
    with _pytest.raises(_scn.SceneError, match="symmetrise' was removed"):
        _scn.load("shear_cell", ["dcdem.symmetrise=true"])


def test_spring_map_gives_the_bits_of_the_plain_scan(monkeypatch):
    """The DEM kernel finds last step's spring of a contact through the list entry's slot
    (neighbours.spring_slots, physics/dem.py) and skips the search for ended springs of a grain
    that kept them all. A dense sheared pack under the barostat, where springs continue, start
    and end every step, runs to the same bits as with every spring found by the plain scan."""
    from mpi4py import MPI as _MPI
    from helpers import load, used_slots
    from pdcdem import forces
    from pdcdem.physics.ledger import EN_SPRINGS_DROPPED
    from pdcdem.physics.neighbours import SLOT_SCAN, spring_slots
    from pdcdem.simulation import Simulation as _Sim

    def run():
        sim = _Sim(load("dense_lees_edwards", scene__method="dem", output__progress=False), _MPI.COMM_SELF)
        sim.run(100)
        g = sim.grains
        return sim, (g.pos, g.vel, g.spin, used_slots(g.h_n, g.h_partner), used_slots(g.h_n, g.h_xi), sim.ledger.run)

    mapped, state = run()
    slot = mapped.forces._lists[3]
    assert np.sum(slot >= 0) > 1.5 * len(mapped.grains)  # springs recalled through the map
    assert np.any(mapped.ledger.run[EN_SPRINGS_DROPPED])  # and springs ended on the way
    monkeypatch.setattr(forces, "spring_slots", lambda start, index, gid: np.full(len(index), SLOT_SCAN, np.int32))
    _, scanned = run()
    for x, y in zip(state, scanned):
        assert np.array_equal(x, y)
    # a grain whose list names one partner twice (a grain and its periodic image) always scans
    start = np.array([0, 3, 5, 6])
    gid = np.array([0, 1, 2, 7, 7, 9])
    index = np.array([1, 3, 4, 2, 5, 0])  # grain 0 lists gids 1, 7, 7
    assert spring_slots(start, index, gid).tolist() == [SLOT_SCAN] * 3 + [-1] * 3
