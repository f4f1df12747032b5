"""The paper study as a user runs it: `python -m pdcdem study paper --quick` writes a report
whose numbers are finite, whose figures exist and whose CSVs parse (issue 5), with the shear
cell judged over an ensemble of seeds (issue 20); and the ensemble criteria on made-up seeds."""
import csv
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pdcdem.analysis import steady
from pdcdem.studies import paper_criteria as crit

ROOT = Path(__file__).resolve().parents[1]
# The quick study runs ~25 impacts and 2 seeds x 2 methods of 10 s of shear cell (seed 1 to 20 s),
# two at a time: about a minute on an idle machine, but several on a shared one; a slow machine
# should not fail it.
pytestmark = pytest.mark.timeout(2400)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-m", "pdcdem", "study", "paper", "--quick", "-o", str(tmp / "report"),
                          "--runs", str(tmp / "runs")], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=2300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return tmp / "report", out.stdout


def _numbers(text):
    return re.findall(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?(?![\w.])|\b(?:nan|inf)\b", text, re.I)


def test_report_has_every_section_and_only_finite_numbers(quick):
    folder, stdout = quick
    report = (folder / "report.md").read_text()
    assert "claims agree" in stdout
    for section in ("## Summary", "## The paper's claims", "## Oblique impact", "## Normal impact",
                    "## Soft oblique impact", "## Shear cell", "### Steady state", "### The claims over the ensemble",
                    "## Runs"):
        assert section in report
    # the summary comes first, and the plan line states the ensemble and the window
    assert report.index("## Summary") < report.index("| command |")
    assert "2 seeds x (DEM, DCDEM) of 10 s" in report and "averaged over 6-10 s" in report
    assert "SPEC" not in report and "docs/model.md" in report
    assert "python -m pdcdem study paper --quick" in report  # the header says how it was made
    # not the commit hash, which can read as a number ("commit 2e76763" is 2 x 10^76763)
    bad = [n for n in _numbers(re.sub(r"commit [0-9a-f]+", "commit", report)) if not math.isfinite(float(n))]
    assert not bad, f"non-finite numbers in the report: {bad[:5]}"


def test_every_figure_in_the_report_was_written(quick):
    folder, _ = quick
    report = (folder / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", report)
    assert len(figures) >= 10
    for name in figures:
        assert (folder / name).stat().st_size > 10_000, name


def test_csvs_parse_and_claims_have_finite_values(quick):
    folder, _ = quick
    names = sorted(p.name for p in folder.glob("*.csv"))
    assert {"claims.csv", "impact_summary.csv", "normal_stiffness.csv", "soft_impact.csv", "shear_profiles.csv",
            "shear_seeds.csv", "shear_ensemble.csv", "shear_steady.csv", "shear_windows.csv"} <= set(names)
    for name in names:
        with open(folder / name, newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
        assert body and all(len(r) == len(header) for r in body), name
    with open(folder / "claims.csv", newline="") as f:
        claims = list(csv.DictReader(f))
    assert len(claims) >= 15
    for c in claims:
        assert math.isfinite(float(c["ours_value"])), c["claim"]
        assert c["agree"] in ("yes", "no")
    with open(folder / "normal_stiffness.csv", newline="") as f:
        k = {r["points"]: float(r["k_fit_over_k_n"]) for r in csv.DictReader(f) if r["method"] == "dcdem"}
    assert set(k) == {"50", "300", "900"} and all(0.5 < v < 1.5 for v in k.values())
    with open(folder / "shear_profiles.csv", newline="") as f:
        prof = list(csv.DictReader(f))
    assert {r["method"] for r in prof} == {"dcdem", "dem"}
    assert all(math.isfinite(float(r["velocity_x"])) for r in prof)


def test_every_seeds_values_and_the_ensemble_interval_are_written(quick):
    folder, _ = quick
    with open(folder / "shear_seeds.csv", newline="") as f:
        seeds = list(csv.DictReader(f))
    vx = {r["seed"]: r for r in seeds if r["quantity"] == "near_wall_velocity_x"}
    assert set(vx) == {"1", "2"}
    ratios = [float(r["dcdem_over_dem"]) for r in vx.values()]
    for r in vx.values():
        assert float(r["dcdem_over_dem"]) == pytest.approx(float(r["dcdem"]) / float(r["dem"]), rel=1e-5)
        assert 0.1 < float(r["dem"]) < 0.5  # |V_x| near walls moving at 0.5 m/s
    with open(folder / "shear_ensemble.csv", newline="") as f:
        ens = {r["claim"]: r for r in csv.DictReader(f)}
    c = ens["larger near-wall velocity_x with DCDEM"]
    # the ensemble row is the mean of the per-seed ratios, its interval the t interval (1 dof)
    assert float(c["value"]) == pytest.approx(np.mean(ratios), rel=1e-5)
    se = np.std(ratios, ddof=1) / np.sqrt(2)
    assert float(c["low_95"]) == pytest.approx(np.mean(ratios) - 12.706 * se, rel=1e-4, abs=1e-5)
    assert c["agree"] == ("yes" if float(c["low_95"]) > 1 else "no")
    with open(folder / "shear_steady.csv", newline="") as f:
        tests = list(csv.DictReader(f))
    assert {r["runs"] for r in tests} == {"ensemble", "seed 1"}
    assert {r["quantity"] for r in tests} == set(crit.STEADY_SERIES)
    # each verdict is the drift against its 95% interval (Student's t on the error bar's dof)
    for r in tests:
        members = int(r["members"])
        dof = members - 1 if members > 1 else 3  # 3: five block averages of one series
        assert (r["steady"] == "yes") == (abs(float(r["drift"])) <= steady.t95(dof) * float(r["drift_standard_error"]))
    # 10 s from the linear profile: the kinetic energy falls, by more than its error bar at the start
    first = [r for r in tests if r["runs"] == "ensemble" and r["quantity"] == "kinetic_energy" and float(r["start"]) == 0]
    assert len(first) == 2 and all(float(r["drift"]) < 0 and r["steady"] == "no" for r in first)


# ----------------------------------------------------------------- the criteria on made-up seeds
def test_larger_agrees_only_when_the_interval_lies_above_one():
    dem = np.ones(8)
    clear = crit.ratio_interval(1.10 + 0.01 * np.arange(8), dem)
    assert clear["mean"] == pytest.approx(1.135) and crit.larger(clear)
    # the three seeds: 1.045, 0.996, 1.067 (|V_x|): the mean is above 1, the interval is not
    three = crit.ratio_interval([1.045, 0.996, 1.067], [1.0, 1.0, 1.0])
    assert three["mean"] == pytest.approx(1.036) and three["low"] < 1 < three["high"] and not crit.larger(three)
    assert three["se"] == pytest.approx(np.std([1.045, 0.996, 1.067], ddof=1) / np.sqrt(3))
    assert three["high"] - three["mean"] == pytest.approx(4.303 * three["se"])
    below = crit.ratio_interval(0.9 + 0.01 * np.arange(8), dem)
    assert below["high"] < 1 and not crit.larger(below)


def test_the_volume_fraction_difference_and_its_bootstrap_interval():
    y = np.linspace(0, 1, 25)
    base = 0.45 + 0.05 * np.cos(2 * np.pi * y)
    rng = np.random.default_rng(0)
    same = [base + 0.002 * rng.normal(size=25) for _ in range(8)]
    other = [base + 0.002 * rng.normal(size=25) for _ in range(8)]
    d = crit.solid_fraction_difference(same, other)
    assert d["value"] < 0.01 and d["low"] <= d["value"] <= d["high"] < crit.MINOR_FRACTION and crit.minor(d)
    assert crit.solid_fraction_difference(same, other) == d  # a fixed generator: the same interval
    shifted = [p + 0.07 for p in other]  # 0.07 on a mean of ~0.5: 14% of the fraction
    big = crit.solid_fraction_difference(same, shifted)
    assert big["value"] == pytest.approx(0.07 / np.mean(shifted), rel=0.05) and not crit.minor(big)


def test_the_averaging_window_falls_back_to_the_last_seconds_when_nothing_is_steady():
    assert crit.averaging_window(250.0, 400.0, 100.0) == (250.0, 400.0, True)
    assert crit.averaging_window(None, 400.0, 100.0) == (300.0, 400.0, False)
    y = np.linspace(0.02, 0.98, 25)
    wall = crit.near_wall_bins(y, 1.0, 0.02)  # within 2 diameters = 0.08 m of a wall
    assert wall.sum() == 4 and wall[0] and wall[1] and wall[-1] and not wall[2]
    prof = np.array([-0.4, -0.3, 0.0, 0.3, 0.4])
    assert crit.near_wall(prof, np.array([1, 1, 0, 1, 1], bool), "velocity_x") == pytest.approx(0.35)
