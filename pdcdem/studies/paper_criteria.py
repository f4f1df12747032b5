"""How the paper study judges the shear cell's claims over an ensemble of seeds.

Fixed in code before the ensemble was run (issue 20), and not to be changed after its numbers
are seen: the report names the commit that last changed this file and says whether that was
before the runs it reports.

- Near the walls: the profile bins whose centre lies within NEAR_WALL_DIAMETERS grain
  diameters of either wall (the paper's "near the walls"); |V_x| and |spin| there, because
  both change sign between the walls.
- Averaging window: from the earliest time at which the ensemble is statistically steady
  (pdcdem/analysis/steady.py: every STEADY_SERIES quantity of both methods, drift across the
  window within its 95% interval of zero, over seeds) to the end of the ensemble runs. When
  no window of at least the plan's minimum is steady, the last `fallback` seconds are used
  and every shear claim says that it was judged on a transient.
- "DCDEM larger": per seed, the ratio DCDEM/DEM of the near-wall value averaged over the
  window (same seed, same initial packing); over seeds, the mean ratio with its standard
  error and a Student-t 95% interval. Agrees only if the whole interval lies above 1 (it
  excludes the opposite sign); an interval across 1 does not decide, and is not agreement.
- "Minor effect on the volume fraction": the mean over the bins of |phi_DCDEM - phi_DEM| of
  the ensemble-mean profiles, over the mean fraction; its 95% interval by a bootstrap over
  seeds (paired: a seed's two runs are drawn together). Agrees only if the interval's upper
  end is below MINOR_FRACTION.
"""
from __future__ import annotations

import numpy as np

from ..analysis.steady import t95

NEAR_WALL_DIAMETERS = 2.0
STEADY_SERIES = ("kinetic_energy", "velocity_x", "temperature", "solid_fraction", "spin")
LARGER = ("velocity_x", "temperature", "spin")  # the claims "DCDEM larger near the walls"
MINOR_FRACTION = 0.10
BOOTSTRAP_SAMPLES = 4000
BOOTSTRAP_SEED = 20  # a fixed generator: the same runs give the same interval


def near_wall_bins(y, ly, radius) -> np.ndarray:
    """Bins whose centre y lies within NEAR_WALL_DIAMETERS diameters of either wall."""
    reach = NEAR_WALL_DIAMETERS * 2 * radius
    return (y < reach) | (y > ly - reach)


def near_wall(profile, wall, quantity) -> np.ndarray:
    """Mean over the near-wall bins (last axis) of |value| (V_x, spin) or of the value."""
    v = np.abs(profile) if quantity in ("velocity_x", "spin") else profile
    return np.nanmean(v[..., wall], axis=-1)


def ratio_interval(dcdem, dem) -> dict:
    """Per-seed ratios dcdem[i]/dem[i]; their mean, standard error and 95% interval."""
    r = np.asarray(dcdem, float) / np.asarray(dem, float)
    n = len(r)
    se = float(np.std(r, ddof=1) / np.sqrt(n)) if n > 1 else float("inf")
    half = t95(n - 1) * se
    mean = float(r.mean())
    return {"ratios": r.tolist(), "seeds": n, "mean": mean, "se": se, "low": mean - half, "high": mean + half}


def larger(interval) -> bool:
    """DCDEM larger: the whole 95% interval of the ratio lies above 1."""
    return bool(interval["low"] > 1.0)


def profile_difference(phi_dcdem, phi_dem) -> float:
    """Mean over bins of |difference| of the seed-mean profiles [seed, bin], over the mean fraction."""
    a, b = np.nanmean(phi_dcdem, axis=0), np.nanmean(phi_dem, axis=0)
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.mean(np.abs(a[ok] - b[ok])) / np.mean(b[ok]))


def solid_fraction_difference(phi_dcdem, phi_dem) -> dict:
    """profile_difference of the ensemble, with a paired bootstrap 95% interval over seeds."""
    phi_dcdem, phi_dem = np.asarray(phi_dcdem, float), np.asarray(phi_dem, float)
    n = len(phi_dem)
    value = profile_difference(phi_dcdem, phi_dem)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws = rng.integers(0, n, size=(BOOTSTRAP_SAMPLES, n))
    boot = np.array([profile_difference(phi_dcdem[d], phi_dem[d]) for d in draws])
    low, high = np.percentile(boot, [2.5, 97.5])
    return {"value": value, "low": float(low), "high": float(high), "seeds": n,
            "mean_fraction": float(np.nanmean(phi_dem))}


def minor(difference) -> bool:
    """Minor effect: the interval's upper end below MINOR_FRACTION of the mean fraction."""
    return bool(difference["high"] < MINOR_FRACTION)


def averaging_window(settled_at, end: float, fallback: float) -> tuple[float, float, bool]:
    """(start, end, steady): from the steady start, else the last `fallback` s (a transient)."""
    if settled_at is None:
        return end - fallback, end, False
    return float(settled_at), end, True
