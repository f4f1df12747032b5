"""The steady-state test (pdcdem/analysis/steady.py) on synthetic series whose answer is known:
correlated noise about a constant is steady, the same noise on a slope or a decaying
transient is not, and `settling` finds when a transient has died out."""
import numpy as np
import pytest

from pdcdem.analysis import steady


def ar1(rng, n, phi=0.8, sigma=1.0):
    """Stationary AR(1) noise (correlation time ~ 1/(1 - phi) samples), unit marginal variance."""
    e = rng.normal(0.0, sigma * np.sqrt(1 - phi * phi), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


def test_block_means_end_at_the_last_sample():
    x = np.arange(11.0)  # 11 samples in 5 blocks of 2: the first sample is dropped
    assert steady.block_means(x, 5).tolist() == [1.5, 3.5, 5.5, 7.5, 9.5]
    with pytest.raises(ValueError, match="cannot make"):
        steady.block_means(x[:3], 5)


def test_a_stationary_series_is_steady_and_a_drifting_one_is_not():
    rng = np.random.default_rng(7)
    t = np.arange(400.0)
    accepted = rejected = 0
    for _ in range(40):
        noise = 0.1 * ar1(rng, len(t))
        accepted += steady.drift(t, 1.0 + noise, 0.0).steady
        # a drift of 0.3 over the window: three times the noise, as a slow transient would be
        rejected += not steady.drift(t, 1.0 + noise - 0.3 * t / t[-1], 0.0).steady
    # a 2-sigma test with 3 degrees of freedom accepts most stationary series; the drift is seen
    assert accepted >= 30, accepted
    assert rejected >= 36, rejected


def test_the_error_bars_and_drift_of_a_line_are_exact():
    t = np.linspace(0.0, 10.0, 101)
    d = steady.drift(t, 2.0 + 0.5 * t, 0.0)
    assert d.drift == pytest.approx(5.0) and d.drift_error == pytest.approx(0.0, abs=1e-12)
    assert not d.steady and d.relative_drift == pytest.approx(5.0 / d.mean)
    d = steady.drift(t, np.full_like(t, 3.0), 0.0)
    assert d.mean == 3.0 and d.drift == pytest.approx(0.0, abs=1e-12) and d.error == 0.0


def test_an_ensemble_of_stationary_members_is_steady_and_of_drifting_ones_is_not():
    rng = np.random.default_rng(3)
    t = np.arange(200.0)
    flat = np.array([1.0 + 0.1 * ar1(rng, len(t)) for _ in range(8)])
    e = steady.ensemble_drift(t, flat, 0.0)
    assert e.members == 8 and e.steady
    assert e.mean == pytest.approx(1.0, abs=3 * e.error + 1e-3)
    # 8 members resolve a drift that one member's noise hides: 0.1 over the window, the noise's size
    sloped = flat - 0.1 * t / t[-1]
    assert not steady.ensemble_drift(t, sloped, 0.0).steady
    assert steady.ensemble_drift(t, sloped, 0.0).drift == pytest.approx(-0.1, abs=0.04)


def test_settling_finds_the_end_of_a_decaying_transient():
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 2000.0, 10.0)
    tau = 150.0
    members = np.array([0.2 + 0.8 * np.exp(-t / tau) + 0.02 * ar1(rng, len(t), phi=0.5) for _ in range(8)])
    s = steady.settling(t, {"energy": members}, starts=np.arange(0.0, 1900.0, 100.0), min_window=400.0)
    # the ensemble resolves a drift of ~0.003 over a window: the transient 0.8 exp(-t/tau) is
    # seen for 5 tau or more (0.8 exp(-5) = 0.005), so no start before that passes, and one does
    # where what is left of it is below the error bar
    assert s.start is not None and s.start >= 5 * tau, s.start
    assert all(not s.tests[b]["energy"].steady for b in s.tests if b < 5 * tau)
    assert 0.8 * np.exp(-s.start / tau) < s.tests[s.start]["energy"].drift_error
    # a series that never settles (a steady decline) gives None
    never = steady.settling(t, {"x": 1.0 - t / 4000.0 + 0.001 * rng.normal(size=len(t))},
                            starts=np.arange(0.0, 1900.0, 100.0), min_window=400.0)
    assert never.start is None and max(never.tests) == 1500.0


def test_t95_is_students_quantile():
    assert steady.t95(1) == 12.706 and steady.t95(7) == 2.365 and steady.t95(1000) == 1.96
    assert steady.t95(0) == float("inf")
