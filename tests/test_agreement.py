"""The bench's LAMMPS agreement check (pdcdem/bench.py check_agreement, agreement_verdict): its
verdict logic on synthetic numbers, and the reading of the runs' series."""
import math

import pytest

from pdcdem import bench


def check(z=(1.90, 0.02, 1.88, 0.02), p=(880.0, 20.0, 860.0, 20.0), same=(1e-4, 2e-3), mu=0.5):
    """A check_agreement result: (pdcdem mean, error, LAMMPS mean, error) of each quantity."""
    def side(i):
        return {"contacts_per_grain": z[2 * i], "contacts_per_grain_error": z[2 * i + 1], "pressure": p[2 * i],
                "pressure_error": p[2 * i + 1], "samples": 13600}
    return {"n": 1428, "steps": 40000, "every": 10, "early_steps": 100, "starts": 4, "dropped": 6666, "mu": mu,
            "same_law": list(bench.CHECK_SAME_LAW), "same_tolerance": bench.CHECK_SAME, "t": bench.CHECK_T,
            "resolution_limit": bench.CHECK_RESOLUTION, "same_samples": 10, "same_contacts_per_grain": same[0],
            "same_pressure": same[1], "early_samples": 10, "early_contacts_per_grain": -0.003,
            "early_pressure": -0.005, "pdcdem": side(0), "lammps": side(1)}


def test_ratio_error_is_first_order_in_the_two_means():
    (_, d, s, _), (_, dp, sp, _) = bench.agreement_late(check())
    assert d == pytest.approx(1.88 / 1.90 - 1, rel=1e-12)
    assert s == pytest.approx(1.88 / 1.90 * math.hypot(0.02 / 1.90, 0.02 / 1.88), rel=1e-12)
    assert sp == pytest.approx(860 / 880 * math.hypot(20 / 880, 20 / 860), rel=1e-12)


def test_agree_when_within_t_sigma_and_resolved():
    ch = check()  # pressure -2.3% +- 3.2%: 2.45 sigma = 7.8% < 10%
    assert [x[3] for x in bench.agreement_late(ch)] == ["agree", "agree"]
    text = bench.agreement_verdict(ch)
    assert "**they agree** within 7.8% (2.45 standard errors)" in text
    assert "the two codes run the same trajectory" in text and "pressure -2.3% +- 3.2%" in text


def test_differ_beyond_t_sigma():
    ch = check(p=(880.0, 15.0, 750.0, 15.0))  # -14.8% +- 2.2%
    assert [x[3] for x in bench.agreement_late(ch)] == ["agree", "differ"]
    assert bench.agreement_verdict(ch).endswith(": **they differ** (pressure beyond 2.45 standard errors).")


def test_at_the_threshold():
    """|d| = t sigma exactly is not a difference; a hair beyond is."""
    a, e = 1000.0, 10.0
    sigma = lambda b: b / a * math.hypot(e / a, e / b)  # noqa: E731
    b = a * (1 - 0.05)
    for _ in range(60):  # b with 1 - b/a = t sigma(b), by fixed point
        b = a * (1 - bench.CHECK_T * sigma(b))
    ch = check(p=(a, e, b * (1 + 1e-9), e))
    assert bench.agreement_late(ch)[1][3] == "agree"
    ch = check(p=(a, e, b * (1 - 1e-6), e))
    assert bench.agreement_late(ch)[1][3] == "differ"


def test_unresolved_when_the_error_bar_is_too_wide():
    ch = check(p=(880.0, 40.0, 860.0, 40.0))  # -2.3% +- 6.4%: 2.45 sigma = 16% > 10%
    assert bench.agreement_late(ch)[1][3] == "unresolved"
    text = bench.agreement_verdict(ch)
    assert "cannot resolve less than 16%" in text and "**not a verdict**" in text and "agree**" not in text


def test_same_law_off_the_trajectory_is_said():
    text = bench.agreement_verdict(check(same=(1e-4, 0.0101)))
    assert "the two codes **do not run** the same trajectory" in text and "pressure +1.01%" in text


def test_an_earlier_benchs_check_is_no_verdict():
    old = {"n": 1428, "steps": 6000, "every": 10, "early_steps": 200, "mu": 0.5, "early_contacts_per_grain": -0.013,
           "early_pressure": -0.018,
           "pdcdem": {"contacts_per_grain": 1.966, "contacts_per_grain_error": 0.041, "pressure": 896.3,
                      "pressure_error": 39.0},
           "lammps": {"contacts_per_grain": 1.834, "contacts_per_grain_error": 0.040, "pressure": 761.6,
                      "pressure_error": 36.0}}
    text = bench.agreement_verdict(old)
    assert "pressure -15.0%" in text and "not a verdict" in text
    assert bench.agreement_text([old])[-1].startswith("- mu = 0.5: an earlier bench's check")


def test_page_text_has_the_table_and_both_verdicts():
    lines = bench.agreement_text([check(), check(mu=0.0, p=(365.0, 4.0, 364.0, 4.0))])
    rows = [ln for ln in lines if ln.startswith("| 0")]
    assert rows == ["| 0.5 | +0.01% | +0.20% | 1.900 +- 0.020 | 1.880 +- 0.020 | 880 +- 20 N/m | 860 +- 20 N/m |",
                    "| 0 | +0.01% | +0.20% | 1.900 +- 0.020 | 1.880 +- 0.020 | 365 +- 4 N/m | 364 +- 4 N/m |"]
    assert sum(ln.startswith("- mu = ") for ln in lines) == 2


def test_series_keeps_the_runs_row_of_a_step_written_twice():
    """LAMMPS's next `run` prints its set-up row at the last step of the one before; the run's own
    row is kept, and the rows outside (first, last] dropped."""
    rows = [(0, 1.45, 463.0), (10, 1.5, 470.0), (20, 1.55, 480.0), (20, 0.94, 495.0), (30, 1.6, 490.0)]
    assert bench._series(rows, 0, 20) == {10: (10, 1.5, 470.0), 20: (20, 1.55, 480.0)}


def test_mean_error_of_independent_starts():
    m, e = bench._mean_error([800.0, 900.0, 850.0, 870.0])
    assert m == 855.0 and e == pytest.approx(math.sqrt(((55**2) + 45**2 + 5**2 + 15**2) / 3) / 2, rel=1e-12)


def test_lees_edwards_deck_starts_the_tilt_one_step_ahead():
    """fix deform tilts the box after a step's forces: the deck leads the tilt by gamma_dot L_y dt so
    that the forces of every step see the seam's images where pdcdem has them."""
    from pdcdem.io import lammps
    lines = lammps.deck(k_n=5e5, k_t=4e5, mu=0.5, beta=0.07, ct_ratio=0.9, mass=1.2, areal_density=1000.0, dt=2e-4,
                        skin=0.006, boundary="lees_edwards", shear_rate=2.0, warm=30, steps=10, repeats=1).splitlines()
    lead = lines.index("variable lead equal 2.0*ly*dt")
    assert lines[lead + 1] == "change_box all xy final ${lead} units box"
    assert lines.index("timestep 0.0002") < lead < lines.index("run 30")
    walls = lammps.deck(k_n=5e5, k_t=4e5, mu=0.5, beta=0.07, ct_ratio=0.9, mass=1.2, areal_density=1000.0, dt=2e-4,
                        skin=0.006, boundary="walls", walls=((0.0, -0.5), (1.0, 0.5)), warm=1, steps=1, repeats=1)
    assert "change_box" not in walls
