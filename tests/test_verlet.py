"""Verlet neighbour lists (neighbours.skin): the lists and the halo are kept over many steps,
yet hold every pair within reach at every step, give the forces of fresh lists to the bit,
and a run that keeps them takes the same steps as one rebuilding every step; a restart from a
checkpoint taken between builds continues the uninterrupted run."""
import math

import numpy as np
import pytest
from helpers import load, run_impact, used_slots
from mpi4py import MPI
from output_helpers import SHEAR, assert_same_datasets, run

from pdcdem.io.checkpoint import read_checkpoint
from pdcdem.operations.neighbours import pair_lists
from pdcdem.physics.bundles import ST_CONTACTS
from pdcdem.physics.neighbours import neighbour_lists
from pdcdem.simulation import Simulation

COMM = MPI.COMM_SELF
SMALL = dict(grains__count=120, domain__length_x=0.6, domain__length_y=0.6, initial__fluctuation=0.3,
             output__progress=False)
STATE = ("gid", "pos", "vel", "angle", "spin", "force", "torque", "h_n", "h_partner", "h_point", "h_xi", "h_w")


def missing_pairs(sim) -> list:
    """Pairs within interaction range (nearest periodic / Lees-Edwards image, brute force over
    all grains) that the assembled arrays do not hold as a copy within range of the grain."""
    g, asm, box = sim.grains, sim.asm, sim.box
    pos, r = g.pos, g.radius
    best = np.full((len(g), len(g)), np.inf)
    for j in (-1, 0, 1) if sim.strips.ring else (0,):
        for k in (-1, 0, 1):
            dx = pos[None, :, 0] - pos[:, None, 0] + k * box.length_x + j * box.le_shift(sim.t)
            dx -= box.length_x * np.round(dx / box.length_x) if j else 0.0
            dy = pos[None, :, 1] - pos[:, None, 1] + j * box.length_y
            best = np.minimum(best, np.hypot(dx, dy))
    np.fill_diagonal(best, np.inf)
    reach = r[:, None] + r[None, :] + sim.margin
    missing = []
    for a, b in zip(*np.nonzero(best < reach)):
        rows = np.flatnonzero(asm.gid == g.gid[b])
        d = np.hypot(*(asm.pos[rows] - pos[a]).T)
        if not np.any(d < reach[a, b] + 1e-9):
            missing.append((int(g.gid[a]), int(g.gid[b])))
    return missing


def check_with_fresh_lists(sim):
    """Wrap compute_forces: each step's forces and springs are also computed with lists built
    afresh from the current positions (reach without skin), which must give the same bits."""
    real = sim.compute_forces
    seen = {"steps": 0, "bad": []}

    def checked(dt_hist):
        g = sim.grains
        before = [a.copy() for a in (g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w)]
        real(dt_hist)
        got = [a.copy() for a in (g.force, g.torque, g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w)]
        kept = sim.lists
        asm = sim.asm
        sim.lists = pair_lists(neighbour_lists(asm.pos, asm.radius, asm.gid, len(g), len(asm), sim.margin, sim.reach))
        assert len(sim.lists[1]) < len(kept[1])  # the skin really widened the kept lists
        g.set_history(before)
        real(dt_hist)
        sim.lists = kept
        want = (g.force, g.torque, g.h_n, g.h_partner, g.h_point, g.h_xi, g.h_w)
        got = got[:3] + [used_slots(got[2], a) for a in got[3:]]
        want = want[:3] + tuple(used_slots(want[2], a) for a in want[3:])
        if not all(np.array_equal(x, y) for x, y in zip(got, want)):
            seen["bad"].append(sim.step_count)
        seen["steps"] += 1

    sim.compute_forces = checked
    return seen


@pytest.mark.parametrize("name,method", [("shear_cell", "dem"), ("shear_cell", "dcdem"),
                                         ("lees_edwards_shear", "dem"), ("lees_edwards_shear", "dcdem")])
def test_kept_lists_hold_every_pair_and_give_the_forces_of_fresh_lists(name, method):
    # the step path, whose hooks see every step (the compiled loop's bits are the same:
    # tests/test_steploop.py)
    sim = Simulation(load(name, scene__method=method, **SMALL), COMM, compiled_loop=False)
    seen = check_with_fresh_lists(sim)
    missing, steps = [], 600
    for _ in range(steps):
        sim.run(1)
        missing += missing_pairs(sim)
    assert not missing, missing[:10]
    assert seen["steps"] == steps and not seen["bad"], seen["bad"][:10]
    assert sim.rebuilds <= steps / 5, sim.rebuilds  # reused: here every ~15 steps
    c = sim.strips.counters
    assert c["x_folds"] >= 2 and (name == "shear_cell" or c["le_folds"] >= 1), c
    assert sim.skin == pytest.approx(0.3 * 0.02)  # the default, 0.3 R_min


def sheared_lattice(nx=30, ny=30, rate=2.0, **keys):
    """A triangular lattice of R = 0.02 m disks at phi = 0.80 in a Lees-Edwards cell sheared at
    `rate` (issue 21's dense cell, smaller), with 0.05 m/s of seeded noise."""
    from pdcdem.simulation import InitialState
    r, phi = 0.02, 0.80
    a = r * math.sqrt(2 * math.pi / (math.sqrt(3) * phi))
    h = a * math.sqrt(3) / 2
    pos = np.array([[(i + 0.5 * (j % 2)) * a, (j + 0.5) * h] for j in range(ny) for i in range(nx)])
    vel = np.random.default_rng(1).normal(0.0, 0.05, pos.shape)
    vel[:, 0] += rate * (pos[:, 1] - 0.5 * ny * h)
    s = load("lees_edwards_shear", scene__method="dem", grains__radius=r, grains__count=len(pos),
             domain__length_x=nx * a, domain__length_y=ny * h, domain__shear_rate=rate, output__progress=False,
             **keys)
    return Simulation(s, COMM, initial=InitialState(pos, vel, np.full(len(pos), r)), compiled_loop=False)


def test_fast_shear_keeps_its_lists_in_sheared_coordinates():
    """Issue 21: sheared at 2 /s the flow carries the top and bottom rows past half the skin
    every few steps (and dX grows by 0.5 mm a step at the seam against a 6 mm skin), which
    rebuilt the lists every 5.9 steps; measured relative to the shear flow the lists last ~50
    steps, yet hold every pair within range at every step and give the forces of fresh lists."""
    sim = sheared_lattice()
    assert sim.box.le_velocity * sim.dt > 0.08 * sim.skin
    seen = check_with_fresh_lists(sim)
    missing, steps = [], 300
    for k in range(steps):
        sim.run(1)
        if k % 5 == 4 or sim.build_step == sim.step_count - 1:  # the brute force is O(N^2): every 5th step, and after each build
            missing += missing_pairs(sim)
    assert not missing, missing[:10]
    assert seen["steps"] == steps and not seen["bad"], seen["bad"][:10]
    print("steps per rebuild", steps / (sim.rebuilds - 1))
    assert sim.rebuilds - 1 <= steps / 25, sim.rebuilds
    assert sim.strips.counters["x_folds"] >= 1  # grains streamed across the x seam and were folded


def test_kept_lists_under_a_barostat_hold_every_pair():
    """A Lees-Edwards cell whose height follows a pressure (operations/barostat.py) while its
    loose pack collapses: the lists, kept across the rescales, hold every pair within range
    and give the forces of fresh lists."""
    # (the step path: the check wraps compute_forces, which the compiled loop does not call)
    sim = Simulation(load("dense_lees_edwards", output__profiles=False, output__progress=False), COMM,
                     compiled_loop=False)
    seen = check_with_fresh_lists(sim)
    missing, steps = [], 300
    for _ in range(steps):
        sim.run(1)
        missing += missing_pairs(sim)
    assert not missing, missing[:10]
    assert seen["steps"] == steps and not seen["bad"], seen["bad"][:10]
    assert sim.boundary.length_y < 0.3 - 1e-3 and sim.rebuilds > 2


def by_gid(sim, field):
    """A field of the owned grains in global-id order (the rows' order is the spatial sort's,
    which depends on the skin)."""
    g = sim.grains
    a = used_slots(g.h_n, getattr(g, field)) if field in ("h_partner", "h_point", "h_xi", "h_w") else getattr(g, field)
    return a[np.argsort(g.gid)]


@pytest.mark.parametrize("method", ["dem", "dcdem"])
@pytest.mark.parametrize("name", ["normal_impact", "oblique_impact"])
def test_kept_lists_give_the_bits_of_rebuilding_every_step(name, method):
    """Without seams to fold across (an impact in open space), keeping the lists must change
    nothing at all: the same trajectory, forces and springs as rebuilding every step."""
    kept, _ = run_impact(name, scene__method=method)
    every, _ = run_impact(name, scene__method=method, neighbours__skin=0.0)
    assert every.rebuilds == every.step_count + 1
    assert kept.rebuilds <= every.rebuilds / 20, kept.rebuilds
    # not the surface points: the kernels place them from position and angle for the grains
    # near enough to touch, and the others' hold whatever an earlier step (or build) left
    for f in STATE:
        assert np.array_equal(by_gid(kept, f), by_gid(every, f)), f


def test_shear_cell_before_any_fold_gives_the_bits_of_rebuilding_every_step():
    """In a sheared cell, until a grain crosses the x seam (folding changes round-off,
    x + L - L != x, and the run rebuilding every step folds earlier), kept lists change no bit."""
    s = load("shear_cell", scene__method="dem", **{**SMALL, "initial__fluctuation": 0.1}, scene__seed=2,
             initial__velocity="rest", domain__wall_velocity_bottom=-0.05, domain__wall_velocity_top=0.05)
    kept, every = Simulation(s, COMM), Simulation(s.with_values(neighbours__skin=0.0), COMM)
    contacts = 0
    while True:
        kept.run(1)
        every.run(1)
        if every.strips.counters["x_folds"]:
            break
        contacts += kept.stats[ST_CONTACTS]
        for f in STATE:
            assert np.array_equal(by_gid(kept, f), by_gid(every, f)), (f, kept.step_count)
    assert kept.step_count >= 200 and every.rebuilds == kept.step_count + 1
    assert 4 <= kept.rebuilds <= kept.step_count / 15, kept.rebuilds
    assert contacts > 100


def test_restart_between_builds_continues_the_uninterrupted_run(tmp_path):
    """A checkpoint taken between two builds: the restarted run rebuilds the halo and lists
    of the last build from the stored positions and keeps the rebuild schedule."""
    full = run(COMM, "shear_cell", SHEAR, out=tmp_path / "full")
    part = run(COMM, "shear_cell", SHEAR, out=tmp_path / "part", stop=(60, 0))
    ckpt = read_checkpoint(tmp_path / "part" / "shear_cell.checkpoint.h5")
    assert ckpt.build_step < ckpt.step == 61, (ckpt.build_step, ckpt.step)
    assert not np.array_equal(ckpt.grains["pos"], ckpt.grains["pos_ref"])
    again = run(COMM, "shear_cell", SHEAR, restart=ckpt.path)
    # the same builds after the stop as the uninterrupted run (and two of its own: at start-up and restore)
    assert again.sim.rebuilds - 2 == full.sim.rebuilds - part.sim.rebuilds
    assert_same_datasets(tmp_path / "full" / "shear_cell.checkpoint.h5", ckpt.path)
    assert math.isclose(again.sim.t, full.sim.t)


@pytest.mark.parametrize("integrator", ["velocity_verlet", "semi_implicit_euler"])
@pytest.mark.parametrize("name", ["shear_cell", "lees_edwards_shear"])
def test_the_guard_predicts_the_displacement_the_next_drift_gives(name, integrator):
    """The rebuild test reads the largest displacement since the build that the last guard
    predicted from the state it checked (so the test rides on the guard's reduction): it must
    be the very bits the drift then gives, at every step, builds and folds included."""
    from pdcdem.physics.neighbours import max_displacement
    # the step path, whose rebuild test is hooked (the compiled loop's bits are the same)
    sim = Simulation(load(name, scene__method="dem", time__integrator=integrator, **SMALL), COMM, compiled_loop=False)
    seen = []
    due = sim.neighbours.rebuild_due

    def checked():
        g = sim.grains
        seen.append((sim.neighbours.predicted_move, max_displacement(g.pos, g.pos_ref, len(g))))
        return due()

    sim.neighbours.rebuild_due = checked
    sim.run(300)
    assert len(seen) == 300 and sim.rebuilds >= 5
    assert all(predicted == actual for predicted, actual in seen), [s for s in seen if s[0] != s[1]][:3]
