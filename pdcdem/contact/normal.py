"""Normal sub-model "linear": a Hookean spring, F_n = k_n dx (paper eq. 1, elastic part)."""
from numba import njit

PARAMS = {"k_n": ("N/m", "normal spring stiffness (per unit thickness of the 2D grains)")}
HISTORY = 0


@njit(inline="always")
def spring_force(law, dx):
    return law.k_n * dx


@njit(inline="always")
def spring_energy(law, dx):
    """Energy stored at overlap dx: the integral of spring_force."""
    return 0.5 * law.k_n * dx * dx
