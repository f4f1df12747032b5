"""Output on 2 ranks: the files of a 1-rank and a 2-rank run are equal dataset by dataset
(snapshots, profiles, checkpoint), for both writers; empty ranks take part in every output
and in a stop without deadlock. Run: mpiexec -n 2 python -m pytest tests -m mpi --with-mpi"""
import numpy as np
import pytest
from mpi4py import MPI

from output_helpers import SHEAR, WRITERS, assert_same_datasets, datasets, run
from pdcdem.io import collective
from pdcdem.io.h5md import Output
from pdcdem.parallel.strips import Box, Strips

WORLD = MPI.COMM_WORLD


def _one_and_two_ranks(tmp, scene, overrides, writer, monkeypatch, stop=None):
    """The same scene on rank 0 alone (COMM_SELF) and on both ranks; returns both folders."""
    monkeypatch.setenv(collective.ENV, writer)
    if WORLD.rank == 0:
        run(MPI.COMM_SELF, scene, overrides, out=tmp / "one", stop=None if stop is None else (stop[0], 0))
    WORLD.Barrier()
    r = run(WORLD, scene, overrides, out=tmp / "two", stop=stop)
    WORLD.Barrier()
    return tmp / "one", tmp / "two", r


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("writer", WRITERS)
def test_one_and_two_ranks_write_equal_files(mpi_tmp_path, writer, monkeypatch):
    one, two, r = _one_and_two_ranks(mpi_tmp_path / writer, "shear_cell", SHEAR, writer, monkeypatch)
    assert r.sim.strips.size == 2 and len(r.sim.grains) > 0
    if WORLD.rank == 0:
        for name in ("shear_cell.h5", "shear_cell.checkpoint.h5"):
            assert_same_datasets(one / name, two / name)
        d = datasets(two / "shear_cell.h5")
        assert d["particles/grains/position/value"].shape == (4, 357, 2)
        assert d["observables/profiles/velocity_x/value"].shape == (3, 25)
        assert (two / "shear_cell.xmf").read_text() == (one / "shear_cell.xmf").read_text()
    WORLD.Barrier()


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("writer", WRITERS)
def test_a_rank_with_no_rows_takes_part(mpi_tmp_path, writer):
    """One grain in all: the second rank has no grain and no id block, yet opens, resizes and
    writes (an empty selection) with the other, and the file holds the one grain."""
    strips = Strips(WORLD, Box(1.0, 1.0, True, "walls"), 0.1)
    mine = WORLD.rank == 0
    fields = {"gid": np.arange(1 if mine else 0), "pos": np.full((int(mine), 2), 0.25),
              "vel": np.ones((int(mine), 2)), "angle": np.zeros(int(mine)), "spin": np.full(int(mine), 3.0),
              "radius": np.full(int(mine), 0.1)}
    path = mpi_tmp_path / f"one_{writer}.h5"
    out = Output(path, strips, WORLD, 1, {"scene_name": "one grain"}, Box(1.0, 1.0, True, "walls"), writer)
    for step in range(3):
        out.snapshot(step, 0.1 * step, fields)
    if WORLD.rank == 0:
        d = datasets(path)
        assert d["particles/grains/position/value"].shape == (3, 1, 2)
        assert (d["particles/grains/spin/value"] == 3.0).all() and list(d["particles/grains/position/step"]) == [0, 1, 2]
    WORLD.Barrier()


@pytest.mark.mpi(min_size=2)
def test_empty_strip_outputs_and_stops_with_the_others(mpi_tmp_path, monkeypatch):
    """A head-on impact puts both grains in one strip: the other rank owns nothing. Snapshots
    every few steps and a stop asked for by the empty rank alone: both ranks stop at the same
    step, and the files equal those of a 1-rank run stopped the same way."""
    overrides = ["output.snapshot_every=2e-4", "time.t_end=4e-3", "output.impact=false", "dcdem.points=30"]
    one, two, r = _one_and_two_ranks(mpi_tmp_path, "normal_impact", overrides, WRITERS[-1], monkeypatch,
                                     stop=(15, 0))
    owned = WORLD.allgather(len(r.sim.grains))
    assert owned == [0, 2]  # rank 0, which asks for the stop, owns no grain
    steps = WORLD.allgather(r.sim.step_count)
    assert steps == [16, 16] and r.sim.stop_requested
    if WORLD.rank == 0:
        for name in ("normal_impact.h5", "normal_impact.checkpoint.h5"):
            assert_same_datasets(one / name, two / name)
    WORLD.Barrier()
