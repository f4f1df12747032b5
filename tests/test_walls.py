"""Walls (physics/walls.py): the DCDEM wall moment and angular momentum about the contact."""

import pytest
from mpi4py import MPI

import pdcdem


def wall_impact(method, mu, angle=0.3, steps=None):
    """One grain (R = 0.02 m) hitting the resting bottom wall obliquely, without spin."""
    scene = pdcdem.load_scene("shear_cell", [f"scene.method={method}", f"contact.mu={mu}", "grains.count=1",
                                             "domain.wall_velocity_bottom=0.0", "domain.wall_velocity_top=0.0",
                                             "dcdem.points=90", "output.progress=false", "time.t_end=0.02"])
    start = pdcdem.InitialState(pos=[[0.5, 0.0205]], vel=[[0.3, -0.4]], radius=[0.02], angle=[angle])
    sim = pdcdem.Simulation(scene, MPI.COMM_SELF, initial=start)
    g = sim.grains
    r = float(g.radius[0])
    # angular momentum about the point of the wall line below the centre (that point moves
    # with the grain, and the wall forces' moment about it is what the test is about)
    before = (float(g.inertia[0] * g.spin[0] - g.mass[0] * r * g.vel[0, 0]), float(g.vel[0, 0]))
    sim.run(progress=False)
    g = sim.grains
    after = (float(g.inertia[0] * g.spin[0] - g.mass[0] * r * g.vel[0, 0]), float(g.vel[0, 0]))
    return sim, before, after


def test_a_dcdem_wall_impact_keeps_the_angular_momentum_about_the_contact_point():
    """A disk on a flat wall: DCDEM's wall moment is R F_t (the paper's eq. 7, as for grain
    pairs), the moment of the aggregated force applied at the point R below the centre, so
    the grain's angular momentum about that point, J omega - m R v_x, does not change while
    the friction turns sliding into rolling. The surface points' own lever arms would add
    the moment of the normal point forces about the centre: for a disk, discretisation error
    of the polygon of points (docs/model.md, "Walls"). (DEM's lever is the centre-to-wall
    distance: the contact point on the wall line.)"""
    sim, (l0, vx0), (l1, vx1) = wall_impact("dcdem", mu=0.5)
    assert vx1 < 0.9 * vx0  # the friction did act
    assert abs(float(sim.grains.spin[0])) > 1.0
    assert abs(l1 - l0) < 1e-12 * abs(l0)


def test_frictionless_wall_spins_no_dcdem_grain():
    """mu = 0: the wall's normal point forces have no moment about the centre, whatever the
    placement of the points (angle), as for a disk."""
    sim, _, (_, vx1) = wall_impact("dcdem", mu=0.0, angle=0.123)
    assert float(sim.grains.spin[0]) == 0.0
    assert vx1 == pytest.approx(0.3, rel=1e-12)
