"""Strip decomposition on 2 ranks (docs/model.md §6): the same trajectories as 1 rank to
the bit while grains cross the strip edge, the periodic x seam and the Lees-Edwards seam; no
grain lost or duplicated; momentum balance; the Lees-Edwards shear profile; load balance.

Run: mpiexec -n 2 python -m pytest tests/test_strips_mpi.py -m mpi --with-mpi
"""
import numpy as np
import pytest
from mpi4py import MPI
from helpers import used_slots

from pdcdem import scene as scn
from pdcdem.parallel.strips import DecompositionError
from pdcdem.recorders import AtStart, Periodic, Recorder
from pdcdem.simulation import Simulation

WORLD = MPI.COMM_WORLD
# A small dense cell with random velocities, so that in 2000 steps grains really cross the
# strip edge (y = 0.3), the x seam and, with Lees-Edwards, the y seam.
SMALL = dict(grains__count=120, domain__length_x=0.6, domain__length_y=0.6, initial__fluctuation=0.3,
             output__progress=False)
STATE = ("gid", "pos", "vel", "angle", "spin", "force", "torque", "h_n", "h_partner", "h_point", "h_xi", "h_w")


def scene(name, method, **keys):
    return scn.load(name).with_values(scene__method=method, **{**SMALL, **keys})


class GidCheck(Recorder):
    """At the start and after every step: the global ids of all ranks' grains are exactly
    0..N-1, once each."""

    def __init__(self):
        super().__init__(Periodic(1) | AtStart())
        self.bad_steps = []

    def attach(self, sim):
        self.n = int(sim.strips.sum([len(sim.grains)])[0])
        super().attach(sim)

    def record(self, sim):
        ids = sim.strips.gather_rows(sim.grains.gid.astype(float))
        if ids is not None and not np.array_equal(np.sort(ids), np.arange(self.n)):
            self.bad_steps.append(sim.step_count)


def crossings(sim):
    c = sim.strips.counters
    return dict(zip(("migrated", "x_folds", "le_folds", "balances"),
                    sim.strips.sum([c["migrated"], c["x_folds"], c["le_folds"], c["balances"]]).astype(int)))


def in_use(rows):
    """The spring slots in use only (the others are not state, physics/history.py)."""
    if rows is not None:
        for f in ("h_partner", "h_point", "h_xi", "h_w"):
            rows[f] = used_slots(rows["h_n"].astype(int), rows[f])
    return rows


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("name,method,balance", [
    ("shear_cell", "dem", 0), ("shear_cell", "dcdem", 25),
    ("lees_edwards_shear", "dem", 25), ("lees_edwards_shear", "dcdem", 0)])
def test_one_and_two_ranks_give_the_same_bits(name, method, balance):
    s = scene(name, method, parallel__balance_every=balance)
    # surface points are not compared: the force kernels place them from position and angle
    # for the grains a step needs, so the rest hold an older step's (physics/surface.py)
    fields = STATE
    sim = Simulation(s, WORLD)
    check = GidCheck()
    sim.add_recorder(check)
    ref = Simulation(s, MPI.COMM_SELF) if WORLD.rank == 0 else None
    for _ in range(4):  # 4 x 500 steps, compared after each part
        sim.run(500)
        got = in_use(sim.global_rows(fields))
        differ = None
        if ref is not None:
            ref.run(500)
            want = in_use(ref.global_rows(fields))
            differ = {f: float(np.max(np.abs(got[f] - want[f]), initial=0.0)) if got[f].shape == want[f].shape
                      else "shape" for f in fields if not np.array_equal(got[f], want[f])}
        differ = WORLD.bcast(differ)  # every rank fails together instead of waiting for rank 0
        assert not differ, f"1 and 2 ranks differ at step {sim.step_count}: {differ}"
    assert WORLD.bcast(check.bad_steps if WORLD.rank == 0 else None) == []
    # the neighbour lists were kept over many steps, rebuilt at the same steps on 1 and 2 ranks
    assert sim.rebuilds == WORLD.bcast(ref.rebuilds if ref is not None else None) <= 2000 / 5
    n = crossings(sim)
    # grains really crossed every seam the scene has, and the edges really moved
    assert n["migrated"] >= 10 and n["x_folds"] >= 5, n
    if name == "lees_edwards_shear":
        assert n["le_folds"] >= 2, n
    if balance:
        assert n["balances"] >= 1 and not np.array_equal(sim.strips.edges, [0.0, 0.3, 0.6])
    assert np.array_equal(WORLD.allgather(sim.strips.edges)[0], sim.strips.edges)  # same edges everywhere


@pytest.mark.mpi(min_size=2)
def test_wall_forces_balance_the_momentum_change_dem():
    """Velocity Verlet: p_{k+1} - p_k = dt/2 (W_k + W_{k+1}) with W the wall forces on the
    grains, because DEM pair forces cancel to the bit; summed over 2000 steps on 2 ranks."""
    sim = Simulation(scene("shear_cell", "dem", parallel__balance_every=50), WORLD)
    p0 = sim.momentum()[:2]
    w_prev = -sim.strips.sum(sim.wall_force.sum(axis=0))
    impulse, scale = np.zeros(2), np.zeros(2)
    for _ in range(2000):
        sim.run(1)
        w = -sim.strips.sum(sim.wall_force.sum(axis=0))
        impulse += 0.5 * sim.dt * (w_prev + w)
        scale += 0.5 * sim.dt * (np.abs(w_prev) + np.abs(w))
        w_prev = w
    dp = sim.momentum()[:2] - p0
    print("momentum change", dp, "wall impulse", impulse, "impulse magnitude", scale)
    assert np.all(scale > 1.0)  # the walls did push, in x and in y
    assert np.all(np.abs(dp - impulse) <= 1e-12 * scale), (dp, impulse)
    assert crossings(sim)["migrated"] > 0


@pytest.mark.mpi(min_size=2)
def test_lees_edwards_momentum_is_conserved_dem():
    """Without walls DEM conserves momentum; a grain folded across the Lees-Edwards seam
    changes vx by -+gamma L_y, which the strips tally (le_momentum)."""
    sim = Simulation(scene("lees_edwards_shear", "dem", domain__shear_rate=2.0), WORLD)
    p0 = sim.momentum()
    sim.run(2000)
    p = sim.momentum()
    jump = sim.strips.sum([sim.strips.le_momentum])[0]
    n = crossings(sim)
    assert n["le_folds"] >= 2 and jump != 0.0, n
    mass_speed = sim.strips.sum([np.sum(sim.grains.mass * np.abs(sim.grains.vel).sum(axis=1))])[0]
    np.testing.assert_allclose([p[0] - p0[0] - jump, p[1] - p0[1]], 0.0, atol=1e-12 * mass_speed)


@pytest.mark.mpi(min_size=2)
def test_lees_edwards_shear_profile_is_linear_at_the_imposed_rate():
    """Started at rest, DEM grains driven by the Lees-Edwards boundaries alone develop the
    linear mean stream-wise velocity profile of slope gamma_dot (within 5%), on 2 ranks.
    A cell 0.4 m high (10 diameters; long in x for more grains to average over) at
    gamma_dot = 5 /s: the profile forms in about 4 s. 10 steps per collision keep the run
    short; the profile is a momentum balance, not a contact-resolution result."""
    gamma, height = 5.0, 0.4
    s = scene("lees_edwards_shear", "dem", grains__count=162, domain__length_x=1.2, domain__length_y=height,
              domain__shear_rate=gamma, initial__velocity="rest", time__steps_per_collision=10.0,
              parallel__balance_every=200)
    sim = Simulation(s, WORLD)
    sim.run(int(4.0 / sim.dt))
    ys, vs = [], []
    for _ in range(int(3.0 / sim.dt) // 50):  # then sample every 50 steps for 3 s
        sim.run(50)
        rows = sim.global_rows(("gid", "pos", "vel"))
        if rows is not None:
            ys.append(rows["pos"][:, 1])
            vs.append(rows["vel"][:, 0])
    if WORLD.rank == 0:
        y, v = np.concatenate(ys), np.concatenate(vs)
        slope, offset = np.polyfit(y, v, 1)
        bins = np.linspace(0.0, height, 5)
        k = np.digitize(y, bins) - 1
        centre = 0.5 * (bins[1:] + bins[:-1])
        mean = np.array([v[k == b].mean() for b in range(4)])
        result = (slope, float(np.max(np.abs(mean - (slope * centre + offset)))))
    else:
        result = None
    slope, deviation = WORLD.bcast(result)
    print(f"slope {slope:.4g} 1/s (imposed {gamma}), largest binned deviation from the line {deviation:.3g} m/s")
    assert slope == pytest.approx(gamma, rel=0.05)
    assert deviation < 0.05 * gamma * height  # the binned means lie on the line: within 5% of U


@pytest.mark.mpi(min_size=2)
def test_strips_narrower_than_the_interaction_range_are_refused():
    s = scene("lees_edwards_shear", "dem", grains__count=10, domain__length_y=0.07)
    with pytest.raises(DecompositionError, match="less than the interaction range"):
        Simulation(s, WORLD)


@pytest.mark.mpi(min_size=2)
def test_balance_moves_edges_to_even_the_work():
    """All the work in the bottom fifth: the edge moves there, the same on every rank, and
    never closer to a boundary than the interaction range."""
    if WORLD.size != 2:
        pytest.skip("edge positions worked out for 2 strips")
    s = scene("shear_cell", "dem")
    sim = Simulation(s, WORLD)
    strips = sim.strips
    rng = np.random.default_rng(WORLD.rank)
    y = rng.uniform(0.0, 0.12, 500)
    assert strips.balance(y, np.ones_like(y))
    edge = strips.edges[1]
    assert edge == pytest.approx(0.06, abs=0.01)
    assert edge >= strips.reach
    assert np.array_equal(np.array(WORLD.allgather(strips.edges)), np.tile(strips.edges, (WORLD.size, 1)))
    # work only in the top 1%: the top strip is squeezed to the interaction range, no less
    strips.balance(np.full(100, 0.599), np.ones(100))
    assert strips.edges[-2] == pytest.approx(0.6 - strips.reach, rel=1e-6)
    # the grains then migrate to their new owners without loss
    sim.run(1)
    assert int(strips.sum([len(sim.grains)])[0]) == 120
    assert np.all(strips.owner(sim.grains.pos[:, 1]) == strips.rank)


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("integrator", ["velocity_verlet", "semi_implicit_euler"])
def test_guard_predicts_the_sheared_rebuild_test_exactly(monkeypatch, integrator):
    """A Lees-Edwards cell's rebuild test reads D from the guard's reduction of the step
    before (no collective of its own): at every step it is the value the test's own
    reduction of the drifted positions gives, to the bit."""
    from pdcdem.operations.neighbours import NeighbourSchedule
    from pdcdem.physics.neighbours import sheared_displacement
    s = scene("lees_edwards_shear", "dem", domain__shear_rate=10.0, time__integrator=integrator)
    sim = Simulation(s, WORLD)
    own = NeighbourSchedule._sheared_due
    used, wrong = [], []

    def checked(nb, d=None):
        g, box = nb.sim.grains, nb.sim.plan.box
        direct = nb.sim.strips.max([sheared_displacement(g.pos, g.pos_ref, len(g), box.shear_rate * (nb.sim.t - nb.t_build),
                                                         0.5 * box.length_y)])[0]
        used.append(d is not None)
        if d is not None and d != direct:
            wrong.append((nb.sim.step_count, d, direct))
        return own(nb, d)

    monkeypatch.setattr(NeighbourSchedule, "_sheared_due", checked)
    rebuilds = sim.rebuilds
    sim.run(400)
    assert wrong == [] and all(used[1:]) and sim.rebuilds - rebuilds >= 5, (wrong[:3], sum(used), sim.rebuilds)


@pytest.mark.mpi(min_size=2)
def test_halo_refresh_sends_one_message_per_peer():
    """A ring of two ranks links each strip to the other twice (below and above): the refresh
    sends both links' rows in one message, whose array the links' buffers are views of."""
    if WORLD.size != 2:
        pytest.skip("a ring of two ranks")
    sim = Simulation(scene("lees_edwards_shear", "dem"), WORLD)
    plan = sim.plan
    assert len(plan.sends) == len(plan.recvs) == 2 and len(plan.messages) == 1
    peer, send, recv = plan.messages[0]
    assert peer == 1 - WORLD.rank
    assert all(np.shares_memory(buf, send) for *_, buf in plan.sends)
    assert all(np.shares_memory(buf, recv) for *_, buf in plan.recvs)
    assert len(send) == sum(len(sel) for _, _, _, sel, _, _ in plan.sends)


class CountingComm:
    """A communicator that counts the collectives called through it (mpi4py's Comm is a C
    type: its methods cannot be patched, so the strips get this in its place)."""
    COLLECTIVES = ("Allreduce", "Allgather", "allreduce", "allgather", "Bcast", "bcast", "Barrier", "Alltoall",
                   "Alltoallv", "alltoall")

    def __init__(self, comm):
        self.comm, self.collectives = comm, 0

    def __getattr__(self, name):
        f = getattr(self.comm, name)
        if name not in self.COLLECTIVES:
            return f

        def counted(*args, **kwargs):
            self.collectives += 1
            return f(*args, **kwargs)
        return counted


@pytest.mark.mpi(min_size=2)
def test_fixed_walls_total_force_rides_in_the_guards_collective():
    """Fixed walls on several ranks: the walls' exact total force is reduced in the guard's
    collective at the step's end, not in a collective of its own after the forces (one
    synchronisation of the ranks fewer a step), with the same bits as on 1 rank."""
    s = scene("shear_cell", "dem", parallel__balance_every=0, domain__wall_roughness_radius=0.01)  # rough, fixed
    sim = Simulation(s, WORLD)
    assert not sim.boundary.pressure and sim.boundary.reduced_by_guard
    ref = Simulation(s, MPI.COMM_SELF) if WORLD.rank == 0 else None
    sim.run(100)
    counting = CountingComm(sim.strips.comm)
    sim.strips.comm = counting
    after_forces, in_walls = sim.boundary.after_forces, []

    def counted_after_forces():
        before = counting.collectives
        after_forces()
        in_walls.append(counting.collectives - before)
    sim.boundary.after_forces = counted_after_forces
    forces = []
    for _ in range(300):
        sim.run(1)
        forces.append(sim.boundary.force.copy())
    sim.strips.comm = counting.comm
    assert len(in_walls) == 300 and sum(in_walls) == 0, in_walls[:5]
    differ = None
    if ref is not None:
        ref.run(100)
        want = []
        for _ in range(300):
            ref.run(1)
            want.append(ref.boundary.force.copy())
        differ = not np.array_equal(np.array(forces), np.array(want)) or not np.any(np.array(want))
    assert not WORLD.bcast(differ), "the walls' total force differs from 1 rank's (or is zero throughout)"
