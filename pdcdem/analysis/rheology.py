"""The inertial number, the wall speed that sets it, and the fits of mu(I) and phi(I) (pure numpy).

Units are 2D: P is a force per unit length [N/m] and rho the grains' material areal density
[kg/m^2] (mass over disk area), so that sqrt(P / rho) is a speed and

    I = gamma_dot d sqrt(rho / P)

is dimensionless, as in 3D with P [Pa] and rho [kg/m^3]. The stiffness number is
kappa = k_n / P (2D: k_n [N/m] per overlap length, P [N/m]); the mean overlap is about d / kappa.

Fits (weighted least squares, weights 1 / error^2):
- mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1). For a fixed I_0 the model is linear in
  (mu_s, mu_2): mu = mu_s (1 - g) + mu_2 g with g = I / (I + I_0). A grid over ln I_0 with
  the linear solve at each node finds the global minimum; Gauss-Newton steps on
  (mu_s, mu_2, ln I_0) from there refine it, and the inverse of J^T W J at the minimum is the
  covariance (scaled by the reduced chi^2 when that exceeds 1: error bars that do not account
  for the scatter are widened, never narrowed). An I_0 at the edge of the grid means the data
  do not bound it (no curvature seen): `bounded` is False then.
- phi(I) = phi_max - a I: weighted linear least squares, covariance as above.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def sqrt_pressure_speed(pressure: float, rho: float) -> float:
    """sqrt(P / rho) [m/s]: the speed scale of a pack under pressure P."""
    return math.sqrt(pressure / rho)


def inertial_number(shear_rate, diameter: float, rho: float, pressure):
    """I = |gamma_dot| d sqrt(rho / P); NaN where P <= 0."""
    p = np.asarray(pressure, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(np.asarray(shear_rate, float)) * diameter * np.sqrt(rho / np.where(p > 0, p, np.nan))


def shear_rate_for(inertial: float, diameter: float, rho: float, pressure: float) -> float:
    """gamma_dot that gives the inertial number I at pressure P: I sqrt(P / rho) / d."""
    return inertial * sqrt_pressure_speed(pressure, rho) / diameter


def shear_band(y_over_h, u_over_v, d_over_h: float) -> dict:
    """Where a steady velocity profile shears: the local shear rate s = d(u/V)/d(y/H)
    (central differences over the bins inside the cell, 0 <= y/H <= 1, with a finite
    velocity; 1 everywhere for uniform shear) and the band where s exceeds half its maximum.
    Returns the band's total width (over H and in mean diameters: the sum of the widths of
    its bins, each bin the spacing of the centres), its extent (lowest and highest bin
    centre, over H), the maximum s and the share of u/V's change across the cell that
    happens inside the band. NaNs if fewer than 3 bins qualify."""
    y, u = np.asarray(y_over_h, float), np.asarray(u_over_v, float)
    ok = np.isfinite(u) & (y >= 0.0) & (y <= 1.0)
    y, u = y[ok], u[ok]
    nan = float("nan")
    if len(y) < 3:
        return {"width": nan, "width_d": nan, "low": nan, "high": nan, "max_rate": nan, "share": nan}
    s = np.gradient(u, y)
    top = float(np.max(s))
    band = s > 0.5 * top
    dy = np.gradient(y)
    width = float(dy[band].sum())
    # u's change carried inside the band: the rate integrated over its bins, over the total
    share = float((s * dy)[band].sum() / (s * dy).sum()) if (s * dy).sum() > 0 else nan
    return {"width": width, "width_d": width / d_over_h, "low": float(y[band].min()), "high": float(y[band].max()),
            "max_rate": top, "share": share}


def mu_of_i(i, mu_s: float, mu_2: float, i_0: float):
    """mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1)."""
    i = np.asarray(i, float)
    return mu_s + (mu_2 - mu_s) * i / (i + i_0)


@dataclass(frozen=True)
class Fit:
    """A least-squares fit: parameter names, values, standard errors, covariance, chi^2, dof."""
    names: tuple
    values: tuple
    errors: tuple
    covariance: np.ndarray
    chi2: float
    dof: int
    bounded: bool = True  # False: a parameter ran to the edge of its search range

    def __getitem__(self, name):
        return self.values[self.names.index(name)]

    def error(self, name):
        return self.errors[self.names.index(name)]


def _weights(y, err):
    err = np.asarray(err, float) if err is not None else np.ones_like(y)
    if np.any(~np.isfinite(err)) or np.any(err <= 0):
        raise ValueError("every error bar must be finite and > 0")
    return 1.0 / err ** 2


def _scaled_cov(jtwj, chi2, dof):
    cov = np.linalg.inv(jtwj)
    if dof > 0 and chi2 / dof > 1.0:
        cov = cov * (chi2 / dof)
    return cov


def fit_linear(x, y, err=None) -> Fit:
    """y = c0 + c1 x, weighted; returns names (c0, c1)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2:
        raise ValueError(f"a line needs at least 2 points, not {len(x)}")
    w = _weights(y, err)
    a = np.stack([np.ones_like(x), x], 1)
    jtwj = a.T @ (w[:, None] * a)
    coef = np.linalg.solve(jtwj, a.T @ (w * y))
    chi2 = float(np.sum(w * (y - a @ coef) ** 2))
    dof = len(x) - 2
    cov = _scaled_cov(jtwj, chi2, dof)
    return Fit(("c0", "c1"), tuple(map(float, coef)), tuple(map(float, np.sqrt(np.diag(cov)))), cov, chi2, dof)


def fit_phi_i(i, phi, err=None) -> Fit:
    """phi(I) = phi_max - a I: names (phi_max, a)."""
    f = fit_linear(i, phi, err)
    jac = np.diag([1.0, -1.0])
    cov = jac @ f.covariance @ jac.T
    return Fit(("phi_max", "a"), (f.values[0], -f.values[1]), f.errors, cov, f.chi2, f.dof)


I0_RANGE = (1e-4, 10.0)  # the grid over I_0: beyond it the data cannot tell I_0 apart


def fit_mu_i(i, mu, err=None, grid: int = 400, iterations: int = 30) -> Fit:
    """mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1): names (mu_s, mu_2, I_0); at least 4 points."""
    i, mu = np.asarray(i, float), np.asarray(mu, float)
    if len(i) < 4:
        raise ValueError(f"mu(I) has 3 parameters: it needs at least 4 points, not {len(i)}")
    if np.any(i <= 0):
        raise ValueError("every inertial number must be > 0")
    w = _weights(mu, err)

    def linear(i0):
        g = i / (i + i0)
        a = np.stack([1.0 - g, g], 1)
        ata = a.T @ (w[:, None] * a)
        coef = np.linalg.solve(ata, a.T @ (w * mu))
        return coef, float(np.sum(w * (mu - a @ coef) ** 2))

    lo, hi = (math.log(v) for v in I0_RANGE)
    nodes = np.linspace(lo, hi, grid)
    chis = [linear(math.exp(t))[1] for t in nodes]
    k = int(np.argmin(chis))
    t = nodes[k]
    (ms, m2), chi2 = linear(math.exp(t))
    p = np.array([ms, m2, t])

    def model(p):
        g = i / (i + math.exp(p[2]))
        return p[0] + (p[1] - p[0]) * g

    def jacobian(p):
        i0 = math.exp(p[2])
        g = i / (i + i0)
        dg_dt = -i * i0 / (i + i0) ** 2
        return np.stack([1.0 - g, g, (p[1] - p[0]) * dg_dt], 1)

    lam = 1e-3
    for _ in range(iterations):  # Levenberg-Marquardt steps from the grid's minimum
        r = mu - model(p)
        j = jacobian(p)
        jtwj = j.T @ (w[:, None] * j)
        step = np.linalg.solve(jtwj + lam * np.diag(np.diag(jtwj) + 1e-300), j.T @ (w * r))
        trial = p + step
        trial[2] = min(max(trial[2], lo), hi)
        chi_t = float(np.sum(w * (mu - model(trial)) ** 2))
        if chi_t <= chi2:
            p, chi2, lam = trial, chi_t, lam * 0.3
            if np.max(np.abs(step)) < 1e-10:
                break
        else:
            lam *= 10.0
    j = jacobian(p)
    jtwj = j.T @ (w[:, None] * j)
    dof = len(i) - 3
    bounded = lo + 1e-6 < p[2] < hi - 1e-6 and k not in (0, grid - 1)
    try:
        cov_t = _scaled_cov(jtwj, chi2, dof)
    except np.linalg.LinAlgError:
        cov_t = np.full((3, 3), np.inf)
        bounded = False
    i0 = math.exp(p[2])
    jac = np.diag([1.0, 1.0, i0])  # from ln I_0 to I_0
    cov = jac @ cov_t @ jac.T
    errors = tuple(float(math.sqrt(v)) if np.isfinite(v) and v >= 0 else float("inf") for v in np.diag(cov))
    return Fit(("mu_s", "mu_2", "I_0"), (float(p[0]), float(p[1]), i0), errors, cov, float(chi2), dof, bool(bounded))
