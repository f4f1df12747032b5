"""Linear spring-dashpot normal force (paper eq. 1) and Coulomb-capped tangential spring (eq. 2).

`law` is a float64 array laid out by the LAW_* indices so every kernel takes the same
parameters. Forces are scalars along the contact normal n (outward from the grain the force
acts on) and tangent t = (-n_y, n_x); a positive normal force pushes the grain away.
"""
import math

import numpy as np
from numba import njit

LAW_KN, LAW_KT, LAW_BETA_N, LAW_CT_RATIO, LAW_MU, LAW_CLIP = range(6)
LAW_SIZE = 6


def damping_beta(e_n: float) -> float:
    """C_n = beta * sqrt(m* k_n): the dashpot that gives restitution e_n (SPEC section 2)."""
    ln_e = math.log(e_n)
    return -2.0 * ln_e / math.sqrt(math.pi**2 + ln_e**2)


def make_law(k_n, e_n, mu, k_t, ct_ratio, clip_tensile) -> np.ndarray:
    law = np.zeros(LAW_SIZE)
    law[LAW_KN], law[LAW_KT], law[LAW_MU] = k_n, k_t, mu
    law[LAW_BETA_N], law[LAW_CT_RATIO] = damping_beta(e_n), ct_ratio
    law[LAW_CLIP] = 1.0 if clip_tensile else 0.0
    return law


@njit(inline="always")
def damping_n(law, m_eff):
    return law[LAW_BETA_N] * math.sqrt(m_eff * law[LAW_KN])


@njit(inline="always")
def normal_force(law, c_n, dx, vn):
    """F_n = k_n dx + C_n v_n, with v_n the approach speed (> 0 closing)."""
    f = law[LAW_KN] * dx + c_n * vn
    if law[LAW_CLIP] != 0.0 and f < 0.0:
        f = 0.0
    return f


@njit(inline="always")
def tangential_force(law, c_n, fn, xi, vt):
    """Tangential force along t from the stick spring xi, capped at mu |F_n|.

    Returns (force, xi after a slip reset): on sliding the spring is set to the Coulomb
    limit so it does not keep growing (SPEC section 2).
    """
    k_t = law[LAW_KT]
    trial = k_t * xi + law[LAW_CT_RATIO] * c_n * vt
    cap = law[LAW_MU] * abs(fn)
    if abs(trial) > cap:
        if k_t > 0.0:
            xi = math.copysign(cap / k_t, trial)
        return -math.copysign(cap, trial), xi
    return -trial, xi


@njit(inline="always")
def sliding(law, c_n, fn, xi, vt):
    """True when the tangential force sits at its Coulomb cap (the test of tangential_force)."""
    return abs(law[LAW_KT] * xi + law[LAW_CT_RATIO] * c_n * vt) > law[LAW_MU] * abs(fn)


@njit(inline="always")
def normal_dashpot_power(law, fn, dx, vn):
    """Power the normal dashpot takes out of a contact (energy ledger): (F_n - k_n dx) v_n,
    C_n v_n^2 unclipped, and what it really takes when the tensile force is clipped."""
    return (fn - law[LAW_KN] * dx) * vn


@njit(inline="always")
def tangential_loss(law, ft, vt, dt, xi_old, xi):
    """Energy the tangential force took from the relative motion in a step of dt and the
    spring did not keep (energy ledger): -F_t v_t dt - k_t (xi^2 - xi_old^2)/2. About
    C_t v_t^2 dt while sticking; the slip work mu|F_n||v_t| dt while sliding, negative
    when a reset to the Coulomb limit loads the spring beyond its stick displacement."""
    return -ft * vt * dt - 0.5 * law[LAW_KT] * (xi * xi - xi_old * xi_old)


@njit(inline="always")
def reduced_mass(ma, mb):
    if not math.isfinite(mb):
        return ma
    return ma * mb / (ma + mb)
