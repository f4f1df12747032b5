"""Binned profiles against hand-computed values: exact disk-strip areas, the temperature of a
prescribed velocity field, the Lees-Edwards seam, window averages and the cadence."""
import math

import numpy as np
import pytest
from mpi4py import MPI

from helpers import load
from pdcdem.analysis.profiles import ProfileAccumulator, bin_overlaps, disk_strip_area
from pdcdem.recorders import Profiles
from pdcdem.scene import SceneError
from pdcdem.simulation import Simulation


def segment(r, d):
    """Area of the circular segment cut off by a chord at distance d from the centre (d >= 0)."""
    return r * r * math.acos(d / r) - d * math.sqrt(r * r - d * d)


def test_disk_cut_by_bin_edges_has_the_segment_areas():
    r = 0.3
    edges = np.linspace(0.0, 1.0, 5)          # h = 0.25
    yc = 0.40                                 # spans 0.1..0.7: cut by the edges at 0.25 and 0.5
    i, b, area = bin_overlaps([yc], [r], edges)
    got = dict(zip(b.tolist(), area))
    below = segment(r, yc - 0.25)             # under y = 0.25
    above = segment(r, 0.5 - yc)              # over y = 0.5
    assert sorted(got) == [0, 1, 2]
    assert got[0] == pytest.approx(below, rel=1e-13)
    assert got[2] == pytest.approx(above, rel=1e-13)
    assert got[1] == pytest.approx(math.pi * r * r - below - above, rel=1e-13)
    # a disk centred on an edge: two halves
    assert disk_strip_area(0.5, r, 0.25, 0.5) == pytest.approx(math.pi * r * r / 2 - segment(r, 0.25), rel=1e-13)


def test_solid_fraction_of_a_disk_on_an_edge_and_the_parts_beyond_a_wall():
    r, lx = 0.1, 2.0
    edges = np.linspace(0.0, 1.0, 11)         # h = 0.1, bin area 0.2
    acc = ProfileAccumulator(edges, lx)
    # disk 1 centred on the edge y = 0.5; disk 2 half beyond the bottom wall
    acc.add(y=[0.5, 0.0], vx=[0, 0], vy=[0, 0], spin=[0, 0], mass=[1, 1], radius=[r, r])
    phi = acc.result()["solid_fraction"]
    half = math.pi * r * r / 2
    assert phi[4] == pytest.approx(half / (lx * 0.1), rel=1e-13)
    assert phi[5] == pytest.approx(half / (lx * 0.1), rel=1e-13)
    assert phi[0] == pytest.approx(half / (lx * 0.1), rel=1e-13)  # the other half is in the wall
    assert phi.sum() * lx * 0.1 == pytest.approx(3 * half, rel=1e-13)


def test_temperature_and_velocity_of_a_prescribed_field():
    """Four grains in one bin with v = (U + a_i, b_i): V = mass-weighted mean, T = variance / 2."""
    edges = np.linspace(0.0, 1.0, 5)
    y = np.full(4, 0.125)
    r = np.full(4, 0.01)
    m = np.array([1.0, 2.0, 3.0, 4.0])
    vx = 0.3 + np.array([0.1, -0.2, 0.05, 0.0])
    vy = np.array([0.02, 0.0, -0.01, 0.01])
    spin = np.array([1.0, 2.0, 3.0, 4.0])
    acc = ProfileAccumulator(edges, 1.0)
    acc.add(y, vx, vy, spin, m, r)
    res = acc.result()
    mx, my = np.sum(m * vx) / m.sum(), np.sum(m * vy) / m.sum()
    t_hand = np.sum(m * ((vx - mx) ** 2 + (vy - my) ** 2)) / (2 * m.sum())
    assert res["velocity_x"][0] == pytest.approx(mx, rel=1e-14)
    assert res["temperature"][0] == pytest.approx(t_hand, rel=1e-12)
    assert res["spin"][0] == pytest.approx(3.0, rel=1e-14)
    assert np.isnan(res["velocity_x"][1:]).all()  # no grain there


def test_a_grain_cut_by_an_edge_shares_its_mass_between_the_bins():
    """Linear shear v_x = y across a bin edge: each bin sees the mass-weighted velocity of the
    parts of the grains inside it."""
    edges = np.array([0.0, 0.5, 1.0])
    r = 0.1
    y = np.array([0.45, 0.7])
    acc = ProfileAccumulator(edges, 1.0)
    acc.add(y, vx=y, vy=[0, 0], spin=[0, 0], mass=[1.0, 1.0], radius=[r, r])
    f_up = segment(r, 0.05) / (math.pi * r * r)          # share of grain 0 above y = 0.5
    res = acc.result()
    assert res["velocity_x"][0] == pytest.approx(0.45, rel=1e-14)
    assert res["velocity_x"][1] == pytest.approx((f_up * 0.45 + 0.7) / (f_up + 1.0), rel=1e-13)
    # the bin's mean is not each grain's velocity: the grains differ, so the bin is "hot"
    v1 = res["velocity_x"][1]
    t_hand = (f_up * (0.45 - v1) ** 2 + (0.7 - v1) ** 2) / (2 * (f_up + 1.0))
    assert res["temperature"][1] == pytest.approx(t_hand, rel=1e-12)


def test_lees_edwards_seam_puts_the_overhang_at_the_bottom_with_the_image_velocity():
    edges = np.linspace(0.0, 1.0, 5)
    u = 1.0  # gamma_dot * L_y
    acc = ProfileAccumulator(edges, 1.0, le_velocity=u)
    r = 0.1
    acc.add(y=[0.95], vx=[0.4], vy=[0.0], spin=[0.0], mass=[1.0], radius=[r])
    res = acc.result()
    over = segment(r, 0.05) / (1.0 * 0.25)
    assert res["solid_fraction"][0] == pytest.approx(over, rel=1e-13)
    assert res["velocity_x"][0] == pytest.approx(0.4 - u, rel=1e-14)  # the image one cell down
    assert res["solid_fraction"].sum() * 0.25 == pytest.approx(math.pi * r * r, rel=1e-13)


def test_window_average_is_the_ratio_of_the_summed_samples():
    edges = np.array([0.0, 1.0])
    acc = ProfileAccumulator(edges, 1.0)
    for vx in ([1.0, 3.0], [2.0, 2.0]):
        acc.add([0.5, 0.5], vx, [0, 0], [0, 0], [1.0, 1.0], [0.01, 0.01])
    res = acc.result()
    assert acc.samples == 2
    assert res["velocity_x"][0] == pytest.approx(2.0)
    # sample 1: |dv|^2 = 1 each; sample 2: 0 -> sum K = 2, sum M = 4
    assert res["temperature"][0] == pytest.approx(2.0 / (2 * 4.0))
    assert res["solid_fraction"][0] == pytest.approx(2 * math.pi * 1e-4)


def test_profile_cadence_and_what_a_run_writes_in_memory():
    s = load("demo", grains__count=60, time__t_end=0.02, output__profile_every=0.002,
             output__profile_window=0.01, output__progress=False)
    sim = Simulation(s, MPI.COMM_SELF)
    prof = Profiles(sim)
    sim.add_recorder(prof)
    sim.run()
    steps = [w[0] for w in prof.written]
    # window ends: first step at or after 0.01 s and 0.02 s (the end of the run)
    assert steps == [math.ceil(0.01 / sim.dt - 1e-9), math.ceil(0.02 / sim.dt - 1e-9)]
    assert [w[2]["samples"] for w in prof.written] == [5, 5]
    phi = prof.written[-1][2]["solid_fraction"]
    total = 60 * math.pi * s["grains.radius"] ** 2
    h = 1.0 / s["output.profile_bins"]
    # every grain is inside the walls here, so the area sums to the grains' area
    assert phi.sum() * h == pytest.approx(total, rel=1e-6)


def test_profiles_need_a_cell():
    s = load("normal_impact", output__profiles=True)
    sim = Simulation(s, MPI.COMM_SELF)
    with pytest.raises(SceneError, match="output.profiles needs a cell"):
        Profiles(sim)
