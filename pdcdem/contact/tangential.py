"""Tangential sub-model "coulomb": a linear stick spring k_t xi with a dashpot, capped at
mu |F_n| (paper eq. 2). History: the spring's stretch xi, one float per contact. On sliding
the spring is reset so that it does not keep growing: by default to the Coulomb limit itself,
k_t |xi| = mu |F_n|; with slip_force so that spring plus dashpot is at the limit, as LAMMPS's
gran/hooke/history does (docs/model.md, "Tangential force")."""
import math

from numba import njit

PARAMS = {"k_t": ("N/m", "tangential spring stiffness"), "mu": ("-", "Coulomb friction coefficient"),
          "slip_force": ("-", "1: on sliding the spring plus the dashpot is set to the cap (LAMMPS's "
                              "gran/hooke/history); 0: the spring alone")}
HISTORY = 1


@njit(inline="always")
def trial_force(law, c_t, xi, vt):
    """The stick force magnitude before the cap (along -t)."""
    return law.k_t * xi + c_t * vt


@njit(inline="always")
def force(law, c_t, fn, xi, vt):
    """(F_t along t, xi after a slip reset) for the stretch xi and slip speed vt."""
    k_t = law.k_t
    trial = trial_force(law, c_t, xi, vt)
    cap = law.mu * abs(fn)
    if abs(trial) > cap:
        if k_t > 0.0:
            if law.slip_force != 0.0:
                xi = (math.copysign(cap, trial) - c_t * vt) / k_t
            else:
                xi = math.copysign(cap / k_t, trial)
        return -math.copysign(cap, trial), xi
    return -trial, xi


@njit(inline="always")
def sliding(law, c_t, fn, xi, vt):
    """True when the tangential force sits at its Coulomb cap (the test of `force`)."""
    return abs(trial_force(law, c_t, xi, vt)) > law.mu * abs(fn)


@njit(inline="always")
def spring_energy(law, xi):
    return 0.5 * law.k_t * xi * xi


@njit(inline="always")
def spring_energy_change(law, xi_old, xi):
    return 0.5 * law.k_t * (xi * xi - xi_old * xi_old)
