"""Reliability, as a hostile user tries it (issue 17): a full disk, two runs into one folder,
Ctrl-C, damaged checkpoints and snapshot files, and bad input; each gives a message naming
the cause on every rank, a non-zero exit and no hang, and what was written before is kept.

Runs on 2 ranks are launched with the recorded MPI launcher; a full disk is a small tmpfs
(root only: skipped elsewhere, with the reason)."""
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from pdcdem import scene as scn
from pdcdem.__main__ import main
from pdcdem.io.checkpoint import CheckpointError, check_state, read_checkpoint
from pdcdem.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
# a shear cell that fills a 1 MB disk in a few hundred steps: DEM, a snapshot every 10 steps
FILLING = ["--set", "scene.method=dem", "--set", "time.t_end=50", "--set", "output.snapshot_every=0.002",
           "--set", "output.progress=false"]


def env():
    return dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")


def launcher() -> list[str]:
    recorded = Path(sys.prefix) / "pdcdem-mpiexec"
    if not recorded.is_file():
        pytest.skip("no recorded MPI launcher (./run setup writes .venv/pdcdem-mpiexec)")
    return shlex.split(recorded.read_text().strip())


def launch(ranks, args, timeout=400, script=None):
    """`python -m pdcdem run ARGS` (or `python SCRIPT ARGS`) on `ranks` ranks; a hang fails the test."""
    cmd = [PY, str(script), *args] if script else [PY, "-m", "pdcdem", "run", *args]
    if ranks > 1:
        cmd = launcher() + ["-n", str(ranks)] + cmd
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            cwd=ROOT, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"hangs: no exit within {timeout} s\n{out[-2000:]}\n{err[-2000:]}")
    return proc.returncode, out, err


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB file system (tmpfs), unmounted afterwards."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1M", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip() or 'mount failed'}; needs root)")
    yield d
    subprocess.run(["umount", "-l", str(d)], capture_output=True)


def assert_earlier_files_intact(out: Path, name="shear_cell"):
    """The last checkpoint reads and checks; the snapshot file reads, up to the checkpoint's step."""
    ck = read_checkpoint(out / f"{name}.checkpoint.h5")
    assert ck.step > 0
    with h5py.File(out / f"{name}.h5", "r") as f:
        steps = f["particles/grains/position/step"][()]
        assert ck.step in steps
        assert np.isfinite(f["particles/grains/position/value"][list(steps).index(ck.step)]).all()


# ------------------------------------------------------------------ 1. full disk
def test_full_disk_on_two_ranks_stops_every_rank_with_a_message(small_disk):
    """The free space is checked (rank 0, for all) before each output: every rank refuses the
    output that would not fit, exit 2, nothing of it written (before: a hang at 100% CPU)."""
    rc, out, err = launch(2, ["shear_cell", *FILLING, "-o", str(small_disk / "run")])
    assert rc == 2, err[-3000:]
    for rank in (0, 1):
        line = next((x for x in err.splitlines() if x.startswith(f"pdcdem (rank {rank}/2): error:")), err)
        assert "no space left on device writing " + str(small_disk / "run") in line
        assert "free some space and run: python -m pdcdem run shear_cell --set scene.method=dem" in line
    assert "Traceback" not in err
    assert_earlier_files_intact(small_disk / "run")


@pytest.mark.parametrize("writer", ["mpio", "virtual"])
def test_a_write_that_reaches_a_full_disk_ends_every_rank(small_disk, writer, monkeypatch):
    """With the check told of 1 PB free, the writes themselves meet the full disk: HDF5's
    collective calls then never return (mpio) or one rank fails alone (virtual). Either way
    every rank ends (the stall watchdog, or MPI_Abort after the message), exit non-zero, and
    the checkpoint before stays."""
    if writer == "mpio" and not h5py.get_config().mpi:
        pytest.skip("h5py without MPI")
    monkeypatch.setenv("PDCDEM_HDF5_WRITER", writer)
    rc, out, err = launch(2, ["shear_cell", *FILLING, "-o", str(small_disk / "run")],
                          script=ROOT / "tests" / "full_disk_run.py")
    assert rc != 0
    assert "no space left on device writing " + str(small_disk / "run") in err, err[-3000:]
    assert_earlier_files_intact(small_disk / "run")


# ------------------------------------------------------------------ 2. one output, one run
def test_a_second_run_into_the_same_output_is_refused_by_name(tmp_path):
    first = subprocess.Popen([PY, "-m", "pdcdem", "run", "shear_cell", "--set", "time.t_end=50", "--set",
                              "output.progress=false", "-o", str(tmp_path)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env(), cwd=ROOT)
    try:
        deadline = time.time() + 240
        # both files: the restart below must find the checkpoint (a race under load, before)
        while not ((tmp_path / "shear_cell.h5").exists() and (tmp_path / "shear_cell.checkpoint.h5").exists()) \
                and time.time() < deadline and first.poll() is None:
            time.sleep(0.2)
        rc, out, err = launch(1, ["shear_cell", "--set", "contact.mu=0.3", "--set", "time.t_end=0.01", "-o",
                                  str(tmp_path), "--overwrite"])
        assert rc == 2 and "Traceback" not in err
        assert f"the output {tmp_path / 'shear_cell.h5'} is in use by another run (pid {first.pid} " in err
        rc, out, err = launch(1, ["shear_cell", "--restart", str(tmp_path / "shear_cell.checkpoint.h5")])
        assert rc == 2 and "is in use by another run" in err  # a restart takes the lock too
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=120)
    assert first.returncode == 0
    with h5py.File(tmp_path / "shear_cell.h5", "r") as f:
        assert "mu = 0.5" in f["parameters"].attrs["scene_toml"]  # the second run wrote nothing


def test_earlier_results_are_kept_unless_overwrite(tmp_path, capsys):
    args = ["run", "oblique_impact", "--set", "dcdem.points=30", "--set", "time.t_end=2e-4", "-o", str(tmp_path)]
    assert main(args) == 0
    first = (tmp_path / "oblique_impact.h5").stat().st_mtime_ns
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path} holds the results of an earlier run (oblique_impact.h5, oblique_impact.checkpoint.h5" in err
    assert "--overwrite" in err and (tmp_path / "oblique_impact.h5").stat().st_mtime_ns == first
    assert main(args + ["--overwrite"]) == 0
    assert (tmp_path / "oblique_impact.h5").stat().st_mtime_ns != first


# ------------------------------------------------------------------ 3. Ctrl-C
@pytest.mark.parametrize("ranks", [1, 2])
def test_ctrl_c_stops_every_rank_with_a_final_checkpoint(tmp_path, ranks):
    """SIGINT to the whole process group, as Ctrl-C in a terminal sends it (launcher and
    ranks): a collective stop, a final checkpoint, exit 0 (before: one rank left waiting in
    MPI_Finalize); the printed command keeps the --set overrides."""
    args = ["demo", "--set", "time.t_end=50", "--set", "output.snapshot_every=0.02", "--set",
            "output.progress=false", "-o", str(tmp_path)]
    cmd = [PY, "-m", "pdcdem", "run", *args]
    if ranks > 1:
        cmd = launcher() + ["-n", str(ranks)] + cmd
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(), cwd=ROOT,
                            start_new_session=True)
    ckpt = tmp_path / "demo.checkpoint.h5"
    deadline = time.time() + 300
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert ckpt.exists(), proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"hangs after SIGINT: {proc.communicate()}")
    assert proc.returncode == 0, err
    assert "stopped on request (SIGINT)" in out
    assert (f"continue with: python -m pdcdem run demo --set time.t_end=50 --set output.snapshot_every=0.02 --set "
            f"output.progress=false --restart {ckpt}") in out
    with h5py.File(tmp_path / "demo.h5", "r") as f:
        last = int(f["particles/grains/position/step"][-1])
    assert read_checkpoint(ckpt).step == last


# ------------------------------------------------------------------ 4. damaged checkpoints
@pytest.fixture(scope="module")
def shear_checkpoint(tmp_path_factory):
    """A short shear-cell run's checkpoint (and its folder), per writer."""
    out = {}
    for writer in ["virtual"] + (["mpio"] if h5py.get_config().mpi else []):
        d = tmp_path_factory.mktemp(f"ck_{writer}")
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("PDCDEM_HDF5_WRITER", writer)
            assert main(["run", "shear_cell", "--set", "time.t_end=0.01", "--set", "output.progress=false",
                         "-o", str(d)]) == 0
        out[writer] = d / "shear_cell.checkpoint.h5"
    return out


def _data_file(path: Path, dataset: str) -> tuple[Path, int]:
    """The file and byte offset of a checkpoint dataset's first chunk (its part file, if virtual)."""
    with h5py.File(path, "r") as f:
        d = f[dataset]
        if d.is_virtual:
            src = d.virtual_sources()[0]
            part = (path.parent / src.file_name).resolve()
            with h5py.File(part, "r") as p:
                return part, p[src.dset_name].id.get_chunk_info(0).byte_offset
        return path, d.id.get_chunk_info(0).byte_offset


@pytest.mark.parametrize("writer", ["virtual", "mpio"])
def test_a_changed_byte_in_a_checkpoint_fails_its_checksum(shear_checkpoint, writer, tmp_path, capsys):
    if writer not in shear_checkpoint:
        pytest.skip("h5py without MPI")
    src = shear_checkpoint[writer]
    work = tmp_path / "run"
    subprocess.run(["cp", "-r", str(src.parent), str(work)], check=True)
    ckpt = work / src.name
    file, offset = _data_file(ckpt, "grains/pos")
    with open(file, "r+b") as f:  # the exponent byte of grain 0's x: 0.3 m becomes kilometres
        f.seek(offset + 7)
        b = f.read(1)
        f.seek(offset + 7)
        f.write(bytes([b[0] ^ 0x04]))
    with pytest.raises(CheckpointError, match=r"dataset /grains/pos cannot be read: its checksum does not match"):
        read_checkpoint(ckpt)
    assert main(["run", "shear_cell", "--set", "time.t_end=0.02", "--restart", str(ckpt)]) == 2
    assert "checksum does not match" in capsys.readouterr().err


def _shear_sim():
    return Simulation(scn.load("shear_cell", ["time.t_end=0.01", "output.progress=false"]), MPI.COMM_SELF)


@pytest.mark.parametrize("field, row, change, words", [
    ("pos", (0, 0), 48_000.0, "farther than neighbours.skin"),
    ("pos_ref", (3, 1), 5.0, "outside the cell"),
    ("radius", 7, 0.001, "grain 7 has radius"),
    ("mass", 2, 1e-3, "grain 2 has mass"),
    ("vel", (4, 0), np.inf, "grain 4 has a non-finite vel"),
    ("h_n", 5, 10_000, "grain 5 has 10000 tangential springs"),
])
def test_a_checkpoint_that_physics_rules_out_is_refused(shear_checkpoint, field, row, change, words):
    """Checked on load: a damaged file that still reads (its checksums rewritten) is refused."""
    ck = read_checkpoint(shear_checkpoint["virtual"])
    check_state(ck, _shear_sim())  # the genuine one passes
    ck.grains[field] = ck.grains[field].copy()
    ck.grains[field][row] = ck.grains[field][row] + change
    with pytest.raises(CheckpointError, match=words):
        check_state(ck, _shear_sim())


def test_corrupt_scene_text_in_a_checkpoint(shear_checkpoint, tmp_path, capsys):
    work = tmp_path / "run"
    subprocess.run(["cp", "-r", str(shear_checkpoint["virtual"].parent), str(work)], check=True)
    ckpt = work / "shear_cell.checkpoint.h5"
    with h5py.File(ckpt, "a") as f:
        f.attrs["scene_toml"] = "[scene\nname = 'x"
    assert main(["run", "shear_cell", "--set", "time.t_end=0.02", "--restart", str(ckpt)]) == 2
    err = capsys.readouterr().err
    assert "the scene stored in it (attribute scene_toml) is not a valid scene" in err and "Traceback" not in err


# ------------------------------------------------------------------ 5. snapshot file at restart
def test_truncated_or_missing_snapshot_file_at_restart(shear_checkpoint, tmp_path, capsys):
    work = tmp_path / "run"
    subprocess.run(["cp", "-r", str(shear_checkpoint["virtual"].parent), str(work)], check=True)
    ckpt, h5 = work / "shear_cell.checkpoint.h5", work / "shear_cell.h5"
    restart = ["run", "shear_cell", "--set", "time.t_end=0.02", "--set", "output.progress=false", "--restart",
               str(ckpt)]
    whole = h5.read_bytes()
    h5.write_bytes(whole[: len(whole) // 3])
    assert main(restart) == 2
    err = capsys.readouterr().err
    assert f"the snapshot file {h5} cannot be continued" in err and "--new-snapshots" in err
    assert "Traceback" not in err
    h5.unlink()
    assert main(restart) == 2
    err = capsys.readouterr().err
    assert f"the snapshot file {h5} of this checkpoint is missing" in err and "--new-snapshots" in err
    assert not h5.exists()
    step = read_checkpoint(ckpt).step
    assert main(restart + ["--new-snapshots"]) == 0
    with h5py.File(h5, "r") as f:  # a new file, from the checkpoint's step on
        steps = f["particles/grains/position/step"][()]
    assert steps[0] == step > 0 and steps[-1] > step


# ------------------------------------------------------------------ tracebacks where a named error is due
def _toml(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BAD = [
    # (scene or a maker of it, --set overrides, words of the message)
    (lambda d: str(_bytes(d)), [], ["is not a text (UTF-8) file"]),
    (lambda d: str(d), [], ["is a folder, not a .toml file"]),
    ("oblique_impact", ["initial.radii=[inf, 0.05]"], ["'initial.radii'", "finite radii"]),
    ("oblique_impact", ['initial.radii=["a", 0.05]'], ["'initial.radii'", "two numbers"]),
    ("shear_cell", ["scene.seed=-1", "initial.fluctuation=0.1"], ["'scene.seed' = -1", "[0, 4294967295]"]),
    ("shear_cell", [f"scene.seed={2**63 + 5}"], ["'scene.seed'", "[0, 4294967295]"]),
    ("shear_cell", ["time.t_end=1e300"], ["time.t_end = 1e+300 s", "steps of dt", "lower time.t_end"]),
    ("shear_cell", ["dcdem.points=10000000"], ["'dcdem.points' = 10000000", "<= 100000"]),
    ("shear_cell", ["contact.history_slots=1000000000"], ["'contact.history_slots' = 1000000000", "<= 100000"]),
    ("shear_cell", ["output.profile_bins=1000000000"], ["'output.profile_bins' = 1000000000", "<= 100000"]),
    ("oblique_impact", ["initial.gap=-0.3"], ["'initial.gap' = -0.3 must be >= 0"]),
    ("oblique_impact", ["scene.name='../../escape'"], ["'scene.name' = '../../escape'", "must be a file name"]),
    ("oblique_impact", ["scene.name='..'"], ["'scene.name' = '..'", "must be a file name"]),
]


def _bytes(d):
    p = d / "random.toml"
    p.write_bytes(bytes(np.random.default_rng(3).integers(0, 256, 4096, dtype=np.uint8)))
    return p


@pytest.mark.parametrize("scene, overrides, words", BAD)
def test_bad_input_is_a_named_error_not_a_traceback(scene, overrides, words, tmp_path, capsys):
    scene = scene(tmp_path) if callable(scene) else scene
    args = ["run", scene, "-o", str(tmp_path / "out")]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "escape").exists() and not (tmp_path / "out" / "..h5").exists()


def test_output_folder_that_is_a_file_or_read_only(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["run", "oblique_impact", "-o", str(f)]) == 2
    assert f"-o {f} is a file: give -o a folder" in capsys.readouterr().err
    ro = tmp_path / "ro"
    ro.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True)
    if r.returncode:
        pytest.skip("cannot mount a read-only tmpfs (needs root): root ignores a folder's permissions")
    try:
        assert main(["run", "oblique_impact", "-o", str(ro)]) == 2
        err = capsys.readouterr().err
        assert f"cannot write in the output folder {ro} (Read-only file system)" in err and "Traceback" not in err
    finally:
        subprocess.run(["umount", "-l", str(ro)])


def test_memory_estimate_refuses_with_the_figure():
    s = scn.load("shear_cell", ["dcdem.points=50000"])
    need = scn.memory_estimate(s)
    assert need["dcdem.points"] == 357 * 50000 * 8.0 * 6
    with pytest.raises(scn.SceneError, match=r"dcdem.points = 50000 needs about 0.857 GB of memory .* more than the "
                                             r"0.5 GB of this machine; lower dcdem.points"):
        scn.check_memory(s, memory=0.5e9)
    scn.check_memory(s, ranks=2, memory=0.5e9)  # two such machines hold it


def test_empty_scene_and_keys_that_do_not_apply_are_said(tmp_path):
    empty = scn.load(_toml(tmp_path, "# nothing\n"))
    assert any("sets no keys: every key takes its default" in n for n in empty.notes)
    le = scn.load("lees_edwards_shear", ["domain.wall_velocity_top=2.0"])
    assert le.notes == ("--set 'domain.wall_velocity_top' is set but not used by this scene (it applies only with "
                        "domain.y_boundary = 'walls'); remove it, or set the key it depends on",)
    walls = scn.load("shear_cell", ["domain.shear_rate=3.0"])
    assert len(walls.notes) == 1 and "'domain.shear_rate' is set but not used" in walls.notes[0]
    # a file's keys are judged by the file's own settings: switching the method is no mistake in it
    assert scn.load("shear_cell", ["scene.method=dem"]).notes == ()
    mixed = scn.load(_toml(tmp_path, "[domain]\ny_boundary = 'lees_edwards'\nwall_velocity_top = 1.0\n"))
    assert [n.split("'")[1] for n in mixed.notes] == ["domain.wall_velocity_top"]
    for name in scn.builtin_names():  # the built-in scenes set only keys they use
        assert scn.load(name).notes == ()


def test_warnings_are_printed_when_the_run_starts(tmp_path, capsys):
    assert main(["run", "oblique_impact", "--set", "dcdem.points=30", "--set", "time.t_end=1e-4", "--set",
                 "domain.shear_rate=2.0", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "warning: --set 'domain.shear_rate' is set but not used by this scene" in out


def test_a_sigterm_after_the_run_has_ended_is_ignored(tmp_path):
    """A scheduler's warning that races the run's own end (seen under Slurm: the TERM came
    while the finished run was shutting down, exit 143, the chain stopped): once `done:` is
    printed, SIGTERMs until the process exits leave it complete, exit 0."""
    proc = subprocess.Popen([PY, "-m", "pdcdem", "run", "normal_impact", "--set", "scene.method=dem", "-o",
                             str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            cwd=ROOT)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("done:"):
            break
    sent = 0
    while proc.poll() is None:
        try:
            proc.send_signal(signal.SIGTERM)
            sent += 1
        except ProcessLookupError:
            break
        time.sleep(0.002)
    out, err = proc.communicate(timeout=120)
    assert any(x.startswith("done:") for x in lines), "".join(lines) + err
    assert proc.returncode == 0, (sent, err[-2000:])
    assert "stopped on request" not in out


def test_a_second_ctrl_c_forces_the_end_but_a_doubled_one_does_not():
    """The first SIGINT asks for the collective stop; the same Ctrl-C delivered twice (terminal
    and launcher) within a second is one; a later one raises KeyboardInterrupt, which the
    command line turns into an end of every rank (exit 130)."""
    from pdcdem import __main__ as cli

    class Sim:
        asked = 0

        def request_stop(self):
            self.asked += 1

    sim = Sim()
    cli._TERM.seen, cli._TERM.sim = None, sim
    try:
        cli._on_signal(signal.SIGINT, None)
        cli._on_signal(signal.SIGINT, None)  # the same Ctrl-C, forwarded
        assert cli._TERM.seen == "SIGINT" and sim.asked == 2
        cli._TERM.at -= 1.5
        with pytest.raises(KeyboardInterrupt):
            cli._on_signal(signal.SIGINT, None)
        cli._on_signal(signal.SIGTERM, None)  # a SIGTERM never forces
    finally:
        cli._TERM.seen, cli._TERM.sim = None, None
