"""The composed contact law: the functions the geometry kernels call, and its `Law` bundle.

Forces are scalars along the contact normal n (outward from the grain the force acts on) and
the tangent t = (-n_y, n_x); a positive normal force pushes the grain away. v_n > 0 closes
the contact; v_t is the slip of the grain's material against its partner's along t.
"""
import math
from collections import namedtuple

from numba import njit

from . import damping, normal, tangential

SUBMODELS = {"normal": normal, "damping": damping, "tangential": tangential}
# The Law bundle: every sub-model's parameters, one field each (numba reads it as a struct).
Law = namedtuple("Law", [p for m in SUBMODELS.values() for p in m.PARAMS])
# floats of history per contact; the spring lists (physics/history.py) keep one per slot
HISTORY_SIZE = sum(m.HISTORY for m in SUBMODELS.values())
assert HISTORY_SIZE == 1, "physics/history.py stores one float (xi) per contact slot"
damping_beta = damping.beta
# The kernels are handed the law as one float64 array (law_array; a tuple of floats costs the
# dispatcher a lookup per field) and rebuild the bundle with law_of; both read this order.
assert Law._fields == ("k_n", "beta_n", "ct_ratio", "clip_tensile", "k_t", "mu", "slip_force"), \
    "a sub-model's new parameter must be added to law_of below"


def law_array(law: Law):
    import numpy as np
    return np.array(law, np.float64)


@njit(inline="always")
def law_of(a):
    """The Law bundle from law_array's array (in compiled code: free)."""
    return Law(a[0], a[1], a[2], a[3], a[4], a[5], a[6])


def make_law(k_n, e_n, mu, k_t, ct_ratio, clip_tensile, slip_reset: str = "spring") -> Law:
    if slip_reset not in ("spring", "force"):
        raise ValueError(f"contact.slip_reset {slip_reset!r}: expected 'spring' or 'force'")
    return Law(k_n=float(k_n), beta_n=damping.beta(e_n), ct_ratio=float(ct_ratio),
               clip_tensile=1.0 if clip_tensile else 0.0, k_t=float(k_t), mu=float(mu),
               slip_force=1.0 if slip_reset == "force" else 0.0)


def law_from_scene(contact) -> Law:
    """The law of a scene's [contact] section, with its derived defaults: k_t from Poisson's
    ratio, k_t = k_n 2 (1 - nu) / (2 - nu), and C_t / C_n = sqrt(k_t / k_n) (docs/model.md)."""
    c = contact
    k_t = c.k_t if c.k_t is not None else c.k_n * 2 * (1 - c.poisson) / (2 - c.poisson)
    ct_ratio = c.damping_t_ratio if c.damping_t_ratio is not None else math.sqrt(k_t / c.k_n)
    return make_law(c.k_n, c.e_n, c.mu, k_t, ct_ratio, c.clip_tensile, c.slip_reset)


@njit(inline="always")
def reduced_mass(ma, mb):
    """m* of a pair; a partner of infinite mass (a wall, a wall grain) leaves the other's."""
    if not math.isfinite(mb):
        return ma
    if not math.isfinite(ma):
        return mb
    return ma * mb / (ma + mb)


@njit(inline="always")
def damping_n(law, m_eff):
    """C_n of a contact of reduced mass m_eff (computed once per pair, used by its points)."""
    return damping.coefficient(law, m_eff)


@njit(inline="always")
def normal_force(law, c_n, dx, vn):
    """F_n = spring(dx) + C_n v_n, clipped when the law forbids tension."""
    return damping.clipped(law, normal.spring_force(law, dx) + c_n * vn)


@njit(inline="always")
def tangential_force(law, c_n, fn, xi, vt):
    """(F_t, xi after a slip reset) for the stretch xi (already advanced by this step's slip)."""
    return tangential.force(law, damping.tangential_coefficient(law, c_n), fn, xi, vt)


@njit(inline="always")
def sliding(law, c_n, fn, xi, vt):
    return tangential.sliding(law, damping.tangential_coefficient(law, c_n), fn, xi, vt)


@njit(inline="always")
def normal_energy(law, dx):
    """Energy stored in the normal spring at overlap dx (energy ledger)."""
    return normal.spring_energy(law, dx)


@njit(inline="always")
def tangential_energy(law, xi):
    """Energy stored in the tangential spring at stretch xi (energy ledger)."""
    return tangential.spring_energy(law, xi)


@njit(inline="always")
def spring_energy(law, dx, xi):
    """Energy stored in a contact at overlap dx and stretch xi (energy ledger)."""
    return normal_energy(law, dx) + tangential_energy(law, xi)


@njit(inline="always")
def dashpot_power(law, fn, dx, vn):
    """Power the normal dashpot takes out of a contact (energy ledger): (F_n - spring) v_n,
    C_n v_n^2 unclipped, and what it really takes when the tensile force is clipped."""
    return (fn - normal.spring_force(law, dx)) * vn


@njit(inline="always")
def tangential_loss(law, ft, vt, dt, xi_old, xi):
    """Energy the tangential force took from the relative motion in a step of dt and the
    spring did not keep (energy ledger): -F_t v_t dt - (U_t(xi) - U_t(xi_old)). About
    C_t v_t^2 dt while sticking; the slip work mu|F_n||v_t| dt while sliding, negative
    when a reset to the Coulomb limit loads the spring beyond its stick displacement."""
    return -ft * vt * dt - tangential_energy_change(law, xi_old, xi)


@njit(inline="always")
def tangential_energy_change(law, xi_old, xi):
    return tangential.spring_energy_change(law, xi_old, xi)


@njit(inline="always")
def contact(law, c_n, dx, vn, xi_old, vt, dt):
    """One contact of a step: (F_n, F_t, new xi) and its energy-ledger terms (stored spring
    energy, dashpot power, energy lost while sticking, while sliding). xi_old is the stretch
    recalled from the last step; this step's slip vt dt is added before the cap."""
    xi_trial = xi_old + vt * dt
    fn = normal_force(law, c_n, dx, vn)
    ft, xi = tangential_force(law, c_n, fn, xi_trial, vt)
    loss = tangential_loss(law, ft, vt, dt, xi_old, xi)
    slides = sliding(law, c_n, fn, xi_trial, vt)
    return (fn, ft, xi, spring_energy(law, dx, xi), dashpot_power(law, fn, dx, vn),
            0.0 if slides else loss, loss if slides else 0.0)
