"""A fast subset of the accuracy study (pdcdem/studies/accuracy.py): references, observed
orders in dt, the work-precision report."""
import math

import numpy as np
import pytest

from pdcdem.studies import accuracy as A


def test_analytic_impact_reference():
    from pdcdem.simulation import contact_time
    m = 7850 * math.pi * 0.05**2
    ex = A.linear_impact(8e6, 0.8, m / 2, 0.15)
    assert ex["contact_time"] == pytest.approx(contact_time(8e6, 0.8, m / 2), rel=1e-12)
    # undamped limit: the peak force is k v0 / omega
    assert A.linear_impact(8e6, 1.0, m / 2, 0.15)["peak_force"] == pytest.approx(8e6 * 0.15 / math.sqrt(8e6 / (m / 2)),
                                                                                   rel=1e-9)
    assert ex["peak_force"] < 8e6 * 0.15 / math.sqrt(8e6 / (m / 2))


def errors(method, integrator, spcs, **point):
    ref = A.linear_impact(8e6, 0.8, 7850 * math.pi * 0.05**2 / 2, 0.15)
    out = []
    for spc in spcs:
        p = A.Point("normal", method, integrator, spc, **point)
        A.run_impact("normal", p)
        out.append({k: abs(v / ref[k] - 1) for k, v in p.values.items()})
    return out


def order(spcs, errs, key):
    return A.observed_order(spcs, [e[key] for e in errs], min(spcs), max(spcs))


def test_velocity_verlet_is_second_order_in_restitution_only_on_integer_steps_per_collision():
    """The dashpot makes the force jump by C_n v_n at first touch and at separation; an explicit
    step across a jump has an O(dt) impulse error. With dt = t_c / integer the two jumps fall on
    the same phase of the step and cancel in e: order 2. For a generic dt: order 1."""
    spcs = [40, 80, 160, 320]
    integer = errors("dem", "velocity_verlet", spcs)
    generic = errors("dem", "velocity_verlet", [s + 0.5 for s in spcs])  # the start and end jumps half a step apart
    assert order(spcs, integer, "restitution") == pytest.approx(2.0, abs=0.2)
    assert order(spcs, generic, "restitution") == pytest.approx(1.0, abs=0.2)
    assert generic[-1]["restitution"] > 20 * integer[-1]["restitution"]
    assert order(spcs, integer, "contact_time") == pytest.approx(2.0, abs=0.2)
    assert order(spcs, generic, "contact_time") == pytest.approx(2.0, abs=0.3)


def test_semi_implicit_euler_is_first_order():
    spcs = [100, 200, 400, 800]
    e = errors("dem", "semi_implicit_euler", spcs)
    assert order(spcs, e, "restitution") == pytest.approx(1.0, abs=0.3)
    assert order(spcs, e, "contact_time") == pytest.approx(1.0, abs=0.2)


def test_dcdem_error_against_dem_is_set_by_the_model_not_dt():
    """At Np = 300, q = 4 the contact is ~5% longer than DEM's at any dt (the softening of docs/model.md 4)."""
    e = errors("dcdem", "velocity_verlet", [50, 400], points=300, q=4.0)
    assert 0.03 < e[0]["contact_time"] < 0.07
    assert e[1]["contact_time"] == pytest.approx(e[0]["contact_time"], rel=0.05)


def test_pareto_front_and_order_helpers():
    t = [1.0, 2.0, 3.0, 4.0]
    err = [1e-1, 2e-1, 1e-3, 1e-3]
    assert list(A.pareto(t, err)) == [0, 2]
    spc = np.array([10, 20, 40])
    assert A.observed_order(spc, 3.0 / spc**2, 10, 40) == pytest.approx(2.0)


def _point(integ, spc, err, wall, q=0.0, method="dem", points=0):
    p = A.Point("normal", method, integ, spc, points, q)
    p.errors, p.walls = {"restitution": err}, [wall]
    return p


def test_recommendation_takes_only_configurations_robust_over_their_neighbours():
    """An accidental zero crossing (tiny error at one dt, large at the neighbouring ones) is not
    recommended; the sweep's ends cannot be bracketed; the cheapest robust point is."""
    sie = [_point("semi_implicit_euler", s, e, w) for s, e, w in
           ((5, 3e-2, 1.0), (10, 1e-5, 2.0), (20, 2e-2, 3.0), (50, 8e-3, 4.0), (100, 4e-3, 5.0))]
    vv = [_point("velocity_verlet", s, e, w) for s, e, w in
          ((5, 5e-2, 1.1), (10, 5e-3, 2.1), (20, 6e-4, 3.1), (50, 2e-4, 4.1), (100, 5e-5, 5.1))]
    pts = sie + vv
    # SIE at 10 steps per collision has the smallest error of all, but its neighbours do not
    assert A.robust_error(sie[1], pts, "restitution") == pytest.approx(3e-2)
    best, worst = A.recommend(pts, "restitution", "dem", 1e-3)
    assert (best.integrator, best.spc, worst) == ("velocity_verlet", 50, pytest.approx(6e-4))
    assert A.recommend(pts, "restitution", "dem", 1e-5) is None  # 100 is the end of the sweep
    assert math.isnan(A.robust_error(vv[-1], pts, "restitution"))
    # DCDEM: the neighbouring weight exponents count too
    dc = [_point("velocity_verlet", s, e, 1.0 + s / 100, q=q, method="dcdem", points=90)
          for q, errs in ((4.0, (1e-2, 1e-4, 1e-2)), (8.0, (1e-2, 5e-3, 1e-2))) for s, e in zip((10, 20, 50), errs)]
    assert A.robust_error(dc[1], dc, "restitution") == pytest.approx(1e-2)
    # generic-dt runs of the same configuration join its neighbourhood
    phase = [_point("velocity_verlet", 50.5, 3e-3, 4.2)]
    assert A.robust_error(vv[3], pts, "restitution", phase) == pytest.approx(3e-3)


def test_quick_study_writes_a_report(tmp_path):
    plan = A.Plan(spc=(10, 40), points=(50,), q=(4,), integrators=A.INTEGRATORS, repeats=1, shear_spc=(10,),
                  shear_t=0.05, shear_repeats=1, long_t=0.05, ref_spc=400.0, order_dcdem=(50, 4.0),
                  order_range={"velocity_verlet": (10, 40), "semi_implicit_euler": (10, 40)})
    res = A.study(plan, log=lambda s: None)
    A.write_report(res, tmp_path, plan, "test", 1.0)
    text = (tmp_path / "README.md").read_text()
    assert text.index("Summary: what to take away") < text.index("Reference answers")
    for heading in ("Reference answers", "Observed convergence orders", "Work-precision", "Pareto fronts",
                    "Recommendation", "Energy ledger", "load average"):
        assert heading in text
    assert (tmp_path / "wp_normal_restitution.png").stat().st_size > 1000
    assert (tmp_path / "ledger_shear_long.png").is_file()
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) > 10 and rows[0].startswith("case,method,integrator")
