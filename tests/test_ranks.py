"""A rank count the strips cannot take (a strip thinner than the halo reach: the interaction
range plus the Verlet skin) is refused before the run on every rank, naming the largest count
that works, and that count runs (docs/model.md §6)."""
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pdcdem.parallel.strips import Box, DecompositionError, Strips, largest_strip_count

from helpers import FakeComm

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("boundary", ["walls", "lees_edwards"])
def test_the_largest_count_is_taken_and_one_more_is_refused(boundary):
    """Over random cells and reaches (also heights that are whole multiples of the reach, where
    the rounding of the edges decides), the named count is the largest that Strips builds."""
    rng = np.random.default_rng(7)
    cells = [(1.0, 0.25), (1.0, 0.1), (0.6, 0.15), (3.0, 0.3)] + [
        (float(h), float(r)) for h, r in zip(rng.uniform(0.1, 5.0, 60), rng.uniform(0.01, 0.3, 60))]
    for height, reach in cells:
        box = Box(1.0, height, True, boundary)
        most = largest_strip_count(0.0, height, reach)
        assert most == max(1, int(height / reach)) or most == int(height / reach) - 1, (height, reach, most)
        for rank in range(most):
            Strips(FakeComm(rank, most), box, reach)
        if height / reach < 1.0:
            assert most == 1  # one rank takes any cell: no neighbour strip
            continue
        with pytest.raises(DecompositionError, match=rf"use at most {most} ranks? for this cell"):
            Strips(FakeComm(0, most + 1), box, reach)


def test_open_y_counts_the_inner_strips_only():
    """Open y (impacts): the end strips reach to infinity, so 2 ranks always fit, and more
    only while the inner strips of the grains' extent are as high as the reach."""
    box = Box(np.inf, np.inf, False, "none")
    extent = (-0.05, 0.25)  # 0.3 m of y, reach 0.095: 3 strips of 0.1 m, 4 of 0.075 m
    assert largest_strip_count(*extent, 0.095, open_ends=True) == 3
    Strips(FakeComm(0, 3), box, 0.095, extent)
    with pytest.raises(DecompositionError, match="use at most 3 ranks for this cell"):
        Strips(FakeComm(0, 4), box, 0.095, extent)
    assert largest_strip_count(0.0, 0.05, 0.1, open_ends=True) == 2
    Strips(FakeComm(1, 2), box, 0.1, (0.0, 0.05))
    with pytest.raises(DecompositionError, match="use at most 2 ranks"):
        Strips(FakeComm(1, 3), box, 0.1, (0.0, 0.05))


def test_edges_squeezed_under_a_falling_wall_name_the_count_for_the_height_left():
    """A load balance under a top wall that came down: the count named is for the cell the
    wall left (edges[-1] is the wall), not for domain.length_y."""
    s = Strips(FakeComm(0, 4), Box(1.0, 1.0, True, "walls"), 0.1)
    with pytest.raises(DecompositionError, match=r"use at most 3 ranks for this cell \(0\.35 m of y\)"):
        s.set_edges([0.0, 0.1, 0.2, 0.3, 0.35])


def _launcher():
    recorded = Path(sys.prefix) / "pdcdem-mpiexec"
    if not recorded.is_file():
        pytest.skip("no recorded MPI launcher (./run setup writes .venv/pdcdem-mpiexec)")
    return shlex.split(recorded.read_text().strip())


def _run(ranks, out, *keys):
    args = ["run", "shear_cell", "-o", str(out), "--set", "scene.method=dem", "--set", "domain.length_y=0.13",
            "--set", "grains.count=40", "--set", "time.t_end=0.005", "--set", "output.progress=false"]
    for k in keys:
        args += ["--set", k]
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    return subprocess.run([*_launcher(), "-n", str(ranks), sys.executable, "-m", "pdcdem", *args], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=300)


def test_cli_refuses_three_ranks_for_a_cell_of_two_strips_on_every_rank(tmp_path):
    """shear_cell (DEM) 0.13 m high: strips of 0.065 m take the halo reach 0.046 m (2 R + the
    0.006 m skin), strips of 0.043 m do not. On 3 ranks: exit 2, the same message
    on each rank, no output folder; on the 2 ranks it names, the run goes."""
    out = tmp_path / "three"
    p = _run(3, out)
    assert p.returncode == 2, p.stdout + p.stderr
    errors = [line for line in p.stderr.splitlines() if "error:" in line]
    assert sorted(line.split(":")[0] for line in errors) == [f"pdcdem (rank {r}/3)" for r in range(3)], p.stderr
    for line in errors:
        assert "3 strips: strip 0 is 0.04333 m high, less than the interaction range 0.046 m" in line, line
        assert "use at most 2 ranks for this cell (0.13 m of y)" in line and "neighbours.skin" in line, line
    assert not out.exists()  # refused before anything was written
    # a smaller skin lets 3 strips fit: the message's other fix works too
    assert _run(3, tmp_path / "skin", "neighbours.skin=0.001").returncode == 0
    p = _run(2, tmp_path / "two")
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "two" / "shear_cell.h5").is_file()
