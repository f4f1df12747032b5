"""Damping sub-model "restitution": a linear normal dashpot C_n = beta(e_n) sqrt(m* k_n) that
gives the restitution coefficient e_n to a linear spring, and a tangential dashpot
C_t = ct_ratio C_n (paper eqs. 1-2; docs/model.md, "Contact law")."""
import math

from numba import njit

PARAMS = {"beta_n": ("-", "C_n / sqrt(m* k_n), from contact.e_n"),
          "ct_ratio": ("-", "C_t / C_n (default sqrt(k_t / k_n))"),
          "clip_tensile": ("-", "1: the normal force never pulls (dashpot clipped at separation)")}
HISTORY = 0


def beta(e_n: float) -> float:
    """beta such that a linear spring-dashpot pair rebounds with restitution e_n."""
    ln_e = math.log(e_n)
    return -2.0 * ln_e / math.sqrt(math.pi**2 + ln_e**2)


@njit(inline="always")
def coefficient(law, m_eff):
    """C_n of a contact whose two sides have reduced mass m_eff."""
    return law.beta_n * math.sqrt(m_eff * law.k_n)


@njit(inline="always")
def clipped(law, f):
    """The normal force after the tensile clip (a dashpot may pull the grains together at the
    end of a contact; with clip_tensile it does not)."""
    if law.clip_tensile != 0.0 and f < 0.0:
        return 0.0
    return f


@njit(inline="always")
def tangential_coefficient(law, c_n):
    return law.ct_ratio * c_n
