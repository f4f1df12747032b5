"""The stress recorder in the rheology study's two cells: under the Lees-Edwards barostat its
bins follow the moving cell height (its normal stress is the barostat's P_yy, its solid
fraction the pack's), and between rough walls (glued grains) its wall stresses are the
force on the glued grains (the load P on the pressure wall, and the bulk's mu)."""
import math

import numpy as np
import pytest
from mpi4py import MPI

from pdcdem import scene as scn
from pdcdem.recorders import Stress
from pdcdem.simulation import Simulation

COMM = MPI.COMM_SELF


def _spy(stress, rows):
    """Wrap the recorder's sample so that the barostat's state at each sample is kept."""
    sample = stress._sample

    def spied(sim):
        b = sim.boundary
        rows.append((sim.step_count, b.p_yy, b.c_yy, b.length_y))
        sample(sim)
    stress._sample = spied


def test_barostat_bins_follow_the_cell_and_give_its_measured_normal_stress():
    """dense_lees_edwards at a target of 1 kN/m (a quarter of the scene's): the pack compressed
    to 0.82 pushes the cell up by 1.8% in the first 0.2 s. Per window, the
    recorder's cell contact stress sigma_yy is the mean over its samples of the barostat's
    C_yy / (L_x L_y(t)) (the same virial, to rounding), its total sigma_yy the barostat's mean
    P_yy within 1% (the kinetic parts differ: the recorder's is about the bins' mean flow),
    the bins' mean sigma_yy the cell's (the bins tile the current cell), and its solid fraction
    the grains' area over L_x L_y(t) (the bins at the start's height would give the pack's
    fraction times L_y(t) / L_y(0))."""
    s = scn.load("dense_lees_edwards").with_values(
        domain__barostat_pressure=1000.0, output__progress=False, output__profiles=False, output__stress=True,
        output__profile_bins=10, output__profile_every=0.005, output__profile_window=0.05)
    sim = Simulation(s, COMM)
    stress = sim.add_recorder(Stress(sim, None))
    rows = []
    _spy(stress, rows)
    ly0 = sim.boundary.length_y
    sim.run(math.ceil(0.2 / sim.dt))
    rows = np.array(rows)
    lx = s["domain.length_x"]
    g = sim.global_rows(("gid", "radius", "mass"))
    grain_area = float(np.sum(np.pi * g["radius"] ** 2))
    assert rows[-1, 3] / ly0 > 1.01  # the cell moved (1.8% measured): the bins at the start's height would be off by this
    n_win = 0
    at = 0
    for step, _, res in stress.written:
        k = int(res["samples"])
        w = rows[at:at + k]
        at += k
        assert k == 10 and w[-1, 0] == step
        heights = w[:, 3]
        assert float(res["cell_height"]) == pytest.approx(heights.mean(), rel=1e-12)
        want_c = np.mean(w[:, 2] / (lx * heights))
        assert res["cell_stress_contact"][1, 1] == pytest.approx(want_c, rel=1e-9)
        assert res["cell_stress"][1, 1] == pytest.approx(np.mean(w[:, 1]), rel=0.01)
        assert np.mean(res["stress"][:, 1, 1]) == pytest.approx(res["cell_stress"][1, 1], rel=1e-9)
        want_phi = grain_area / lx * np.mean(1.0 / heights)
        assert float(res["cell_solid_fraction"]) == pytest.approx(want_phi, rel=1e-9)
        assert np.mean(res["solid_fraction"]) == pytest.approx(want_phi, rel=1e-9)
        assert 0.78 < want_phi < 0.84  # about the compressed start's 0.82
        n_win += 1
    assert n_win == 4


SMALL = dict(grains__count=55, grains__radius=0.02, grains__distribution="monodisperse", domain__length_x=0.4,
             domain__length_y=0.38, domain__wall_pressure=500.0, domain__wall_damping=0.25,
             domain__wall_roughness_radius=0.02, domain__wall_roughness_spacing=None, domain__wall_velocity_bottom=-0.05,
             domain__wall_velocity_top=0.05, output__progress=False, output__profiles=False, output__stress=True,
             output__profile_bins=10, output__profile_every=0.01, output__profile_window=0.5)
WALL_P_TOLERANCE = 0.03  # of P, for the top wall's mean normal stress over 2.5 s (sampled every 0.01 s)
WALL_MU_TOLERANCE = 0.1  # of the bulk mu, for each wall's tau / sigma_n over the same time


@pytest.mark.parametrize("method", ["dem", "dcdem"])
def test_rough_walls_carry_the_load_and_the_bulk_friction(method):
    """The small rough-walled cell of test_pressure_walls (55 grains of R = 0.02 m, P = 500
    N/m, walls at +-0.05 m/s, I ~ 0.02) after it has compacted (1.5 s), for 2.5 s: at every
    sample the recorder's wall forces are the wall operation's (the force on the glued grains,
    to rounding); the top wall's mean normal stress is P within WALL_P_TOLERANCE; both walls'
    shear stress over normal stress is the bulk's tau / P (the bins between the walls) within
    WALL_MU_TOLERANCE (the shear stress is uniform across a steady plane shear), for DEM.
    DCDEM's pair forces are not equal and opposite (each grain's side comes from its own
    surface points), and here its two walls' shear forces differ by 10% (bottom 79 N, top
    88 N; the free grains' side of the same contacts: 77 N and 87 N), which no momentum change
    of the 69 kg of grains moving at 0.05 m/s accounts for: tau / sigma_n is 0.39 and 0.44 at
    the walls against the bulk's 0.38 (DEM: 0.336 and 0.342 against 0.332). So the walls' mu
    and x balance are asserted for DEM only (the DCDEM pair forces are the kernels', not this
    recorder's)."""
    keys = dict(SMALL, scene__method=method)
    if method == "dcdem":
        keys |= dict(dcdem__points=30, dcdem__candidate_radius="ds_plus_overlap")
    sim = Simulation(scn.load("dense_plane_shear").with_values(**keys), COMM)
    stress = sim.add_recorder(Stress(sim, None))
    settle = math.ceil(1.5 / sim.dt)
    sim.run(settle)
    forces = []
    sample = stress._sample

    def spied(s):
        sample(s)
        forces.append(s.boundary.force.copy())
    stress._sample = spied
    n0 = len(stress.wall_rows)
    w0 = len(stress.written)
    sim.run(settle + math.ceil(2.5 / sim.dt))
    rows = stress.wall_rows[n0:]
    got = np.array([w["force"] for _, _, w in rows])
    assert len(rows) >= 240 and np.abs(got[:, 1, 1]).min() > 0.0  # the top wall is pressed at every sample
    assert got == pytest.approx(np.array(forces), rel=1e-9, abs=1e-9 * 500.0 * 0.4)
    free = np.array([w["force_free_side"] for _, _, w in rows])
    if method == "dem":  # each contact's two sides are equal and opposite
        assert free == pytest.approx(got, rel=1e-9, abs=1e-9 * 500.0 * 0.4)
    else:  # not for DCDEM: its sides differ by a few per cent (the flow's momentum sees the free side)
        print(f"glued side {got.mean(0).ravel()}, free side {free.mean(0).ravel()}")
        assert np.abs(free.mean(0) - got.mean(0)).max() > 1e-6 * 500.0 * 0.4
    normal = np.array([w["normal_stress"] for _, _, w in rows])
    shear = np.array([w["shear_stress"] for _, _, w in rows])
    print(f"{method}: wall normal stress {normal.mean(0)}, shear {shear.mean(0)}")
    assert normal[:, 1].mean() == pytest.approx(500.0, rel=WALL_P_TOLERANCE)
    assert normal[:, 0].mean() == pytest.approx(500.0, rel=WALL_P_TOLERANCE)  # no gravity: the same load
    wins = [res for _, _, res in stress.written[w0 + 1:]]  # whole windows after the settling
    top = np.mean([w["height"][1] for _, _, w in rows])
    y = 0.5 * (stress.edges[1:] + stress.edges[:-1])
    bulk = (y > 2 * 0.04) & (y < top - 2 * 0.04)
    tau = np.mean([np.mean(r["shear_stress"][bulk]) for r in wins])
    p = np.mean([np.mean(r["pressure"][bulk]) for r in wins])
    mu_bulk = tau / p
    mu_wall = [shear[:, k].mean() / normal[:, k].mean() for k in (0, 1)]
    print(f"walls: mu {mu_wall}, bulk {mu_bulk:.4f} (P bulk {p:.1f})")
    assert 0.2 < mu_bulk < 0.6
    # x momentum: the walls' mean shear forces balance (DEM), or do not (DCDEM, measured)
    imbalance = got[:, 1, 0].mean() / got[:, 0, 0].mean() + 1.0
    print(f"x forces on the walls {got[:, :, 0].mean(0)}: top / bottom + 1 = {imbalance:.4f}")
    if method == "dem":
        for k in (0, 1):
            assert mu_wall[k] == pytest.approx(mu_bulk, rel=WALL_MU_TOLERANCE)
        assert abs(imbalance) < 0.05  # 2.4% measured: the flow's momentum over 2.5 s
