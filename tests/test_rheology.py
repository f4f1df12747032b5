"""The rheology study: the fits of mu(I) and phi(I) recover known parameters from noisy synthetic
data, the steady test it uses accepts stationary series and rejects drifting and relaxing ones,
the criteria decide as written, and `python -m pdcdem study rheology --quick` runs end to end
with finite numbers in physical ranges."""
import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from pdcdem.analysis import steady
from pdcdem.analysis.rheology import fit_mu_i, fit_phi_i, inertial_number, mu_of_i, shear_rate_for
from pdcdem.studies import rheology as study
from pdcdem.studies import rheology_criteria as crit


# ------------------------------------------------------------------------------- I
def test_the_shear_rate_for_a_target_i_gives_that_i():
    rate = shear_rate_for(0.01, 0.02, 1000.0, 500.0)
    assert rate == pytest.approx(0.01 * math.sqrt(0.5) / 0.02)
    assert inertial_number(rate, 0.02, 1000.0, 500.0) == pytest.approx(0.01)
    assert np.isnan(inertial_number(1.0, 0.02, 1000.0, 0.0))


# ----------------------------------------------------------------------------- fits
I_SWEEP = np.geomspace(1e-3, 0.3, 8)


def test_the_mu_fit_recovers_known_parameters_within_its_error_bars():
    """50 noisy copies of mu(I) with mu_s = 0.25, mu_2 = 0.65, I_0 = 0.08 (2% noise): the fit's
    values scatter about the truth as its error bars say (most within 2 sigma) and are close."""
    true = (0.25, 0.65, 0.08)
    rng = np.random.default_rng(16)
    inside = {k: 0 for k in ("mu_s", "mu_2", "I_0")}
    n = 50
    for _ in range(n):
        mu = mu_of_i(I_SWEEP, *true)
        err = 0.02 * mu
        f = fit_mu_i(I_SWEEP, mu + rng.normal(0.0, err), err)
        assert f.bounded and f.dof == 5
        for k, v in zip(("mu_s", "mu_2", "I_0"), true):
            inside[k] += abs(f[k] - v) <= 2.0 * f.error(k)
        assert abs(f["mu_s"] - 0.25) < 0.03 and abs(f["mu_2"] - 0.65) < 0.25
    for k, v in inside.items():
        assert v >= 0.85 * n, (k, v)  # ~95% expected; the scaled covariance errs on the wide side


def test_the_mu_fit_is_exact_on_exact_data_and_says_when_i0_is_not_bounded():
    mu = mu_of_i(I_SWEEP, 0.3, 0.8, 0.05)
    f = fit_mu_i(I_SWEEP, mu, np.full(8, 0.01))
    assert f["mu_s"] == pytest.approx(0.3, abs=1e-6) and f["I_0"] == pytest.approx(0.05, rel=1e-4)
    assert f.chi2 < 1e-8
    # a straight line in I has no curvature to fix I_0 (it runs to the grid's end)
    g = fit_mu_i(I_SWEEP, 0.25 + 1.0 * I_SWEEP, np.full(8, 0.01))
    assert not g.bounded
    with pytest.raises(ValueError, match="at least 4"):
        fit_mu_i(I_SWEEP[:3], mu[:3], np.full(3, 0.01))
    with pytest.raises(ValueError, match="error bar"):
        fit_mu_i(I_SWEEP, mu, np.zeros(8))


def test_the_phi_fit_recovers_phi_max_and_a():
    rng = np.random.default_rng(5)
    i = np.geomspace(1e-3, 0.2, 7)
    err = np.full(len(i), 0.003)
    hits = 0
    for _ in range(40):
        f = fit_phi_i(i, 0.81 - 0.30 * i + rng.normal(0.0, err), err)
        hits += abs(f["phi_max"] - 0.81) <= 2 * f.error("phi_max") and abs(f["a"] - 0.30) <= 2 * f.error("a")
        assert abs(f["phi_max"] - 0.81) < 0.01 and abs(f["a"] - 0.30) < 0.1
    assert hits >= 32, hits


# ------------------------------------------------------------------------ steady test
def ar1(rng, n, phi=0.5):
    """Stationary AR(1) noise, correlation time ~ (1 + phi) / (1 - phi) = 3 samples (a block
    holds 6 and more: the blocks are longer than the correlation time, as the test needs)."""
    e = rng.normal(0.0, math.sqrt(1 - phi * phi), n)
    x = np.empty(n)
    x[0] = rng.normal()
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x


def _settle(t, x):
    return steady.settling(t, {"mu": x}, starts=[0.0], min_window=t[-1], n_blocks=crit.STEADY_BLOCKS, halves=True)


def test_the_steady_test_accepts_stationary_and_rejects_drifting_and_relaxing_series():
    """As the study uses it (STEADY_BLOCKS blocks of a run's windows, the line and the halves
    test): correlated noise about a constant is steady (each test passes ~95%, both ~88%); a
    drift of 3 noise amplitudes over the window is not; nor is a relaxation of 10 noise
    amplitudes that has died out by the window's first eighth (a pressed pack's)."""
    rng = np.random.default_rng(1)
    t = np.arange(48.0)  # 48 windows, 6 per block
    n, accepted, drift_rejected, relax_rejected = 100, 0, 0, 0
    for _ in range(n):
        noise = 0.01 * ar1(rng, len(t))
        accepted += _settle(t, 0.5 + noise).start is not None
        drift_rejected += _settle(t, 0.5 + noise - 0.03 * t / t[-1]).start is None
        relax_rejected += _settle(t, 0.5 + noise + 0.1 * np.exp(-t / 6.0)).start is None
    assert accepted >= 0.8 * n, accepted
    assert drift_rejected >= 0.85 * n, drift_rejected
    assert relax_rejected >= 0.9 * n, relax_rejected


def test_a_run_is_steady_only_once_its_transient_has_passed():
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 80.0)
    x = 0.5 + 0.2 * np.exp(-t / 5.0) + 0.01 * ar1(rng, len(t))
    s = steady.settling(t, {"mu": x}, starts=np.arange(0.0, 60.0, 4.0), min_window=24.0, n_blocks=crit.STEADY_BLOCKS,
                        halves=True)
    assert s.start is not None and s.start > 0.0
    # what the transient leaves in the steady window's mean is of the size of its error bar
    # (here 2.1 of them: a 95% test with 3 degrees of freedom cannot resolve less)
    left = 0.2 * 5.0 * np.exp(-s.start / 5.0) / (t[-1] - s.start)
    assert left < 3.0 * s.tests[s.start]["mu"].error, (s.start, left)
    assert not (s.tests[0.0]["mu"].steady and s.tests[0.0]["mu" + steady.HALVES].steady)


# -------------------------------------------------------------------------- criteria
def test_the_reference_verdicts_follow_the_written_criteria():
    i = np.array([0.002, 0.01, 0.05, 0.1, 0.3])
    on = crit.against_reference(i, crit.da_cruz_mu(i), np.full(5, 0.005), "mu")
    assert on["verdict"] == "agrees" and on["points"] == 4  # I = 0.3 lies beyond the law's range
    off = crit.against_reference(i, 1.3 * crit.da_cruz_mu(i), np.full(5, 0.005), "mu")
    assert off["verdict"] == "disagrees"
    few = crit.against_reference(i[:2], crit.da_cruz_phi(i[:2]), np.full(2, 0.001), "phi")
    assert few["verdict"] == "not judged"
    phi = crit.against_reference(i, crit.da_cruz_phi(i) - 0.015, np.full(5, 0.001), "phi")
    assert phi["verdict"] == "agrees"  # within 0.02
    assert crit.against_reference(i, crit.da_cruz_phi(i) - 0.05, np.full(5, 0.001), "phi")["verdict"] == "disagrees"


def test_a_difference_is_resolved_only_beyond_its_95_percent_error_bar():
    assert crit.difference(0.30, 0.01, 0.25, 0.01)["verdict"] == "differs"  # 0.05 > 1.96 x 0.014
    d = crit.difference(0.30, 0.02, 0.28, 0.02)
    assert d["verdict"] == "no difference resolved" and d["error"] == pytest.approx(math.hypot(0.02, 0.02))


# ------------------------------------------------------------------------------ plan
def test_the_full_plan_spans_the_inertial_numbers_frictions_and_stiffnesses_asked_for():
    cases = study.PLANS["full"].cases
    dem = [c for c in cases if c.method == "dem" and c.kappa == 1e3]
    for mu in (0.4, 0.5):
        i = sorted(c.inertial for c in dem if c.mu == mu)
        assert len(i) >= 8 and i[0] <= 1e-3 and i[-1] >= 0.3
    assert {c.points for c in cases if c.method == "dcdem"} == {30, 90}
    assert {c.kappa for c in cases} >= {1e3, 1e4}  # the rigid limit, and a check of it
    study.PLANS["full"].check()
    # a DCDEM run sets the candidate radius explicitly
    o = study.run_of(study.PLANS["full"], next(c for c in cases if c.method == "dcdem")).overrides
    assert o["dcdem.candidate_radius"] == "ds_plus_overlap"
    # the walls' speed difference makes the target I at the expected bed height
    c = dem[0]
    o = study.run_of(study.PLANS["full"], c).overrides
    rate = (o["domain.wall_velocity_top"] - o["domain.wall_velocity_bottom"]) / (
        study.bed_height(study.PLANS["full"], 0.80 - 0.3 * c.inertial) + study.MEAN_R)
    assert inertial_number(rate, 2 * study.MEAN_R, study.RHO, c.pressure) == pytest.approx(c.inertial)


# ---------------------------------------------------------------------- shear band
def test_the_shear_band_is_the_cell_for_uniform_shear_and_the_localised_layer_otherwise():
    """Uniform shear: the band is the whole cell (width 1 H), s = 1. A profile that carries its
    velocity change near the bottom, u/V = tanh((y/H - 0.15) / 0.05) / 2: the band is where
    sech^2 > 1/2, 2 atanh(1/sqrt 2) 0.05 = 0.088 H wide (within a bin, 0.025 H), about
    y/H = 0.15, and holds tanh(0.881) = 71% of the change."""
    from pdcdem.analysis.rheology import shear_band
    y = (np.arange(40) + 0.5) / 40
    b = shear_band(y, y - 0.5, 1 / 20)
    assert b["width"] == pytest.approx(1.0) and b["max_rate"] == pytest.approx(1.0)
    assert b["width_d"] == pytest.approx(20.0) and b["share"] == pytest.approx(1.0)
    u = 0.5 * np.tanh((y - 0.15) / 0.05)
    b = shear_band(y, u, 1 / 20)
    assert b["width"] == pytest.approx(2 * math.atanh(math.sqrt(0.5)) * 0.05, abs=0.025)
    assert 0.1 < b["low"] < b["high"] < 0.2 and b["share"] == pytest.approx(math.tanh(0.881), abs=0.1)
    assert np.isnan(shear_band(y[:2], u[:2], 0.05)["width"])


# ------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rheology")
    out = subprocess.run([sys.executable, "-m", "pdcdem", "study", "rheology", "--quick", "-o", str(tmp / "report"),
                          "--runs", str(tmp / "runs")], capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return tmp / "report", out.stdout


def test_quick_study_writes_a_report_with_a_summary_first(quick):
    folder, stdout = quick
    report = (folder / "report.md").read_text()
    sections = [line for line in report.splitlines() if line.startswith("## ")]
    assert sections[0] == "## Summary"
    for name in ("mu_of_I.png", "phi_of_I.png", "Z_of_I.png", "steady_series.png", "rheology_points.csv",
                 "rheology_steady.csv", "rheology_fits.csv", "rheology_comparisons.csv"):
        assert (folder / name).is_file(), name
    for line in report.splitlines():
        if line.startswith("![") and "(" in line:
            assert (folder / line.split("(")[1].rstrip(")")).is_file(), line
    assert "rheology study:" in stdout


def test_quick_study_numbers_are_finite_and_physical(quick):
    """Ranges for a dense 2D frictional flow at I = 0.1-0.3 under P = 500 N/m: 0.05 < mu < 1,
    0.5 < phi < 0.9 (random close packing of disks ~0.84 is the top), 0 < Z < 6, the measured I
    within a factor 3 of the target, the bulk pressure within a factor 3 of the load (the
    barostat's cell, whose bins follow its height: within 20% of it), the antisymmetric part a
    small fraction of P; with walls, the top wall's normal stress within 20% of the load and the
    walls' mu within 0.1 of the bulk's."""
    folder, _ = quick
    rows = list(csv.DictReader(open(folder / "rheology_points.csv")))
    assert len(rows) == len(study.PLANS["quick"].cases)
    steady_rows = [r for r in rows if r["steady"] == "yes"]
    assert steady_rows, "no quick run reached a steady state"
    assert {r["setup"] for r in steady_rows} == {"plane_shear", "lees_edwards"}, "a set-up never reached steady"
    for r in steady_rows:
        walls = r["setup"] == "plane_shear"
        keys = ("I", "mu", "Z", "P_bulk", "antisymmetric_over_P", "mu_err", "phi", "phi_err") + (
            ("top_wall_normal_stress_over_P", "wall_mu") if walls else ())
        v = {k: float(r[k]) for k in keys}
        assert all(math.isfinite(x) for x in v.values()), r
        assert 0.05 < v["mu"] < 1.0 and 0.0 < v["Z"] < 6.0 and v["mu_err"] > 0, r
        assert float(r["target_I"]) / 3 < v["I"] < 3 * float(r["target_I"]), r
        assert 500.0 / 3 < v["P_bulk"] < 3 * 500.0, r
        assert abs(v["antisymmetric_over_P"]) < 0.2, r
        assert 0.5 < v["phi"] < 0.9 and v["phi_err"] > 0, r
        if walls:
            assert 0.8 < v["top_wall_normal_stress_over_P"] < 1.2, r
            assert abs(v["wall_mu"] - v["mu"]) < 0.1, r
        else:
            assert 0.8 * 500.0 < v["P_bulk"] < 1.2 * 500.0, r
