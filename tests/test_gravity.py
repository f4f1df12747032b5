"""Gravity (domain.gravity): a body force m g on every grain, counted by the energy ledger."""
import math

import pytest
from mpi4py import MPI

from pdcdem import InitialState, Simulation
from pdcdem.scene import SceneError

from helpers import load

G = -9.81


def settle(method="dem", e_n=0.3, y0=0.021, **keys):
    """One grain of R = 0.02 m dropped from y0 (default 1 mm above the bottom wall) in a
    0.2 m wide cell with still walls."""
    keys = dict(scene__method=method, domain__length_x=0.2, domain__length_y=0.2, domain__wall_velocity_bottom=0.0,
                domain__wall_velocity_top=0.0, contact__e_n=e_n, domain__gravity=[0.0, G], output__progress=False,
                time__steps_per_collision=30.0) | keys
    s = load("shear_cell", **keys)
    r = 0.02
    start = InitialState(pos=[[0.1, y0]], vel=[[0.0, 0.0]], radius=[r])
    return Simulation(s, MPI.COMM_SELF, initial=start), s


def test_grain_comes_to_rest_on_the_wall_at_the_hand_overlap():
    sim, s = settle()
    m = s["grains.density"] * math.pi * 0.02**2 * s["grains.thickness"]  # 1.2566 kg
    t_c = sim.t_contact
    sim.run(int(round(300 * t_c / sim.dt)))  # ~20 contact durations of damped ringing after landing
    g = sim.grains
    overlap = 0.02 - g.pos[0, 1]
    # rest: k_n overlap = m g  -> 1.2566 * 9.81 / 5e5 = 2.4655e-5 m
    assert overlap == pytest.approx(m * -G / s["contact.k_n"], rel=1e-6)
    assert abs(g.vel[0, 1]) < 1e-8
    # the bottom wall carries the weight: the grains' force on it is -m g, and nothing on the top
    assert sim.wall_force[0, 1] == pytest.approx(m * G, rel=1e-6)
    assert sim.wall_force[1, 1] == 0.0
    assert g.force[0, 1] == pytest.approx(0.0, abs=1e-6 * m * -G)


def test_free_fall_follows_g():
    sim, _ = settle(domain__length_y=1.0, y0=0.5)
    n = 100
    sim.run(n)
    t = n * sim.dt
    assert sim.grains.vel[0, 1] == pytest.approx(G * t, rel=1e-12)
    assert sim.grains.pos[0, 1] == pytest.approx(0.5 + 0.5 * G * t * t, rel=1e-12)


@pytest.mark.parametrize("method", ["dem"])
def test_energy_balance_with_gravity_closes_to_second_order(method):
    """A grain bouncing on the wall under gravity for 0.05 s, dropped from 1 cm (e_n = 1: no
    dashpot, whose force would jump at each touch and make the error first order): the books
    close with the gravity work alone, and the balance error falls as dt^2 (measured:
    5.4e-3, 1.4e-3, 3.0e-4 at 20, 40, 80 steps per collision)."""
    errors = []
    for spc in (20.0, 40.0):
        sim, s = settle(method, e_n=1.0, y0=0.03, time__steps_per_collision=spc, domain__length_y=0.3)
        sim.run(int(round(0.05 / sim.dt)))
        led = sim.ledger
        m = s["grains.density"] * math.pi * 0.02**2
        # it fell about 1 cm, and bounces back up: the gravity work is m g (y0 - y), below m g 1 cm
        assert 0.9 * m * -G * 0.01 < led.gravity_work < m * -G * 0.0101
        assert led.gravity_work == pytest.approx(m * -G * (0.03 - sim.grains.pos[0, 1]), rel=1e-3)  # trapezoid vs exact
        errors.append(abs(led.relative_error))
    assert errors[1] < errors[0] / 3.0  # second order: a factor 4 for dt / 2
    assert errors[1] < 2e-3


def test_gravity_with_lees_edwards_in_y_is_refused():
    with pytest.raises(SceneError, match="domain.gravity.*Lees-Edwards"):
        load("lees_edwards_shear", domain__gravity=[0.0, -9.81])
    load("lees_edwards_shear", domain__gravity=[1.0, 0.0])  # along x is fine


def test_bad_gravity_is_refused():
    with pytest.raises(SceneError, match="domain.gravity"):
        load("shear_cell", domain__gravity=[0.0])
