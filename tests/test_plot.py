"""The figures of `python -m pdcdem plot`, from short runs' files: every figure is written, the
numbers drawn are the file's (profile means and error bars across windows, the energy ledger),
the comparison of two runs, the window choice and its errors, the colour bars' size."""
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHEAR = ["--set", "time.t_end=0.3", "--set", "output.profile_window=0.05", "--set", "output.snapshot_every=0.1",
         "--set", "output.progress=false"]


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "pdcdem", *args], capture_output=True, text=True, env=env,
                          timeout=600)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A short shear cell with DEM and with DCDEM, and a DCDEM oblique impact (one rank)."""
    d = tmp_path_factory.mktemp("plots")
    out = {}
    for method in ("dem", "dcdem"):
        r = _cli("run", "shear_cell", "--set", f"scene.method={method}", *SHEAR, "-o", str(d / method))
        assert r.returncode == 0, r.stderr
        out[method] = d / method / "shear_cell.h5"
    r = _cli("run", "oblique_impact", "--set", "dcdem.points=30", "--set", "time.t_end=6e-3", "-o", str(d / "impact"))
    assert r.returncode == 0, r.stderr
    out["impact"] = d / "impact" / "oblique_impact.h5"
    return out


def test_energy_observable_has_units(runs):
    with h5py.File(runs["dcdem"], "r") as f:
        e = f["observables/energy"]
        assert e["time"].attrs["unit"] == "s" and e["relative_error"].attrs["unit"] == "1"
        for k in ("kinetic", "spring", "wall_work", "dashpot", "friction", "friction_gain", "balance_error"):
            assert e[k].attrs["unit"] == "J"
        # the balance the docs define: held - held(0) - wall work + dissipated = balance error
        held = e["kinetic"][()] + e["spring"][()]
        lhs = held - held[0] - e["wall_work"][()] + e["dashpot"][()] + e["friction"][()]
        assert np.allclose(lhs, e["balance_error"][()], rtol=0, atol=1e-9 * held[0])


def test_every_figure_of_one_file(runs, tmp_path):
    from PIL import Image
    r = _cli("plot", str(runs["dcdem"]), "-o", str(tmp_path), "--movie")
    assert r.returncode == 0, r.stderr
    for name in ("shear_cell_snapshot.png", "shear_cell_profiles.png", "shear_cell_energy.png", "shear_cell.gif"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert not (tmp_path / "shear_cell_impact.png").exists()
    with Image.open(tmp_path / "shear_cell.gif") as gif:
        with h5py.File(runs["dcdem"], "r") as f:
            assert gif.n_frames == f["particles/grains/position/value"].shape[0]


def test_compare_two_runs_writes_the_common_figures(runs, tmp_path):
    r = _cli("plot", str(runs["dcdem"]), str(runs["dem"]), "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    # the same file name from two folders: each run's own figures are told apart by method
    for stem in ("shear_cell-dcdem", "shear_cell-dem"):
        assert (tmp_path / f"{stem}_profiles.png").exists()
    for name in ("snapshot", "profiles", "energy"):
        assert (tmp_path / f"shear_cell-dcdem_vs_shear_cell-dem_{name}.png").stat().st_size > 10_000


def test_profile_means_and_error_bars_are_the_windows_statistics(runs):
    from pdcdem.plot import _profile_stats
    with h5py.File(runs["dem"], "r") as f:
        p = f["observables/profiles"]
        complete = p["complete/value"][()]
        times = p["velocity_x/time"][()]
        done = np.flatnonzero(complete)
        assert len(done) >= 5
        y, stats, chosen, samples, walls, window = _profile_stats(f, "3")
        v = p["temperature/value"][()][done[-3:]]
        mean, err = stats["temperature"]
        assert np.allclose(mean, v.mean(0)) and np.allclose(err, v.std(0, ddof=1) / np.sqrt(3))
        assert list(chosen) == list(times[done[-3:]]) and walls == [0.0, 1.0] and window == 0.05
        assert samples == int(p["samples/value"][()][done[-3:]].sum())
        # default: the complete windows of the second half of the run
        _, _, chosen, _, _, _ = _profile_stats(f, None)
        assert list(chosen) == [t for t in times[done] if t > 0.5 * times[done[-1]]]
        _, stats, chosen, _, _, _ = _profile_stats(f, "0.1:0.2")
        assert all(0.1 <= t <= 0.2 for t in chosen) and len(chosen) >= 2
        _, stats, _, _, _, _ = _profile_stats(f, "1")
        assert stats["spin"][1] is None  # one window: no error bar


def test_a_run_shorter_than_one_window_plots_its_open_window(tmp_path):
    r = _cli("run", "shear_cell", "--set", "scene.method=dem", "--set", "time.t_end=0.05", "--set",
             "output.progress=false", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    r = _cli("plot", str(tmp_path / "shear_cell.h5"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "shear_cell_profiles.png").stat().st_size > 10_000
    import matplotlib
    matplotlib.use("Agg")
    from pdcdem.plot import _scene, profiles_figure
    with h5py.File(tmp_path / "shear_cell.h5", "r") as f:
        fig = profiles_figure(f, _scene(f, tmp_path / "shear_cell.h5"))
        assert "the open window ending at t = 0.05" in fig._suptitle.get_text()
    r = _cli("plot", str(tmp_path / "shear_cell.h5"), "--windows", "all")
    assert r.returncode == 2 and "no complete profile window" in r.stderr


@pytest.mark.parametrize("spec, words", [("0", ["at least 1"]), ("5:6", ["no complete window", "5"]),
                                         ("last", ["expected all", "T0:T1"])])
def test_bad_window_choice_is_refused_naming_the_fix(runs, tmp_path, spec, words):
    r = _cli("plot", str(runs["dem"]), "-o", str(tmp_path), "--windows", spec)
    assert r.returncode == 2
    assert all(w in r.stderr for w in words), r.stderr


def test_impact_snapshot_colour_bar_as_tall_as_the_axes_and_surface_points(runs):
    import matplotlib
    matplotlib.use("Agg")
    from pdcdem.plot import _scene, snapshot_figure
    with h5py.File(runs["impact"], "r") as f:
        fig = snapshot_figure(f, _scene(f, runs["impact"]))
        fig.canvas.draw()
        ax = fig.axes[0]
        cax = ax.child_axes[0]  # the colour bar, an inset of the grains' axes
        a, c = ax.get_window_extent(), cax.get_window_extent()
        assert abs(a.height - c.height) < 1.0  # pixels
        assert "stream-wise" not in cax.get_ylabel() and "v_x" in cax.get_ylabel()
        points = [ln for ln in ax.get_lines() if ln.get_label().startswith("surface points")]
        assert len(points) == 1 and len(points[0].get_xdata()) == 2 * 30


def test_compare_impacts_and_energy(runs, tmp_path):
    r = _cli("run", "oblique_impact", "--set", "scene.method=dem", "--set", "time.t_end=6e-3", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    r = _cli("plot", str(runs["impact"]), str(tmp_path / "oblique_impact.h5"), "-o", str(tmp_path / "figs"))
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert "oblique_impact-dcdem_vs_oblique_impact-dem_impact.png" in names
    assert "oblique_impact-dcdem_energy.png" in names and "oblique_impact-dem_energy.png" in names
