"""The composed contact law (pdcdem/contact/law.py) on one contact, step by step, against hand-written
values of LAMMPS's pair gran/hooke/history (docs/model.md §2, "Tangential force", and docs/bench.md,
"Do the two codes agree?").

LAMMPS's per-step update of one contact, in pdcdem's 2D scalars (xi the stretch along t, v_t the
slip, F_t the force on A along t, m_eff gamma_t = C_t):
    xi <- xi + v_t dt;  F_t = -(k_t xi + C_t v_t);  if |F_t| > mu |F_n|:
        xi <- (mu|F_n| / |F_t|) (xi + C_t v_t / k_t) - C_t v_t / k_t,  F_t <- F_t mu|F_n| / |F_t|
i.e. on sliding the spring plus the dashpot sits at the Coulomb limit. pdcdem's default resets
the spring alone to it, k_t |xi| = mu |F_n|; contact.slip_reset = "force" is LAMMPS's rule.
"""
import math

import pytest

from pdcdem import scene as scn
from pdcdem.contact import law_from_scene
from pdcdem.contact.law import contact, damping_n, make_law

K_N, E_N, MU, M_EFF, DT = 5e5, 0.8, 0.5, 0.628, 2.35e-4
K_T = K_N * 2 * (1 - 0.3) / (2 - 0.3)
CT_RATIO = math.sqrt(K_T / K_N)
# (overlap, approach speed, slip speed) per step: loading while sticking, sliding forwards
# (the dashpot pushes the trial force over the cap), slowing, reversing, sticking again
PATH = [(1e-4, 0.02, 0.001), (1.2e-4, 0.01, 0.05), (1.3e-4, 0.0, 0.3), (1.3e-4, 0.0, 0.3), (1.25e-4, -0.01, 0.3),
        (1.25e-4, 0.0, 0.02), (1.2e-4, -0.01, -0.3), (1.2e-4, 0.0, -0.3), (1.2e-4, 0.0, 0.0), (1.1e-4, -0.02, 0.001)]


def lammps(c_n, c_t, path):
    """(F_n, F_t, xi) per step of gran/hooke/history's update (module docstring), by hand."""
    xi, out = 0.0, []
    for dx, vn, vt in path:
        fn = K_N * dx + c_n * vn
        xi += vt * DT
        ft = -(K_T * xi + c_t * vt)
        cap = MU * abs(fn)
        if abs(ft) > cap:
            xi = cap / abs(ft) * (xi + c_t * vt / K_T) - c_t * vt / K_T
            ft *= cap / abs(ft)
        out.append((fn, ft, xi))
    return out


def pdcdem(law, path):
    c_n = damping_n(law, M_EFF)
    xi, out = 0.0, []
    for dx, vn, vt in path:
        fn, ft, xi, *_ = contact(law, c_n, dx, vn, xi, vt, DT)
        out.append((fn, ft, xi))
    return out


def test_force_reset_is_lammps_gran_hooke_history():
    law = make_law(K_N, E_N, MU, K_T, CT_RATIO, False, "force")
    c_n = damping_n(law, M_EFF)
    ref = lammps(c_n, CT_RATIO * c_n, PATH)
    got = pdcdem(law, PATH)
    slid = [abs(r[1]) >= MU * abs(r[0]) * (1 - 1e-12) for r in ref]
    assert sum(slid) >= 4 and not all(slid)  # the path slides both ways and sticks
    for (fn, ft, xi), (fn0, ft0, xi0) in zip(got, ref):
        assert fn == pytest.approx(fn0, rel=1e-13)
        assert ft == pytest.approx(ft0, rel=1e-12, abs=1e-12)
        assert xi == pytest.approx(xi0, rel=1e-12, abs=1e-18)


def test_default_reset_holds_the_spring_alone_at_the_cap():
    """Sticking, the two rules are the same law; at the first sliding step the force is the same
    (the cap) and the spring differs by exactly C_t v_t / k_t; after that the trajectories part."""
    law = make_law(K_N, E_N, MU, K_T, CT_RATIO, False)
    c_n = damping_n(law, M_EFF)
    c_t = CT_RATIO * c_n
    ref = lammps(c_n, c_t, PATH)
    got = pdcdem(law, PATH)
    for k in (0, 1):  # sticking
        assert got[k] == pytest.approx(ref[k], rel=1e-12)
    fn, ft, xi = got[2]  # the first sliding step
    assert ft == pytest.approx(ref[2][1], rel=1e-12) and abs(ft) == pytest.approx(MU * fn, rel=1e-12)
    assert K_T * xi == pytest.approx(MU * fn, rel=1e-12)
    assert xi - ref[2][2] == pytest.approx(c_t * PATH[2][2] / K_T, rel=1e-9)
    # still sliding forwards: both at the cap, the springs apart by C_t v_t / k_t of this step
    assert got[3][1] == pytest.approx(ref[3][1], rel=1e-12)
    assert got[3][2] - ref[3][2] == pytest.approx(c_t * PATH[3][2] / K_T, rel=1e-9)
    # once the slip slows, pdcdem's fuller spring pushes harder: the forces differ
    assert abs(got[5][1] - ref[5][1]) > 0.05 * abs(ref[5][1])


def test_scene_key_selects_the_rule():
    s = scn.load("lees_edwards_shear", ["contact.slip_reset=force"])
    assert law_from_scene(s.contact).slip_force == 1.0
    assert law_from_scene(scn.load("lees_edwards_shear").contact).slip_force == 0.0
    with pytest.raises(Exception, match="slip_reset"):
        scn.load("lees_edwards_shear", ["contact.slip_reset=lammps"])
