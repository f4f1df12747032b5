"""The paper study as a user runs it: `python -m pdcdem study paper --quick` writes a report
whose numbers are finite, whose figures exist and whose CSVs parse (issue 5)."""
import csv
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The quick study runs ~20 impacts and 2 x 10 s of shear cell, two at a time: a few minutes on an
# idle machine, but it was seen to take 15 min on a shared one; a slow machine should not fail it.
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
    for section in ("## The paper's claims", "## Oblique impact", "## Normal impact", "## Soft oblique impact",
                    "## Shear cell", "## Runs"):
        assert section in report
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
    assert {"claims.csv", "impact_summary.csv", "normal_stiffness.csv", "soft_impact.csv",
            "shear_profiles.csv"} <= set(names)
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
