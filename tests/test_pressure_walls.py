"""Pressure-controlled top wall and rough walls (operations/walls.py): the wall's
time-averaged force balances its load, restarts continue it bit for bit, rough walls drag
the grains next to them, and bad boundary input is refused by name."""
import math

import numpy as np
import pytest
from mpi4py import MPI

from pdcdem import scene as scn
from pdcdem.io.checkpoint import read_checkpoint, write_checkpoint
from pdcdem.recorders import Periodic, Recorder
from pdcdem.scene import SceneError
from pdcdem.simulation import Simulation

SLIP_MAX = 0.06  # m/s, of the walls' 0.2 m/s

# A small dense cell: 55 grains of R = 0.02 m, rough walls of the grains' size, the top wall at
# P = 500 N/m (k_n / P = 1000), walls at +-0.2 m/s: the loose pack compacts in about 0.5 s,
# then shears at I ~ 0.1 (gamma_dot ~ 1.6 /s). zeta = 0.25 lets the wall fall faster
# onto the loose pack than the default critical damping (its terminal speed is P / c).
SMALL = dict(grains__count=55, grains__radius=0.02, grains__distribution="monodisperse", domain__length_x=0.4, domain__length_y=0.38,
             domain__wall_pressure=500.0, domain__wall_damping=0.25, domain__wall_roughness_radius=0.02,
             domain__wall_roughness_spacing=None, domain__wall_velocity_bottom=-0.2,
             domain__wall_velocity_top=0.2, output__progress=False, output__profiles=False)


def small(**keys):
    return scn.load("dense_plane_shear").with_values(**{**SMALL, **keys})


class WallLog(Recorder):
    """Every step from `start` on: the grains' y force on the top wall and its height."""

    def __init__(self, start):
        super().__init__(Periodic(1))
        self.start, self.force, self.y = start, [], []

    def record(self, sim):
        if sim.step_count > self.start:
            self.force.append(sim.boundary.force[1, 1])
            self.y.append(sim.boundary.y)


def test_pressure_wall_time_averaged_force_balances_the_load():
    """Sheared at +-0.05 m/s (I ~ 0.02) after the pack has compacted (1.5 s), the grains'
    force on the top wall averaged over the next 2.5 s is the load P L_x within 1%, while the
    wall height stays steady."""
    sim = Simulation(small(domain__wall_velocity_bottom=-0.05, domain__wall_velocity_top=0.05), MPI.COMM_SELF)
    settle = math.ceil(1.5 / sim.dt)
    log = sim.add_recorder(WallLog(settle))
    sim.run(settle + math.ceil(2.5 / sim.dt))
    force, y = np.array(log.force), np.array(log.y)
    load = 500.0 * 0.4
    assert sim.boundary.load == load
    print("mean force / load", force.mean() / load, "spread", force.std() / load, "y", y.min(), y.max())
    assert abs(force.mean() / load - 1.0) < 0.01
    assert force.std() > 0.01 * load  # a flowing pack: the wall force fluctuates
    assert 0.2 < y.min() < y.max() < 0.3  # compacted from 0.38 m, and steady
    assert abs(y[-len(y) // 4:].mean() - y[:len(y) // 4].mean()) < 0.01


def test_rough_walls_drag_the_grains_next_to_them():
    """Rough walls do not let the flow slip: with the walls at +-0.2 m/s, the grains of the
    first layer next to a rough wall lag it by less than SLIP_MAX (30%), and by less than half
    as much as next to flat walls (the LAMMPS reference of the paper's dilute cell: grains
    at 0.04-0.13 m/s next to flat walls at 0.5 m/s)."""
    near = {}
    for rough in (True, False):
        keys = {} if rough else dict(domain__wall_roughness_radius=None, domain__wall_roughness_spacing=None,
                                     domain__length_y=0.34)
        sim = Simulation(small(**keys), MPI.COMM_SELF)
        sim.run(math.ceil(0.9 / sim.dt))
        samples = []
        for _ in range(16):
            sim.run(math.ceil(0.05 / sim.dt))
            rows = sim.global_rows(("gid", "pos", "vel", "mass"))
            free = np.isfinite(rows["mass"])
            y, vx = rows["pos"][free, 1], rows["vel"][free, 0]
            wall = 0.02 if rough else 0.0  # the rough row's top above the wall line
            top, bottom = y > sim.boundary.y - wall - 0.04, y < wall + 0.04  # the first layer
            samples.append((vx[top].mean(), vx[bottom].mean()))
        near[rough] = np.mean(samples, axis=0)
    slip = {k: (0.2 - v[0], v[1] + 0.2) for k, v in near.items()}
    print("near-wall vx (top, bottom):", near, "slip", slip)
    assert max(slip[True]) < SLIP_MAX
    assert sum(slip[True]) < 0.5 * sum(slip[False])


def test_checkpoint_restores_the_pressure_wall_bit_for_bit(tmp_path):
    """A checkpoint mid-flow stores the top wall's height and velocity; a run restored from
    it continues the wall and the grains (wall grains included) to the bit."""
    s = small(domain__wall_velocity_bottom=-0.1, domain__wall_velocity_top=0.1)
    sim = Simulation(s, MPI.COMM_SELF)
    sim.run(1500)
    path = tmp_path / "walls.checkpoint.h5"
    write_checkpoint(path, sim, "virtual", {"energy": sim.ledger.state_for_checkpoint()}, "walls.h5")
    at_checkpoint = (sim.boundary.y, sim.boundary.v)
    assert abs(at_checkpoint[1]) > 1e-3 and at_checkpoint[0] < 0.3  # landed, and moving
    sim.run(700)
    fields = ("gid", "pos", "vel", "spin", "force")
    want = sim.global_rows(fields)
    again = Simulation(s, MPI.COMM_SELF)
    ck = read_checkpoint(path, s, again.dt)
    assert (ck.boundary["y"], ck.boundary["v"]) == at_checkpoint
    again.restore(ck)
    again.ledger.restore(ck.recorders["energy"])
    assert (again.boundary.y, again.boundary.v) == at_checkpoint
    again.run(700)
    assert sim.loop.steps > 1500 and again.loop.steps > 500  # (both runs in the compiled step loop)
    got = again.global_rows(fields)
    assert (again.boundary.y, again.boundary.v) == (sim.boundary.y, sim.boundary.v)
    assert np.array_equal(again.boundary.force, sim.boundary.force)
    for f in fields:
        assert np.array_equal(got[f], want[f]), f
    assert again.ledger.rows[-1][1:] == sim.ledger.rows[-1][1:]


def test_wall_grains_move_with_the_wall_and_are_not_counted_as_grains():
    sim = Simulation(small(), MPI.COMM_SELF)
    n_free = sim.boundary.n_free
    # 0.9 x 2 sqrt(r_w (r_w + 2 R)) = 0.0624 m apart, rounded to 0.4 m / 6
    assert n_free == 55 and sim.boundary.n_row == 6 and sim.boundary.spacing == 0.4 / 6
    sim.run(300)
    rows = sim.global_rows(("gid", "pos", "vel", "mass"))
    bottom, top = rows["gid"] >= n_free, rows["gid"] >= n_free + 6
    bottom &= ~top
    assert np.all(rows["pos"][top, 1] == sim.boundary.y) and np.all(rows["pos"][bottom, 1] == 0.0)
    assert np.all(rows["vel"][top] == [0.2, sim.boundary.v]) and np.all(rows["vel"][bottom] == [-0.2, 0.0])
    assert sim.boundary.y < 0.38  # the wall fell under its load
    # the kinetic energy and momentum are the free grains'
    free = rows["gid"] < n_free
    ke = 0.5 * np.sum(rows["mass"][free] * np.sum(rows["vel"][free] ** 2, axis=1))
    assert sim.kinetic_energy() >= ke and math.isfinite(sim.kinetic_energy())
    assert np.all(np.isfinite(sim.momentum()))


@pytest.mark.parametrize("keys,words", [
    (dict(domain__y_boundary="lees_edwards"), ["domain.top_wall = 'pressure'", "y_boundary"]),
    (dict(domain__y_boundary="lees_edwards", domain__top_wall="fixed", domain__wall_pressure=None),
     ["wall_roughness", "y_boundary"]),
    (dict(domain__top_wall="fixed"), ["domain.wall_pressure", "top_wall = 'fixed'"]),
    (dict(domain__shear_rate=2.0), ["domain.shear_rate", "Lees-Edwards key", "y_boundary = 'walls'"]),
    (dict(domain__wall_pressure=None), ["needs domain.wall_pressure"]),
    (dict(domain__wall_roughness_spacing=0.039), ["wall_roughness_spacing", "must lie in"]),
    (dict(domain__wall_roughness_spacing=0.08), ["wall_roughness_spacing", "must lie in"]),
    (dict(domain__wall_roughness_radius=0.001),
     ["wall_roughness_radius", "[0.1 R_min, 4 R_max]"]),
    (dict(domain__wall_pressure=2e4), ["domain.wall_pressure", "stiffer contact", "contact.k_n"]),
    (dict(domain__wall_mass=0.01), ["domain.wall_mass", "needs dt"]),
])
def test_bad_boundary_input_is_refused_by_name(keys, words):
    with pytest.raises(SceneError) as e:
        Simulation(small(**keys), MPI.COMM_SELF)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_energy_books_count_the_moving_walls_work():
    """The work of the falling, sliding rough top wall goes to the books as wall work (its
    line's y velocity in the wall kernels' power, the wall grains' -F . v), so the balance
    error is the integration error alone: it falls with dt (x5.8 measured for dt / 2)."""
    err = {}
    for spc in (15.0, 30.0):
        sim = Simulation(small(time__steps_per_collision=spc, domain__wall_damping=1.0), MPI.COMM_SELF)
        sim.run(math.ceil(0.4 / sim.dt))
        summary = sim.ledger.summary()
        assert summary["wall_work"] > 5.0  # J: the walls did the work
        err[spc] = abs(summary["relative_error"])
    print("balance errors", err)
    assert err[15.0] < 1e-2 and err[15.0] / err[30.0] > 3.0


def test_the_stress_recorder_follows_the_pressure_wall():
    """output.stress's wall series record the moving wall's height and y velocity at each
    sample, as the wall operation has them."""
    from pdcdem.recorders import Stress
    sim = Simulation(small(output__stress=True, output__profile_every=0.01, output__profile_window=0.1), MPI.COMM_SELF)
    stress = sim.add_recorder(Stress(sim, None))
    sim.run(math.ceil(0.3 / sim.dt))
    heights = np.array([w["height"][1] for _, _, w in stress.wall_rows])
    vy = np.array([w["velocity_y"][1] for _, _, w in stress.wall_rows])
    assert len(heights) >= 25
    assert heights[-1] < heights[0]  # the top wall falls onto the loose pack
    assert vy.min() < 0.0  # and it was recorded falling
    # the recorded velocity is the wall's: the height changes by about v dt between samples
    dt_samples = 0.01
    drop = np.diff(heights)
    mean_v = 0.5 * (vy[1:] + vy[:-1])
    assert np.allclose(drop, mean_v * dt_samples, rtol=0.2, atol=1e-5)
    # the wall grains (infinite mass) are part of the walls, not of the binned grains
    result = stress.written[-1][2]
    assert np.all(np.isfinite(result["stress_kinetic"])) and np.isfinite(result["cell_inertial_number"])
    assert 0.0 < stress.rho < np.inf and stress.diameter == pytest.approx(0.04)
