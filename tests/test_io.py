"""HDF5 output on one rank: the H5MD layout, both writers, the XDMF side file, checkpoints
(and the clear errors of a bad one), restart, SIGTERM, and the plots."""
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from output_helpers import SHEAR, WRITERS, assert_same_datasets, datasets, run
from pdcdem.io import collective
from pdcdem.io.checkpoint import CheckpointError, read_checkpoint
from pdcdem.io.xdmf import ATTRIBUTES

ROOT = Path(__file__).resolve().parents[1]
COMM = MPI.COMM_SELF


@pytest.fixture(scope="module")
def shear_files(tmp_path_factory):
    """The short shear cell on one rank, once per writer."""
    out = {}
    for writer in WRITERS:
        d = tmp_path_factory.mktemp(writer)
        with pytest.MonkeyPatch.context() as mp:
            r = run(COMM, "shear_cell", SHEAR, out=d, writer=writer, monkeypatch=mp)
        out[writer] = (d / "shear_cell.h5", r)
    return out


@pytest.mark.parametrize("writer", WRITERS)
def test_snapshot_file_has_the_h5md_layout(shear_files, writer):
    path, r = shear_files[writer]
    n = r.output.n_grains
    with h5py.File(path, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "pdcdem"
        par = f["parameters"].attrs
        assert 'name = "shear_cell"' in par["scene_toml"] and par["writer"] == writer and par["dt"] == r.sim.dt
        box = f["particles/grains/box"]
        assert box.attrs["dimension"] == 2 and [b.decode() for b in box.attrs["boundary"]] == ["periodic", "none"]
        assert list(box["edges"][()]) == [1.0, 1.0]
        g = f["particles/grains"]
        steps = g["position/step"][()]
        assert list(steps) == [s for s, _ in r.output.frames] and steps[0] == 0 and steps[-1] == r.sim.step_count
        assert len(steps) == 4  # t = 0, 0.01, 0.02, 0.03
        for name, shape in (("id", ()), ("position", (2,)), ("velocity", (2,)), ("angle", ()), ("spin", ()),
                            ("radius", ())):
            assert g[f"{name}/value"].shape == (len(steps), n) + shape
            assert g[f"{name}/step"] == g["position/step"] and g[f"{name}/time"] == g["position/time"]  # links
        assert (g["id/value"][()] == np.arange(n)).all()  # id order, every frame
        assert g["velocity/value"].attrs["unit"] == "m s-1" and g["position/time"].attrs["unit"] == "s"
        assert g["position/value"].is_virtual == (writer == "virtual")
    # the last frame is the state the run ended with
    last = r.sim.global_rows(("gid", "pos", "vel", "spin"))
    with h5py.File(path, "r") as f:
        assert np.array_equal(f["particles/grains/position/value"][-1], last["pos"])
        assert np.array_equal(f["particles/grains/spin/value"][-1], last["spin"])


def test_both_writers_write_the_same_datasets(shear_files):
    if len(WRITERS) < 2:
        pytest.skip("h5py has no MPI here: only the virtual writer")
    assert_same_datasets(shear_files["virtual"][0], shear_files["mpio"][0])
    for p in ("virtual", "mpio"):
        assert shear_files[p][0].with_name("shear_cell.checkpoint.h5").exists()
    assert_same_datasets(*(shear_files[p][0].with_name("shear_cell.checkpoint.h5") for p in ("virtual", "mpio")))


def test_virtual_file_reads_from_anywhere_with_plain_h5py(shear_files, tmp_path):
    """The virtual datasets name their part files relative to the main file: copy the folder,
    read the copy from another working directory."""
    path, _ = shear_files["virtual"]
    import shutil
    copy = tmp_path / "moved"
    shutil.copytree(path.parent, copy)
    here = os.getcwd()
    try:
        os.chdir(tmp_path)
        assert_same_datasets(path, copy / path.name)
    finally:
        os.chdir(here)


def test_profiles_are_written_per_window(shear_files):
    path, r = shear_files[WRITERS[-1]]
    with h5py.File(path, "r") as f:
        p = f["observables/profiles"]
        assert list(p["samples/value"][()]) == [10, 10, 10] and list(p["complete/value"][()]) == [1, 1, 1]
        assert p["velocity_x/value"].shape == (3, 25) and p["y_edges"].shape == (26,)
        assert p["temperature/step"] == p["velocity_x/step"]
        v = p["velocity_x/value"][-1]
        assert v[0] < -0.2 and v[-1] > 0.2  # the walls drag the grains along: -0.5 and +0.5 m/s
        phi = p["solid_fraction/value"][()]
        assert 0.35 < phi.mean() < 0.5  # 357 grains of R = 0.02 fill 0.449 of the cell


@pytest.mark.parametrize("writer", WRITERS)
def test_series_frames_reach_the_file_in_batches(tmp_path, writer, monkeypatch):
    """Output.series queues its frames: the file gets them SERIES_BATCH at a time in one
    open each, the rest at flush (a snapshot, a checkpoint, the recorders' finish), in order,
    with the values given; a frame of another shape first writes the batch before it."""
    from pdcdem.io.h5md import SERIES_BATCH, Output
    from pdcdem.parallel.strips import Box, Strips
    box = Box(1.0, 1.0, True, "walls")
    path = tmp_path / "series.h5"
    out = Output(path, Strips(COMM, box, 0.1), COMM, 1, {"scene_name": "series"}, box, writer)
    opens = []
    real_open = out.file.open
    monkeypatch.setattr(out.file, "open", lambda mode="a": opens.append(mode) or real_open(mode))
    n = 2 * SERIES_BATCH + 5
    for k in range(n):
        out.series("observables/x", 10 * k, 0.5 * k, {"a": np.full(3, k + 0.25), "n": k}, {"a": (3,), "n": ()},
                   static={"edges": np.arange(4.0)}, units={"a": "m"}, dtypes={"n": np.int64})
    assert len(opens) == 2
    with h5py.File(path, "r") as f:
        assert f["observables/x/a/step"].shape == (2 * SERIES_BATCH,)
    out.flush()
    out.flush()  # nothing queued: no open
    assert len(opens) == 3
    with h5py.File(path, "r") as f:
        g = f["observables/x"]
        assert list(g["a/step"][:]) == [10 * k for k in range(n)] and list(g["n/time"][:]) == [0.5 * k for k in range(n)]
        assert (g["a/value"][:] == np.arange(n)[:, None] + 0.25).all() and g["a/value"].attrs["unit"] == "m"
        assert list(g["n/value"][:]) == list(range(n)) and g["n/value"].dtype == np.int64
        assert list(g["edges"][:]) == [0.0, 1.0, 2.0, 3.0]
    out.series("observables/x", 10 * n, 0.5 * n, {"a": np.zeros(3), "n": n}, {"a": (3,), "n": ()},
               dtypes={"n": np.int64})
    out.series("observables/x", 10 * n + 1, 0.5 * n, {"a": np.zeros(3)}, {"a": (3,)})  # another shape
    assert len(opens) == 4
    out.snapshot(10 * n + 2, 1.0, {"gid": np.arange(1), "pos": np.zeros((1, 2)), "vel": np.zeros((1, 2)),
                                   "angle": np.zeros(1), "spin": np.zeros(1), "radius": np.ones(1)})
    with h5py.File(path, "r") as f:
        assert f["observables/x/a/step"].shape == (n + 2,) and f["observables/x/n/value"].shape == (n + 1,)


def test_xdmf_side_file_points_at_the_snapshots(shear_files):
    """Every DataItem of every frame resolves, through its hyperslab, to the frame's data."""
    path, r = shear_files[WRITERS[-1]]
    xmf = path.with_suffix(".xmf")
    root = ET.parse(xmf).getroot()
    grids = root.findall("./Domain/Grid/Grid")
    assert len(grids) == len(r.output.frames)

    def resolve(item):
        assert item.get("ItemType") == "HyperSlab"
        sel, src = item.findall("DataItem")
        numbers = np.array(sel.text.split(), int).reshape(3, -1)
        file, dset = src.text.split(":")
        with h5py.File(xmf.parent / file, "r") as f:
            data = f[dset][()]
        assert list(data.shape) == [int(x) for x in src.get("Dimensions").split()]
        start, stride, count = numbers
        block = data[tuple(slice(s, s + c * st, st) for s, st, c in zip(start, stride, count))]
        return block.reshape([int(x) for x in item.get("Dimensions").split()])

    with h5py.File(path, "r") as f:
        g = f["particles/grains"]
        for k, grid in enumerate(grids):
            assert float(grid.find("Time").get("Value")) == g["position/time"][k]
            assert int(grid.find("Topology").get("NumberOfElements")) == r.output.n_grains
            assert grid.find("Geometry").get("GeometryType") == "XY"
            assert np.array_equal(resolve(grid.find("Geometry/DataItem")), g["position/value"][k])
            names = []
            for att in grid.findall("Attribute"):
                element, comp = ATTRIBUTES[att.get("Name")]
                want = g[f"{element}/value"][k] if comp is None else g[f"{element}/value"][k][:, comp]
                assert np.array_equal(resolve(att.find("DataItem")), want)
                names.append(att.get("Name"))
            assert {"velocity_x", "spin", "radius"} <= set(names)


def test_restart_continues_bit_for_bit_on_one_rank(tmp_path, monkeypatch):
    """Stop mid-run (a stop request, as SIGTERM makes), restart from the checkpoint: the same
    final state as the uninterrupted run, and the same snapshots and profiles."""
    writer = WRITERS[-1]
    full = run(COMM, "shear_cell", SHEAR, out=tmp_path / "full", writer=writer, monkeypatch=monkeypatch)
    part = run(COMM, "shear_cell", SHEAR, out=tmp_path / "part", writer=writer, stop=(57, 0))
    assert part.sim.step_count == 58 and part.sim.stop_requested
    ckpt = tmp_path / "part" / "shear_cell.checkpoint.h5"
    assert read_checkpoint(ckpt).step == 58
    again = run(COMM, "shear_cell", SHEAR, restart=ckpt)
    assert again.sim.step_count == full.sim.step_count
    assert_same_datasets(tmp_path / "full" / "shear_cell.checkpoint.h5", ckpt)
    a, b = datasets(tmp_path / "full" / "shear_cell.h5"), datasets(tmp_path / "part" / "shear_cell.h5")
    # the stopped run added one frame, at the stop (step 58); everything else is the same
    steps = b["particles/grains/position/step"]
    extra = np.flatnonzero(steps == 58)
    assert len(extra) == 1 and 58 not in a["particles/grains/position/step"]
    for name in a:
        if name.startswith("particles/grains/") and not name.endswith("edges"):
            assert np.array_equal(np.delete(b[name], extra, axis=0), a[name]), name
        else:
            assert np.array_equal(a[name], b[name], equal_nan=True), name


def _cli(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "pdcdem", *args], capture_output=True, text=True,
                          env=env, timeout=300, **kw)


@pytest.fixture(scope="module")
def checkpoint_file(shear_files):
    return shear_files[WRITERS[-1]][0].with_name("shear_cell.checkpoint.h5")


def test_truncated_or_corrupt_restart_file_gives_a_clear_error(checkpoint_file, tmp_path):
    data = checkpoint_file.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        read_checkpoint(cut)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all" * 100)
    with pytest.raises(CheckpointError, match="not a readable HDF5 file"):
        read_checkpoint(junk)
    gone = tmp_path / "gone.h5"
    gone.write_bytes(data)
    with h5py.File(gone, "a") as f:
        del f["grains/force"]
    with pytest.raises(CheckpointError, match="/grains/force is missing"):
        read_checkpoint(gone)
    snap = checkpoint_file.with_name("shear_cell.h5")
    with pytest.raises(CheckpointError, match="is a snapshot file"):
        read_checkpoint(snap)
    # through the command line: exit 2, the cause named, no traceback
    out = _cli("run", "shear_cell", *sum((["--set", s] for s in SHEAR), []), "--restart", str(cut))
    assert out.returncode == 2, out.stderr
    assert "truncated or corrupt" in out.stderr and "Traceback" not in out.stderr


def test_restart_refuses_a_checkpoint_of_another_scene(checkpoint_file):
    from pdcdem import scene as scn
    other = scn.load("shear_cell", SHEAR + ["contact.mu=0.3"])
    with pytest.raises(CheckpointError, match=r"different scene: contact.mu = 0.5 there, 0.3 here"):
        read_checkpoint(checkpoint_file, other)
    longer = scn.load("shear_cell", SHEAR + ["time.t_end=1.0", "output.snapshot_every=0.5"])
    assert read_checkpoint(checkpoint_file, longer).step > 0  # t_end and outputs may change


def test_sigterm_writes_a_final_checkpoint_and_exits_0(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    args = ["run", "demo", "--set", "time.t_end=50", "--set", "output.snapshot_every=0.02", "--set",
            "output.progress=false", "-o", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "pdcdem", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    ckpt = tmp_path / "demo.checkpoint.h5"
    deadline = time.time() + 240
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)  # the first checkpoint comes with the snapshot at t = 0.02 s
    assert ckpt.exists(), proc.communicate()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "stopped on request (SIGTERM)" in out and "--restart" in out
    with h5py.File(tmp_path / "demo.h5", "r") as f:
        last = int(f["particles/grains/position/step"][-1])
    ck = read_checkpoint(ckpt)
    assert ck.step == last and 0 < ck.step < 50 / ck.dt


def test_writer_choice(monkeypatch):
    monkeypatch.setenv(collective.ENV, "nosuch")
    with pytest.raises(ValueError, match="expected auto, mpio or virtual"):
        collective.writer_kind()
    monkeypatch.setenv(collective.ENV, "virtual")
    assert collective.writer_kind() == "virtual"
    monkeypatch.delenv(collective.ENV)
    assert collective.writer_kind() == ("mpio" if collective.has_mpio() else "virtual")


def test_plot_makes_the_figures_and_a_movie(shear_files, tmp_path):
    from PIL import Image
    path, _ = shear_files[WRITERS[-1]]
    out = _cli("plot", str(path), "-o", str(tmp_path), "--movie")
    assert out.returncode == 0, out.stderr
    for name in ("shear_cell_snapshot.png", "shear_cell_profiles.png", "shear_cell.gif"):
        assert (tmp_path / name).exists(), out.stdout
    with Image.open(tmp_path / "shear_cell.gif") as gif:
        assert gif.n_frames == 4
    with Image.open(tmp_path / "shear_cell_profiles.png") as png:
        assert png.size[0] > 600
    assert not (tmp_path / "shear_cell_impact.png").exists()  # no impact in a shear cell


def test_plot_of_an_impact_file(tmp_path):
    out = _cli("run", "oblique_impact", "--set", "dcdem.points=30", "--set", "time.t_end=3e-3", "-o", str(tmp_path))
    assert out.returncode == 0, out.stderr
    out = _cli("plot", str(tmp_path / "oblique_impact.h5"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "oblique_impact_impact.png").exists() and (tmp_path / "oblique_impact_snapshot.png").exists()
    assert not (tmp_path / "oblique_impact_profiles.png").exists()
    bad = _cli("plot", str(tmp_path / "nosuch.h5"))
    assert bad.returncode == 2 and "nosuch.h5" in bad.stderr
