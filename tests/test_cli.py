"""The command line, as a user runs it, and the promise that a scene builds only what it needs."""
import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from pdcdem import scene as scn

ROOT = Path(__file__).resolve().parents[1]


def pdcdem(*args, cwd=None, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "pdcdem", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def test_scenes_lists_every_builtin_with_a_line():
    out = pdcdem("scenes")
    assert out.returncode == 0, out.stderr
    for name in scn.builtin_names():
        assert any(line.startswith(name + " ") for line in out.stdout.splitlines())


def test_scene_keys_listing():
    out = pdcdem("scenes", "--keys")
    assert out.returncode == 0
    assert "contact.k_n" in out.stdout and "[N/m]" in out.stdout


def test_info_names_mpi_and_hdf5():
    out = pdcdem("info")
    assert out.returncode == 0, out.stderr
    assert "MPI:" in out.stdout and "parallel HDF5" in out.stdout and "numba cache" in out.stdout


def test_run_writes_an_h5md_file_with_the_impact_diagnostics(tmp_path):
    out = pdcdem("run", "oblique_impact", "--set", "dcdem.points=30", "-o", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert "restitution" in out.stdout
    with h5py.File(tmp_path / "oblique_impact.h5") as f:
        assert f["h5md/creator"].attrs["name"] == "pdcdem"
        assert "points = 30" in f["parameters"].attrs["scene_toml"]
        pos = f["particles/grains/position/value"]
        assert pos.shape[1:] == (2, 2) and pos.shape[0] >= 2
        imp = f["observables/impact"]
        assert imp["normal_force"].shape == imp["time"].shape
        assert 0.9 < imp.attrs["restitution"] <= 1.0
        assert "angle" in f["observables/surface_force"]


@pytest.mark.parametrize("args, words", [
    (["run", "oblique_impact", "--set", "contact.k_nn=1"], ["unknown key", "contact.k_nn"]),
    (["run", "oblique_impact", "--set", "time.dt=1"], ["time.dt", "stability limit"]),
    (["run", "nosuch"], ["no scene 'nosuch'"]),
])
def test_bad_input_exits_2_with_a_message_naming_the_cause(args, words, tmp_path):
    out = pdcdem(*args, "-o", str(tmp_path))
    assert out.returncode == 2
    for w in words:
        assert w in out.stderr
    assert "Traceback" not in out.stderr


def test_impact_scene_builds_no_wall_or_profile_code():
    """A scene builds only what it declares: an impact never imports (so never compiles) the
    wall kernels or the profile code, and DEM never touches the DCDEM kernel."""
    code = (
        "import sys\n"
        "from mpi4py import MPI\n"
        "from pdcdem import scene\n"
        "from pdcdem.simulation import Simulation\n"
        "sim = Simulation(scene.load('oblique_impact', ['scene.method=dem']), MPI.COMM_SELF)\n"
        "sim.run(50, progress=False)\n"
        "from pdcdem.physics import dem\n"
        "assert dem.dem_forces.signatures, 'the DEM kernel ran'\n"
        "print(sorted(m for m in sys.modules if m.startswith('pdcdem.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert out.returncode == 0, out.stderr
    loaded = out.stdout
    for module in ("pdcdem.physics.walls", "pdcdem.physics.dcdem", "pdcdem.analysis.profiles",
                   "pdcdem.physics.surface"):
        assert module not in loaded
    assert "pdcdem.physics.dem" in loaded
