"""analysis/packing.py against hand values."""
import math

import numpy as np
import pytest

from pdcdem.analysis import packing


def test_solid_fraction():
    assert packing.solid_fraction([1.0, 2.0], 10.0) == pytest.approx(5 * math.pi / 10)


def test_contacts_across_the_periodic_edges_and_the_lees_edwards_shift():
    # a pair across x = 0; grains 2 and 3 across the top edge: 3's image below it (y - 1) sits
    # at x - offset, right under 2 for offset = -0.3
    pos = [[0.05, 0.5], [0.95, 0.5], [0.5, 0.02], [0.2, 0.97]]
    r = [0.06, 0.06, 0.05, 0.05]
    i, j, b, ov = packing.contacts(pos, r, 1.0, 1.0, offset=-0.3)
    assert [(int(x), int(y)) for x, y in zip(i, j)] == [(0, 1), (2, 3)]
    np.testing.assert_allclose(b, [[-0.1, 0.0], [0.0, -0.05]], atol=1e-12)
    np.testing.assert_allclose(ov, [0.02, 0.05])
    i, j, b, ov = packing.contacts(pos, r, 1.0, 1.0, offset=0.0)
    assert [(int(x), int(y)) for x, y in zip(i, j)] == [(0, 1)]  # unshifted, 2 and 3 are 0.3 apart
    i, *_ = packing.contacts(pos, r, 1.0)  # not periodic in y: no pair across the top
    assert len(i) == 1


def test_coordination_removes_rattlers_until_none_is_left():
    # a triangle 0-1-2, a grain 3 touching 2 only (rattler), grain 4 touching nothing
    i, j = [0, 1, 0, 2], [1, 2, 2, 3]
    z, z_nr, n = packing.coordination(i, j, 5)
    assert z == pytest.approx(2 * 4 / 5)
    assert (z_nr, n) == (2.0, 3)
    # a chain 0-1-2: the ends go, then the middle: nothing is left
    assert packing.coordination([0, 1], [1, 2], 3) == (pytest.approx(4 / 3), 0.0, 0)


def test_virial_pressure_of_a_pressed_square_pack():
    # a square lattice, spacing a, overlap d: each grain has 4 contacts (2 per grain counted
    # once), force k d each. P = (1/(2A)) sum f.l = (1/(2 a^2)) 2 (k d a) per grain = k d / a
    a, k, d = 0.1, 1e5, 1e-4
    n = 4
    pos = [[(x + 0.5) * a, (y + 0.5) * a] for x in range(n) for y in range(n)]
    r = np.full(n * n, 0.5 * (a + d))
    out = packing.measures(pos, r, k, n * a, n * a, periodic_y=True)
    assert out["contacts"] == 2 * n * n
    assert out["coordination"] == 4.0 and out["coordination_no_rattlers"] == 4.0
    assert out["pressure"] == pytest.approx(k * d / a, rel=1e-12)
    assert out["solid_fraction"] == pytest.approx(math.pi * (0.5 * (a + d)) ** 2 / a**2)
