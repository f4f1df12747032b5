"""The compiled step loop (operations/steploop.py) gives the step path's bits: the same grains,
spring lists, contact statistics, wall reactions and energy books after the same steps, for
DEM and DCDEM, with walls and with Lees-Edwards, under both integrators; recorders still
record at their steps, the impact trace is kept, a guard's alarm stops both at the same step,
and the cases the loop does not take keep the step path."""
import numpy as np
import pytest
from helpers import load, used_slots
from mpi4py import MPI

import pdcdem
from pdcdem.recorders import ImpactRecorder
from pdcdem.recorders.base import Periodic, Recorder

COMM = MPI.COMM_SELF
# a small cell, shaken so that grains collide, rebuild their lists and touch the walls
SMALL = dict(grains__count=120, domain__length_x=0.6, domain__length_y=0.6, initial__fluctuation=0.3,
             output__progress=False)
STATE = ("gid", "pos", "vel", "angle", "spin", "force", "torque", "pos_ref", "contact_points")
HISTORY = ("h_partner", "h_point", "h_xi", "h_w")


class Positions(Recorder):
    """Every `every` steps: the step and a copy of the positions (a recorder the loop must stop for)."""

    def __init__(self, every):
        super().__init__(Periodic(every))
        self.seen = []

    def record(self, sim):
        self.seen.append((sim.step_count, sim.grains.pos.copy(), sim.stats.copy()))


def run_both(scene, steps, *recorders):
    """The same scene run with the compiled loop and without; returns both simulations."""
    sims = []
    for loop in (False, True):
        sim = pdcdem.Simulation(scene, COMM, compiled_loop=loop)
        for make in recorders:
            sim.add_recorder(make())
        sim.run(steps)
        sims.append(sim)
    return sims


def assert_same(a, b):
    ga, gb = a.grains, b.grains
    for f in STATE:
        x = getattr(ga, f) if f != "contact_points" else a.contact_points
        y = getattr(gb, f) if f != "contact_points" else b.contact_points
        assert x.shape == y.shape and np.array_equal(x, y), f
    assert np.array_equal(ga.h_n, gb.h_n)
    for f in HISTORY:
        assert np.array_equal(used_slots(ga.h_n, getattr(ga, f)), used_slots(gb.h_n, getattr(gb, f))), f
    assert a.step_count == b.step_count and a.t == b.t
    assert a.rebuilds == b.rebuilds
    assert np.array_equal(a.stats, b.stats)
    assert np.array_equal(a.wall_force, b.wall_force) and np.array_equal(a.wall_sum, b.wall_sum)
    assert np.array_equal(np.array(a.ledger.rows), np.array(b.ledger.rows))
    assert a.ledger.summary() == b.ledger.summary()
    if a.boundary is not None:  # the pressure wall's or the barostat's state, and the box
        assert a.boundary.state() == b.boundary.state() and a.box == b.box and a.strips.box == b.strips.box
        assert a.boundary.moved == b.boundary.moved
    if hasattr(a.boundary, "force"):  # the pressure wall's line and the walls' total force
        assert np.array_equal(a.boundary.force, b.boundary.force) and np.array_equal(a.walls, b.walls)
        assert a.strips.y_top == b.strips.y_top


# plane shear under a pressure-controlled top wall between rough walls, small: the wall falls
# onto the pack and the lists are rebuilt for its move as well as the grains'
PLANE = dict(grains__count=55, grains__radius=0.02, grains__distribution="monodisperse", domain__length_x=0.4,
             domain__length_y=0.38, domain__wall_roughness_radius=0.02, domain__wall_roughness_spacing=None,
             output__progress=False, output__profiles=False)

BARO = dict(grains__count=60, domain__length_x=0.3, domain__length_y=0.25, output__progress=False,
            output__profiles=False)

CASES = {
    "dem walls": ("shear_cell", dict(scene__method="dem", time__t_end=0.05)),
    "dem walls euler gravity": ("shear_cell", dict(scene__method="dem", time__integrator="semi_implicit_euler",
                                                   domain__gravity=[0.0, -9.81], time__t_end=10.0)),
    "dcdem walls": ("shear_cell", dict(dcdem__points=30, time__t_end=0.02)),
    "dcdem walls euler": ("shear_cell", dict(dcdem__points=30, time__t_end=10.0,
                                             time__integrator="semi_implicit_euler")),
    # fast shear: lists built by the sheared rebuild test, dX wrapping past L_x, grains folded
    # through the seam, all within the run
    "dem le": ("lees_edwards_shear", dict(scene__method="dem", domain__shear_rate=20.0)),
    "dem le euler": ("lees_edwards_shear", dict(scene__method="dem", domain__shear_rate=-20.0,
                                                time__integrator="semi_implicit_euler")),
    "dcdem le": ("lees_edwards_shear", dict(dcdem__points=30, domain__shear_rate=20.0,
                                            dcdem__candidate_radius="ds_plus_overlap")),
    "dcdem le euler": ("lees_edwards_shear", dict(dcdem__points=30, domain__shear_rate=20.0,
                                                  time__integrator="semi_implicit_euler")),
    "dem plane pressure rough": ("dense_plane_shear", PLANE),
    "dem plane pressure rough euler": ("dense_plane_shear", dict(PLANE, time__integrator="semi_implicit_euler")),
    "dcdem plane pressure rough": ("dense_plane_shear", dict(PLANE, scene__method="dcdem", dcdem__points=30)),
    "dem plane rough fixed top": ("dense_plane_shear", dict(PLANE, domain__top_wall="fixed",
                                                            domain__wall_pressure=None)),
    # the Lees-Edwards barostat: a loose pack collapsing to the target pressure, its box (and
    # the seam's shift) new at every step
    "dem barostat": ("dense_lees_edwards", BARO),
    "dcdem barostat": ("dense_lees_edwards", dict(BARO, scene__method="dcdem", dcdem__points=30,
                                                  dcdem__candidate_radius="ds_plus_overlap")),
}


@pytest.mark.parametrize("case", CASES)
def test_loop_gives_the_step_paths_bits(case):
    name, keys = CASES[case]
    scene = load(name, **(keys if name.startswith("dense_") else dict(SMALL, **keys)))
    steps = 150 if scene.is_dcdem and scene["domain.y_boundary"] != "lees_edwards" else 300
    if name == "dense_plane_shear":  # (to the wall's landing on the pack)
        steps = 1200
    a, b = run_both(scene, steps, lambda: Positions(37))
    assert a.loop.steps == 0 and b.loop.why_not is None
    assert b.loop.steps > steps // 2  # most steps went through the loop
    assert b.rebuilds > 1  # and it stopped for list builds
    # one rank alone (DEM or DCDEM): the loop made the builds itself; else Python made them all
    assert (b.loop.builds > 0) == b.strips.alone
    if name == "dense_plane_shear" and b.boundary.pressure:  # the wall fell onto the pack and moved the lists
        assert b.boundary.y < scene["domain.length_y"] - 0.01 and b.boundary.force[1, 1] != 0.0
    if scene["domain.barostat_pressure"] is not None:  # the cell's height moved
        assert b.boundary.length_y != scene["domain.length_y"] and b.box.length_y == b.boundary.length_y
    elif scene["domain.y_boundary"] == "lees_edwards":
        folds = [s.strips.counters["le_folds"] for s in (a, b)]
        assert folds[0] == folds[1] > 0 and np.array_equal(a.strips.seam_energy, b.strips.seam_energy)
        assert abs(scene["domain.shear_rate"]) * b.box.length_y * b.t > b.box.length_x  # dX wrapped
    assert_same(a, b)
    pa, pb = (s.recorders[1].seen for s in (a, b))
    assert [k for k, _, _ in pa] == [k for k, _, _ in pb] == list(range(37, steps + 1, 37))
    for (_, xa, sa), (_, xb, sb) in zip(pa, pb):
        assert np.array_equal(xa, xb) and np.array_equal(sa, sb)


def test_loop_builds_around_a_sort():
    """Past SORT_EVERY steps the loop returns for the build that sorts (Python's) and makes the
    builds before and after it itself, DEM and DCDEM (its new surfaces); in an open cell
    (dem_steps, dcdem_steps: no walls) too."""
    from pdcdem.operations.neighbours import SORT_EVERY
    for name, keys, steps in (("shear_cell", dict(SMALL, scene__method="dem"), SORT_EVERY + 300),
                              ("shear_cell", dict(SMALL, dcdem__points=30), SORT_EVERY + 300),
                              ("oblique_impact", dict(scene__method="dem", output__progress=False), 3000),
                              ("oblique_impact", dict(scene__method="dcdem", output__progress=False), 3000)):
        a, b = run_both(load(name, **keys), steps)
        assert b.loop.builds > 0 and b.loop.builds < b.rebuilds - 1  # (the first build is the start's)
        assert a.neighbours.sorted_at == b.neighbours.sorted_at and a.neighbours.build_step == b.neighbours.build_step
        if steps > SORT_EVERY:
            assert b.neighbours.sorted_at > 0
        assert a.strips.counters == b.strips.counters
        assert_same(a, b)
        assert a.neighbours.balanced_at == b.neighbours.balanced_at


def test_ledger_rows_every_step():
    """A run shorter than the ledger's max_rows keeps a row every step: the loop takes them all."""
    scene = load("shear_cell", **SMALL, scene__method="dem", time__t_end=0.03)
    a, b = run_both(scene, None)
    assert len(a.ledger.rows) == a.n_steps + 1 and b.loop.steps > a.n_steps // 2
    assert_same(a, b)


def test_impact_trace_and_surface_forces():
    """The impact recorder's rows of every step and the surface forces at surface_force_time (a
    step the loop leaves to the step path) are the step path's."""
    scene = load("normal_impact", time__t_end=4.5e-3)
    a, b = run_both(scene, None, lambda: ImpactRecorder(scene["output.surface_force_time"]))
    assert b.loop.steps > a.n_steps // 2
    assert_same(a, b)
    ra, rb = a.recorders[1], b.recorders[1]
    assert len(ra.rows) == len(rb.rows) == a.n_steps + 1
    for (ta, xa), (tb, xb) in zip(ra.rows, rb.rows):
        assert ta == tb and np.array_equal(xa, xb)
    assert ra.surface is not None and ra.surface["time"] == rb.surface["time"]
    for k in ("normal_force", "tangential_force", "alpha"):
        assert np.array_equal(ra.surface[k], rb.surface[k])


def test_guard_alarm_stops_at_the_same_step():
    """An overlap beyond the guard's limit raises at the same step with the same message."""
    scene = load("shear_cell", **SMALL, scene__method="dem", guards__max_overlap_fraction=0.002)
    messages = []
    for loop in (False, True):
        sim = pdcdem.Simulation(scene, COMM, compiled_loop=loop)
        with pytest.raises(pdcdem.SimulationError) as err:
            sim.run(3000)
        messages.append((str(err.value), sim.step_count, len(sim.ledger.rows)))
        if loop:
            assert sim.loop.steps > 0
    assert messages[0] == messages[1]
    assert "overlaps by" in messages[0][0]


def test_stop_request_ends_both_after_one_step():
    scene = load("shear_cell", **SMALL, scene__method="dem")
    counts = []
    for loop in (False, True):
        sim = pdcdem.Simulation(scene, COMM, compiled_loop=loop)
        sim.run(5)
        sim.request_stop()
        sim.run(100)
        counts.append((sim.step_count, sim.stop_requested, np.array(sim.ledger.rows)))
    assert counts[0][0] == counts[1][0] == 6 and counts[0][1] and counts[1][1]
    assert np.array_equal(counts[0][2], counts[1][2])


def test_step_path_cases():
    """Cases the loop does not take say why; a recorder due every step keeps the step path."""
    fault = pdcdem.TestFault(0, 10**6, "nan")
    sim = pdcdem.Simulation(load("shear_cell", **SMALL, scene__method="dem"), COMM, fault=fault)
    assert "fault" in sim.loop.why_not
    assert pdcdem.Simulation(load("dense_plane_shear", **PLANE), COMM).loop.why_not is None  # walls in the loop
    assert pdcdem.Simulation(load("dense_lees_edwards", **BARO), COMM).loop.why_not is None  # and the barostat
    le = pdcdem.Simulation(load("lees_edwards_shear", **SMALL, scene__method="dem"), COMM)
    assert le.loop.why_not is None  # Lees-Edwards runs in the loop, its rebuild test in sheared coordinates
    sim = pdcdem.Simulation(load("shear_cell", **SMALL, scene__method="dem"), COMM)
    sim.add_recorder(Positions(1))
    sim.run(20)
    assert sim.loop.steps == 0 and sim.step_count == 20
