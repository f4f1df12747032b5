"""Bad input on 2 ranks: the command line's named errors come out the same on both ranks,
with exit code 2 and no hang (issue 17). Run: mpiexec -n 2 python -m pytest -m mpi --with-mpi"""
import h5py
import pytest
from mpi4py import MPI

from pdcdem.__main__ import main
from pdcdem.io.lock import OutputLock

WORLD = MPI.COMM_WORLD


def _both(args, capsys):
    """main(args) on both ranks: (exit codes, each rank's error text after its prefix)."""
    rc = main(args)
    err = capsys.readouterr().err
    text = err.split("error: ", 1)[1].strip() if "error: " in err else err
    return WORLD.allgather(rc), WORLD.allgather(text)


def _shared(mpi_tmp_path, name):
    d = mpi_tmp_path / name
    if WORLD.rank == 0:
        d.mkdir(parents=True, exist_ok=True)
    WORLD.Barrier()
    return d


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("overrides, words", [
    (["initial.radii=[inf, 0.05]"], "'initial.radii'"),
    (["scene.name='../x'"], "'scene.name'"),
    (["time.t_end=1e300"], "time.t_end = 1e+300 s"),
])
def test_bad_scene_values_give_the_same_message_on_both_ranks(mpi_tmp_path, overrides, words, capsys):
    args = ["run", "oblique_impact", "-o", str(_shared(mpi_tmp_path, "out"))]
    for o in overrides:
        args += ["--set", o]
    rcs, texts = _both(args, capsys)
    assert rcs == [2, 2] and texts[0] == texts[1] and words in texts[0]
    assert "Traceback" not in texts[0]


@pytest.mark.mpi(min_size=2)
def test_output_in_use_or_with_earlier_results_is_refused_on_both_ranks(mpi_tmp_path, capsys):
    """Rank 0 alone looks at the folder and takes the lock; the other rank gets its verdict."""
    out = _shared(mpi_tmp_path, "out")
    args = ["run", "oblique_impact", "--set", "dcdem.points=30", "--set", "time.t_end=2e-4", "--set",
            "output.progress=false", "-o", str(out)]
    held = OutputLock(out / "oblique_impact.h5").acquire() if WORLD.rank == 0 else None  # another run
    rcs, texts = _both(args, capsys)
    assert rcs == [2, 2] and texts[0] == texts[1] and "is in use by another run" in texts[0]
    if held is not None:
        held.release()
    rcs, _ = _both(args, capsys)
    assert rcs == [0, 0]
    rcs, texts = _both(args, capsys)  # again, into the results it left
    assert rcs == [2, 2] and texts[0] == texts[1] and "holds the results of an earlier run" in texts[0]
    rcs, _ = _both(args + ["--overwrite"], capsys)
    assert rcs == [0, 0]


@pytest.mark.mpi(min_size=2)
def test_damaged_checkpoint_and_missing_snapshot_file_on_both_ranks(mpi_tmp_path, capsys):
    out = _shared(mpi_tmp_path, "run")
    base = ["run", "shear_cell", "--set", "time.t_end=0.01", "--set", "output.progress=false"]
    assert WORLD.allgather(main(base + ["-o", str(out)])) == [0, 0]
    ckpt, h5 = out / "shear_cell.checkpoint.h5", out / "shear_cell.h5"
    restart = ["run", "shear_cell", "--set", "time.t_end=0.02", "--set", "output.progress=false", "--restart",
               str(ckpt)]
    WORLD.Barrier()
    if WORLD.rank == 0:
        with h5py.File(ckpt, "a") as f:  # a grain far outside the cell, checksums intact
            pos = f["grains/pos_ref"][()]
            was = pos[3, 0]
            pos[3, 0] = 48_000.0
            f["grains/pos_ref"][...] = pos
    WORLD.Barrier()
    rcs, texts = _both(restart, capsys)
    assert rcs == [2, 2] and texts[0] == texts[1] and "grain 3 was at" in texts[0] and "outside the cell" in texts[0]
    WORLD.Barrier()
    if WORLD.rank == 0:
        h5.unlink()
        with h5py.File(ckpt, "a") as f:
            pos[3, 0] = was
            f["grains/pos_ref"][...] = pos
    WORLD.Barrier()
    rcs, texts = _both(restart, capsys)
    assert rcs == [2, 2] and texts[0] == texts[1] and "--new-snapshots" in texts[0]
