"""Strip geometry without MPI partners: refusal of thin strips, balanced edges, the
Lees-Edwards seam arithmetic, halo rows and images on one rank (docs/model.md §6)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from pdcdem.parallel.rows import STATE_WIDTH, pack_state, strip_of, x_images
from pdcdem.parallel.strips import Box, DecompositionError, Strips, balanced_edges
from pdcdem.state import Grains, Halo

from helpers import FakeComm

ROOT = Path(__file__).resolve().parents[1]


WALLS = Box(1.0, 1.0, True, "walls")
LE = Box(1.0, 1.0, True, "lees_edwards", shear_rate=2.0)


def test_strips_narrower_than_interaction_range_are_refused():
    reach = 0.0414
    Strips(FakeComm(0, 24), WALLS, reach)  # 24 strips of 0.0417 m: just enough
    with pytest.raises(DecompositionError, match=r"less than the interaction range 0\.0414 m.*at most 24"):
        Strips(FakeComm(0, 25), WALLS, reach)
    with pytest.raises(DecompositionError, match="interaction range"):
        Strips(FakeComm(1, 2), Box(1.0, 0.07, True, "lees_edwards"), reach)


def test_moved_edges_are_refused_when_too_close():
    s = Strips(FakeComm(0, 3), WALLS, 0.1)
    with pytest.raises(DecompositionError, match="strip 1 is 0.05 m high"):
        s.set_edges([0.0, 0.4, 0.45, 1.0])


def test_cell_not_longer_than_twice_the_range_is_refused():
    with pytest.raises(DecompositionError, match="length_x"):
        Strips(FakeComm(0, 1), Box(0.08, 1.0, True, "walls"), 0.0414)


def test_owner_of_heights():
    s = Strips(FakeComm(0, 4), WALLS, 0.1)
    y = np.array([0.0, 0.2499, 0.25, 0.6, 0.9999, 1.0])
    assert s.owner(y).tolist() == [0, 0, 1, 2, 3, 3]


@pytest.mark.parametrize("n_strips", [1, 2, 3, 8])
def test_strip_of_is_the_clipped_searchsorted(n_strips):
    """The bisection owner is numpy's searchsorted(edges, y, "right") - 1 clipped to the strips,
    on the edges themselves, outside them, at +-inf, and for NaN (after every edge)."""
    rng = np.random.default_rng(n_strips)
    edges = np.sort(rng.random(n_strips + 1))
    if n_strips > 1:
        edges[0], edges[-1] = -np.inf, np.inf  # as Strips.set_edges makes them
    y = np.concatenate([rng.random(500) * 1.4 - 0.2, edges, [np.nan, np.inf, -np.inf, 0.0, -0.0]])
    want = np.clip(np.searchsorted(edges, y, side="right") - 1, 0, n_strips - 1)
    assert np.array_equal(strip_of(y, edges), want)
    assert np.array_equal(strip_of(np.c_[y, y][:, 1], edges), want)  # a strided column, as owner() gets


def test_balanced_edges_split_work_evenly():
    work = np.ones(100)
    assert np.allclose(balanced_edges(work, 0.0, 1.0, 4, 0.05), [0.0, 0.25, 0.5, 0.75, 1.0])
    work = np.zeros(100)
    work[:10] = 1.0  # all the work in the bottom tenth
    e = balanced_edges(work, 0.0, 1.0, 2, 0.05)
    assert e[1] == pytest.approx(0.05, rel=1e-6)
    e = balanced_edges(work, 0.0, 1.0, 2, 0.2)  # ... but a strip may not be thinner than 0.2
    assert e[1] == pytest.approx(0.2, rel=1e-6)
    work[:] = 0.0
    work[-3:] = 5.0  # all at the top: three strips squeezed against it, each >= 0.1
    e = balanced_edges(work, 0.0, 1.0, 3, 0.1)
    assert np.all(np.diff(e) >= 0.1) and e[0] == 0.0 and e[-1] == 1.0
    assert e[2] == pytest.approx(0.9, rel=1e-6)
    assert np.allclose(balanced_edges(np.zeros(50), 0.0, 1.0, 2, 0.1), [0.0, 0.5, 1.0])  # no work: even


def test_lees_edwards_shift_is_modulo_the_length():
    assert LE.le_velocity == 2.0
    assert LE.le_shift(0.25) == pytest.approx(0.5)
    assert LE.le_shift(1.3) == pytest.approx(0.6)  # 2.6 mod 1


def _grains(pos, vel, n_points=8):
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    n = len(pos)
    g = Grains.create(pos, vel, np.full(n, 0.02), np.full(n, 1.5), np.full(n, 3e-4), n_points=n_points, slots=4)
    th = 2 * np.pi * np.arange(n_points) / n_points
    g.points[:] = pos[:, None, :] + 0.02 * np.stack([np.cos(th), np.sin(th)], axis=1)[None]
    return g


def test_seam_fold_shifts_position_and_velocity():
    """(Surface points are not state: the force kernels place them from position and angle
    after the build that folds.)"""
    s = Strips(MPI.COMM_SELF, LE, 0.05)
    g = _grains([[0.7, 1.01], [0.3, -0.02], [1.002, 0.5]], [[0.1, 0.2], [0.0, -0.1], [0.3, 0.0]])
    t = 0.15  # dX = 0.3, U = 2
    s.apply_box(g, t)
    # the first grain left at the top: one cell down, x - dX, vx - U
    assert g.pos[0] == pytest.approx([0.4, 0.01])
    assert g.vel[0] == pytest.approx([-1.9, 0.2])
    # the second left at the bottom: one cell up, x + dX, vx + U
    assert g.pos[1] == pytest.approx([0.6, 0.98])
    assert g.vel[1] == pytest.approx([2.0, -0.1])
    # the third crossed the x seam only
    assert g.pos[2] == pytest.approx([0.002, 0.5])
    assert s.counters["le_folds"] == 2 and s.counters["x_folds"] == 1
    assert s.le_momentum == pytest.approx(1.5 * (-2.0) + 1.5 * 2.0)


def test_folded_copies_are_the_fold_of_apply_box():
    """Snapshots write folded copies (grains fold only at list builds): the same bits as
    apply_box, leaving the grains and the counters alone."""
    s = Strips(MPI.COMM_SELF, LE, 0.05)
    g = _grains([[0.7, 1.01], [0.3, -0.02], [1.002, 0.5], [0.9, -0.001]], np.full((4, 2), 0.1))
    pos, vel = s.folded(g.pos, g.vel, 0.15)
    assert s.counters["le_folds"] == s.counters["x_folds"] == 0 and g.pos[0, 1] == 1.01
    s.apply_box(g, 0.15)
    assert pos.tobytes() == g.pos.tobytes() and vel.tobytes() == g.vel.tobytes()


def test_seam_fold_wraps_x_after_the_shift():
    s = Strips(MPI.COMM_SELF, LE, 0.05)
    g = _grains([[0.9, -0.001]], [[0.0, 0.0]])
    s.apply_box(g, 0.15)  # 0.9 + 0.3 = 1.2 -> 0.2
    assert g.pos[0] == pytest.approx([0.2, 0.999])


def _halo(s, g, t_build, t):
    """The halo of grains g built at t_build and refreshed at t, on one rank."""
    from pdcdem.state import Assembled
    plan, halo, ref = s.build_halo(g, t_build)
    asm = Assembled.around(g, halo)
    s.refresh_halo(plan, asm, t)
    n = len(g)
    return plan, ref, Halo(g.n_points, g.slots, gid=asm.gid[n:], pos=asm.pos[n:], vel=asm.vel[n:],
                           angle=asm.angle[n:], spin=asm.spin[n:], radius=asm.radius[n:], mass=asm.mass[n:])


def test_one_rank_ring_halo_holds_seam_and_x_images():
    reach = 0.05
    s = Strips(MPI.COMM_SELF, LE, reach)
    # near the bottom (and near x = 1), near the top, in the middle
    g = _grains([[0.98, 0.01], [0.5, 0.97], [0.5, 0.5]], [[0.1, 0.0], [0.0, 0.0], [0.0, 0.0]])
    t = 0.15
    _, ref, h = _halo(s, g, t, t)
    images = {(int(i), round(x, 9), round(y, 9)) for i, x, y in zip(h.gid, h.pos[:, 0], h.pos[:, 1])}
    expected = {
        (0, round(0.98 + 0.3 - 1.0, 9), 1.01),  # bottom grain seen one cell up, through the seam
        (1, round(0.5 - 0.3, 9), -0.03),         # top grain seen one cell down
        (0, round(0.98 - 1.0, 9), 0.01),         # periodic x image of the bottom grain
    }
    assert images == expected
    assert np.array_equal(ref, h.pos)  # at the build, the positions the lists are built from
    up = np.flatnonzero((h.gid == 0) & (h.pos[:, 1] > 1.0))[0]
    assert h.vel[up, 0] == pytest.approx(0.1 + 2.0)  # the velocity jump U of the image above
    down = np.flatnonzero(h.gid == 1)[0]
    assert h.vel[down, 0] == pytest.approx(-2.0)
    assert s.halo_seconds > 0


def test_seam_images_move_with_the_shift_between_builds():
    """Refreshed after the build, a Lees-Edwards copy follows its grain and the growing dX(t)
    continuously, keeping the x wrap chosen at the build (here past x = L), with the halo
    membership unchanged."""
    s = Strips(MPI.COMM_SELF, LE, 0.05)
    g = _grains([[0.98, 0.01], [0.5, 0.97]], [[0.1, 0.0], [0.0, 0.0]])
    plan, _, h0 = _halo(s, g, 0.15, 0.15)
    g.pos[0] += [0.001, -0.002]  # moved after the build: its copies follow
    from pdcdem.state import Assembled
    asm = Assembled.around(g, h0)
    s.refresh_halo(plan, asm, 0.16)  # dX = 2 x 0.16 = 0.32
    n = len(g)
    up = np.flatnonzero((asm.gid[n:] == 0) & (asm.pos[n:, 1] > 0.5))[0] + n
    assert asm.pos[up] == pytest.approx([0.981 + 0.32 - 1.0, 1.008])
    down = np.flatnonzero(asm.gid[n:] == 1)[0] + n
    assert asm.pos[down] == pytest.approx([0.5 - 0.32, -0.03])
    image = np.flatnonzero((asm.gid[n:] == 0) & (asm.pos[n:, 1] < 0.5))[0] + n
    assert asm.pos[image] == pytest.approx([0.981 - 1.0, 0.008])
    assert len(asm) - n == plan.n_halo == 3


def test_walls_one_rank_halo_is_x_images_only():
    s = Strips(MPI.COMM_SELF, WALLS, 0.05)
    g = _grains([[0.01, 0.01], [0.5, 0.97], [0.99, 0.5]], np.zeros((3, 2)))
    _, _, h = _halo(s, g, 0.0, 0.0)
    assert sorted(zip(h.gid.tolist(), np.round(h.pos[:, 0], 9).tolist())) == [(0, 1.01), (2, -0.01)]


def test_x_images_are_the_rows_near_the_seam_in_assembled_order():
    """x_images gives, for the owned rows and then the received ones, those within reach of
    x = 0 moved by +L, then those within reach of x = L moved by -L, each part in row order."""
    rng = np.random.default_rng(3)
    length, reach, n_own, n_got = 1.0, 0.1, 40, 15
    own = [np.arange(n_own), rng.random(n_own), rng.random(n_own), rng.random((n_own, 2))]
    got = [100 + np.arange(n_got), rng.random(n_got), rng.random(n_got), rng.random((n_got, 2))]
    src, shift, *images = x_images(*own, *got, length, reach)
    every = [np.concatenate([a, b]) for a, b in zip(own, got)]
    x = every[3][:, 0]
    want = np.concatenate([np.flatnonzero(x < reach), np.flatnonzero(x >= length - reach)])
    assert np.array_equal(src, want) and len(want) > 4
    assert np.array_equal(shift, np.where(x[want] < reach, length, -length))
    for got_field, field in zip(images[:3], every[:3]):
        assert np.array_equal(got_field, field[want])
    assert np.array_equal(images[3], every[3][want] + np.c_[shift, np.zeros(len(want))])


def test_state_rows_are_exact_copies():
    g = _grains([[0.3, 0.4], [0.6, 0.7]], [[-0.0, 1e-300], [3.0, -4.0]], n_points=5)
    g.angle[:], g.spin[:] = [0.1, -0.0], [2.0, 3.0]
    sel = np.array([1, 0])
    out = np.empty((2, STATE_WIDTH))
    pack_state(sel, np.zeros(2), g.pos, g.vel, g.angle, g.spin, out, 0.0, 0.0, 0.0, False)
    expect = np.hstack([g.pos[sel], g.vel[sel], g.angle[sel, None], g.spin[sel, None]])
    assert out.tobytes() == expect.tobytes()  # same bits, signs of zero included
    assert np.signbit(out[1, 2]) and np.signbit(out[0, 4])


def _launcher():
    recorded = ROOT / ".venv/pdcdem-mpiexec"
    if recorded.exists():
        return recorded.read_text().split()
    return [shutil.which("mpiexec")] if shutil.which("mpiexec") else None


@pytest.mark.skipif(_launcher() is None, reason="no MPI launcher")
@pytest.mark.parametrize("case", ["raise", "nan", "overlap"])
def test_failure_on_one_rank_ends_all_ranks(tmp_path, case):
    """Under mpiexec -n 2, a failure ends every rank promptly with a non-zero exit and a
    message naming the rank and the cause. raise/nan: an exception or a NaN velocity on rank 1
    only (the CLI's PDCDEM_TEST_FAULT, a simulation.TestFault; no scene input fails on a
    single rank); overlap: a real input (soft grains driven together) stopped by the
    collective guard."""
    args = ["run", "shear_cell", "--set", "scene.method=dem", "--set", "grains.count=60",
            "--set", "output.progress=false", "--set", "time.t_end=2.0", "-o", str(tmp_path / "out")]
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    if case == "overlap":
        args += ["--set", "contact.k_n=50", "--set", "time.dt=1e-3", "--set", "initial.fluctuation=1.0",
                 "--set", "guards.max_overlap_fraction=0.05"]
    else:
        env["PDCDEM_TEST_FAULT"] = f"1:20:{case}"
    p = subprocess.run([*_launcher(), "-n", "2", sys.executable, "-m", "pdcdem", *args], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=180)
    err = p.stderr
    assert p.returncode != 0, p.stdout + err
    if case == "raise":
        assert "pdcdem (rank 1/2): unexpected failure" in err, p.stdout + err
        assert "RuntimeError: test fault: fault injected at step 20" in err, p.stdout + err
        return
    assert p.returncode == 3, err
    for rank in (0, 1):  # the collective guard stops every rank with the same message
        assert f"pdcdem (rank {rank}/2): stopped:" in err, err
    if case == "nan":
        assert "step 20 " in err and "non-finite position, velocity or force on grain" in err, err
        assert "(rank 1)" in err, err
    else:
        assert "overlaps by" in err and "guards.max_overlap_fraction" in err, err
        assert "(rank " in err.split("overlaps by")[0], err


@pytest.mark.parametrize("n_leave, n_arrive", [(0, 0), (5, 0), (0, 7), (6, 6), (9, 3), (3, 9), (40, 40)])
def test_migration_in_place_keeps_every_row_and_moves_few(n_leave, n_arrive):
    """Grains.replaced: the kept rows and the arrivals, each with all its fields, whatever the
    counts (shrinking, growing, the same); growing again after a shrink reuses the memory."""
    rng = np.random.default_rng(n_leave * 100 + n_arrive)
    n, slots = 40, 4

    def rows(gid):
        k = len(gid)
        g = Grains.create(rng.random((k, 2)), rng.random((k, 2)), rng.random(k) + 1, rng.random(k) + 1,
                          rng.random(k) + 1, gid=gid, n_points=3, slots=slots)
        g.h_n[:] = rng.integers(0, slots + 1, k)
        g.h_partner[:] = rng.integers(0, 99, (k, slots))
        g.h_xi[:] = rng.random((k, slots))
        g.force[:] = rng.random((k, 2))
        return g

    g = rows(np.arange(n))
    before = {f: dict(zip(g.gid, getattr(g, f).copy())) for f in g.FIELDS if f != "points"}
    arrivals = rows(np.arange(n, n + n_arrive))
    leave = np.sort(rng.choice(n, n_leave, replace=False))
    h_xi = g.h_xi
    out = g.replaced(leave, arrivals, skip=("points",))
    kept = np.setdiff1d(np.arange(n), leave)
    assert sorted(out.gid) == sorted(np.r_[kept, np.arange(n, n + n_arrive)])
    assert out.points.shape == (len(out), 3, 2)
    for f, values in before.items():
        a = getattr(out, f)
        for row, gid in enumerate(out.gid):
            want = values[gid] if gid < n else getattr(arrivals, f)[gid - n]
            assert np.array_equal(a[row], want), (f, gid)
    if n_arrive <= n_leave:  # nothing grew: the same memory, only holes written
        assert np.shares_memory(out.h_xi, h_xi)
    shrunk = out.replaced(np.arange(len(out) - 5, len(out)), rows(np.zeros(0, np.int64)))
    grown = shrunk.replaced(np.zeros(0, np.int64), rows(np.arange(200, 205)))
    assert np.shares_memory(grown.h_xi, shrunk.h_xi) and len(grown) == len(out)


@pytest.mark.parametrize("box", [LE, Box(1.0, 1.0, False, "lees_edwards", shear_rate=2.0)])
def test_linked_build_gives_the_general_paths_arrays(box):
    """exchange_halo + assemble_linked (one kernel) make the halo plan, assembled rows and
    lists of build_halo + Assembled.around + neighbour_lists, to the bit (a one-rank ring:
    its seam links send to itself)."""
    from pdcdem.physics.neighbours import entry_owners, neighbour_lists
    from pdcdem.state import Assembled
    rng = np.random.default_rng(3)
    pos, vel = rng.uniform([0.0, 0.0], [1.0, 1.0], (300, 2)), rng.normal(0.0, 0.1, (300, 2))
    t, margin, cell = 0.15, 0.004, 0.05

    def grains():
        g = _grains(pos, vel)
        g.radius[:] = np.linspace(0.008, 0.012, 300)
        g.angle[:] = np.linspace(0.0, 1.0, 300)
        return g

    s = Strips(MPI.COMM_SELF, box, cell)
    g0 = grains()
    plan0, halo, ref = s.build_halo(g0, t)
    asm0 = Assembled.around(g0, halo)
    start0, index0 = neighbour_lists(np.concatenate([g0.pos_ref, ref]), asm0.radius, asm0.gid, len(g0), len(asm0),
                                     margin, cell)
    g1 = grains()
    plan1, received = s.exchange_halo(g1, t)
    asm1, (start1, index1, owner1) = s.assemble_linked(g1, plan1, received, margin, cell)
    assert len(asm0.gid) > len(g0) + 20  # seam copies and x images
    for f in ("gid", "pos", "vel", "angle", "spin", "radius", "mass"):
        assert getattr(asm0, f).tobytes() == getattr(asm1, f).tobytes(), f
        assert np.shares_memory(getattr(g1, f), getattr(asm1, f))
    assert start0.tobytes() == start1.tobytes() and index0.tobytes() == index1.tobytes()
    assert owner1.tobytes() == entry_owners(start0).tobytes()
    for f in ("image_src", "image_shift", "vel_jump"):
        assert getattr(plan0, f).tobytes() == getattr(plan1, f).tobytes(), f
    assert plan0.n_halo == plan1.n_halo and plan0.one_peer == plan1.one_peer
    s.refresh_halo(plan0, asm0, t + 0.01)
    s.refresh_halo(plan1, asm1, t + 0.01)
    assert asm0.pos.tobytes() == asm1.pos.tobytes() and asm0.vel.tobytes() == asm1.vel.tobytes()
