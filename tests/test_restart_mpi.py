"""Restart on 2 ranks: a run stopped mid-way (asked by one rank, as a SIGTERM to one rank
would) and restarted from its checkpoint ends in the same state, with the same snapshots and
profiles, as the uninterrupted run; a checkpoint of 2 ranks continues on 1 rank; a bad
restart file stops every rank with the same clear error."""
import numpy as np
import pytest
from mpi4py import MPI

from output_helpers import SHEAR, WRITERS, assert_same_datasets, datasets, run
from pdcdem.io import collective
from pdcdem.io.checkpoint import CheckpointError, read_checkpoint

WORLD = MPI.COMM_WORLD
STOP = 57  # asked after step 57, so the stop is at step 58: mid-window, between snapshots


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("writer", WRITERS)
def test_restart_on_two_ranks_gives_the_uninterrupted_run(mpi_tmp_path, writer, monkeypatch):
    monkeypatch.setenv(collective.ENV, writer)
    tmp = mpi_tmp_path / writer
    full = run(WORLD, "shear_cell", SHEAR, out=tmp / "full")
    part = run(WORLD, "shear_cell", SHEAR, out=tmp / "part", stop=(STOP, 1))
    assert WORLD.allgather(part.sim.step_count) == [STOP + 1] * 2
    ckpt = tmp / "part" / "shear_cell.checkpoint.h5"
    again = run(WORLD, "shear_cell", SHEAR, restart=ckpt)
    assert again.sim.step_count == full.sim.step_count
    # the histories travelled through the checkpoint: some springs were alive at the stop
    assert read_checkpoint(ckpt).grains["h_n"].sum() > 0
    WORLD.Barrier()
    if WORLD.rank == 0:
        assert_same_datasets(tmp / "full" / "shear_cell.checkpoint.h5", ckpt)
        a, b = datasets(tmp / "full" / "shear_cell.h5"), datasets(tmp / "part" / "shear_cell.h5")
        extra = np.flatnonzero(b["particles/grains/position/step"] == STOP + 1)  # the stop's own frame
        assert len(extra) == 1
        assert sorted(a) == sorted(b)
        for name in a:
            if name.startswith("particles/grains/") and not name.endswith("edges"):
                assert np.array_equal(np.delete(b[name], extra, axis=0), a[name]), name
            else:
                assert np.array_equal(a[name], b[name], equal_nan=True), name
    WORLD.Barrier()


@pytest.mark.mpi(min_size=2)
def test_checkpoint_of_two_ranks_continues_on_one(mpi_tmp_path, monkeypatch):
    """Grains are redistributed by position on restart, so the rank count may change (here 2
    -> 1, mpio writer: the virtual writer's part files fix the rank count)."""
    if "mpio" not in WRITERS:
        pytest.skip("needs h5py with MPI")
    monkeypatch.setenv(collective.ENV, "mpio")
    full = run(WORLD, "shear_cell", SHEAR, out=mpi_tmp_path / "full")
    run(WORLD, "shear_cell", SHEAR, out=mpi_tmp_path / "part", stop=(STOP, 0))
    ckpt = mpi_tmp_path / "part" / "shear_cell.checkpoint.h5"
    if WORLD.rank == 0:
        again = run(MPI.COMM_SELF, "shear_cell", SHEAR, restart=ckpt)
        assert again.sim.step_count == full.sim.step_count
        assert_same_datasets(mpi_tmp_path / "full" / "shear_cell.checkpoint.h5", ckpt, skip=())
    WORLD.Barrier()


@pytest.mark.mpi(min_size=2)
def test_bad_restart_file_stops_every_rank_with_the_same_error(mpi_tmp_path):
    bad = mpi_tmp_path / "bad.checkpoint.h5"
    if WORLD.rank == 0:
        bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)  # an HDF5 signature and nothing else
    WORLD.Barrier()
    with pytest.raises(CheckpointError) as err:
        run(WORLD, "shear_cell", SHEAR, restart=bad)
    messages = WORLD.allgather(str(err.value))
    assert messages[0] == messages[1] and "truncated or corrupt" in messages[0]
