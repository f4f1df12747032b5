"""Numerical stability on stiff and extreme cases, and the cost of the in-run guards (issue 6).

    python -m pdcdem study stability [--quick] [-o docs/stability]

- Stiff: k_n from 1e4 to 1e10 N/m, dt from steps_per_collision: an elastic grain bounces
  between two walls 100 times; the energy after the last bounce against the first.
- Critical step: persistent contacts (a grain squeezed between two walls, without and with
  sticking friction; a hexagonal pack with 6 neighbours per grain under wall compression)
  run at a bisected dt until the kinetic energy grows 100-fold or the guard stops them. The measured
  blow-up dt is compared with the linear stability limit of the very scheme the code runs
  (spectral radius of its one-step map for the linearised contact springs and dashpots),
  with the textbook pair limit 2/omega_0 and with the code's refusal threshold.
- Extreme cases: each must end physical or with a named refusal, never NaN or a hang.
- Guard cost: step time with the guards against the same run whose guard only reduces the
  statistics the progress line needs and the rebuild test's displacement (median of
  interleaved repeats; 1 and 2 ranks).
Runs are in this process on one rank, except the 2-rank cases (strip edge, seams, guard
cost), which are launched with the MPI launcher as `python -m pdcdem.studies.stability
--worker ...` and compared with the 1-rank run bit for bit.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import timestep
from ..recorders import Periodic, Recorder
from ..timestep import bisect_dt, linear_limit
from .accuracy import ROOT, header

R = 0.02  # grain radius of the synthetic configurations (the shear cell's)


# ------------------------------------------------------------------ building runs
def scene(name="shear_cell", **keys):
    from .. import scene as scn
    return scn.load(name).with_values(output__progress=False, **keys)


def given_state(s, pos, vel, radius, spin=None, comm=None, dt_safety=timestep.DT_SAFETY):
    """A Simulation of scene s started from the given grain state instead of its initial.kind
    (no overlap check: compressed packs start overlapping on purpose); dt_safety = inf lets a
    study run beyond the code's dt refusal (to find where the schemes really fail)."""
    from mpi4py import MPI

    from ..simulation import InitialState, Simulation
    return Simulation(s, comm or MPI.COMM_SELF, initial=InitialState(pos, vel, radius, spin=spin), dt_safety=dt_safety)


def disk_mass(radius, rho=1000.0):
    m = rho * math.pi * radius ** 2
    return m, 0.5 * m * radius ** 2


# ------------------------------------------------------------------ stiff
class ContactCounter(Recorder):
    """Recorder: counts contact onsets (steps where contacts appear after a step without)."""

    def __init__(self):
        super().__init__(Periodic(1))
        self.onsets, self.touching = 0, False

    def attach(self, sim):
        super().attach(sim)
        self.touching = sim.stats[2] > 0

    def record(self, sim):
        touching = sim.stats[2] > 0  # ST_CONTACTS
        self.onsets += touching and not self.touching
        self.touching = touching


def stiff_bounce(k_n: float, method="dem", integrator="velocity_verlet", spc=1000.0, collisions=100,
                 overlap=0.05) -> dict:
    """One elastic frictionless grain bouncing between two walls `collisions` times; the
    speed gives a peak overlap of `overlap` R whatever k_n, the flight between walls lasts
    t_c/pi (incommensurate with the contact, so the bounces do not all fall on the same phase
    of the step grid). Energy: the kinetic energy in flight after the last bounce."""
    from ..simulation import SimulationError, contact_time
    m, _ = disk_mass(R)
    v = overlap * R * math.sqrt(k_n / m)
    t_c = contact_time(k_n, 1.0, m)
    gap = v * t_c / math.pi
    ly = 2 * R + gap
    t_end = collisions * (t_c + gap / v)
    s = scene(scene__method=method, contact__k_n=k_n, contact__e_n=1.0, contact__mu=0.0, time__integrator=integrator,
              time__steps_per_collision=spc, time__t_end=t_end, domain__length_x=0.2, domain__length_y=ly,
              domain__wall_velocity_bottom=0.0, domain__wall_velocity_top=0.0, grains__count=1, dcdem__points=90)
    out = {"k_n": k_n, "method": method, "integrator": integrator, "spc": spc, "speed": v}
    try:
        sim = given_state(s, [[0.1, R + 0.5 * gap]], [[0.0, v]], [R])
        count = ContactCounter()
        sim.add_recorder(count)
        e0 = sim.kinetic_energy()
        sim.run(progress=False)
        while count.onsets < collisions or count.touching:  # to the flight after bounce `collisions`
            sim.run(1, progress=False)
        out.update(ok=True, dt=sim.dt, steps=sim.step_count, energy_error=sim.kinetic_energy() / e0 - 1.0,
                   ledger=sim.ledger.summary()["max_relative_error"], bounces=count.onsets)
    except SimulationError as e:
        out.update(ok=False, error=str(e))
    return out


# ------------------------------------------------------------------ critical step: configurations
def squeezed_grain(squeeze=0.01):
    """One grain between two walls 2R(1 - squeeze) apart: two persistent wall contacts."""
    ly = 2 * R * (1 - squeeze)
    return dict(pos=[[0.1, 0.5 * ly]], radius=[R], length_x=0.2, length_y=ly)


def hex_pack(n_cols=10, n_rows=8, strain=0.005):
    return timestep.hex_pack(R, n_cols, n_rows, strain)


def config_scene(cfg, method, integrator, e_n, mu, dt, n_steps, points=90):
    return scene(scene__method=method, contact__e_n=e_n, contact__mu=mu, time__integrator=integrator, time__dt=dt,
                 time__t_end=n_steps * dt * (1 - 1e-9), domain__length_x=cfg["length_x"],
                 domain__length_y=cfg["length_y"], domain__wall_velocity_bottom=0.0, domain__wall_velocity_top=0.0,
                 grains__count=len(cfg["pos"]), guards__max_overlap_fraction=5.0, dcdem__points=points)


def perturbation(n, seed=3, scale=1e-4):
    rng = np.random.default_rng(seed)
    return scale * rng.standard_normal((n, 2)), scale / R * rng.standard_normal(n)


BLOWUP_STEPS = 1500
GROWTH = 100.0  # kinetic-energy growth that counts as a blow-up (a stable run stays below ~1)


class PeakKinetic(Recorder):
    """Recorder: the largest kinetic energy seen at any step (summed exactly, collectively)."""

    def __init__(self):
        super().__init__(Periodic(1))
        self.peak = 0.0

    def attach(self, sim):
        super().attach(sim)
        self.peak = sim.kinetic_energy()

    def record(self, sim):
        self.peak = max(self.peak, sim.kinetic_energy())


def peak_kinetic(cfg, method, integrator, e_n, mu, dt, t_run) -> float:
    """Largest kinetic energy at any step of a run of t_run seconds from the perturbed
    configuration (inf if a guard stops it: non-finite state, overlap)."""
    from ..simulation import SimulationError
    vel, spin = perturbation(len(cfg["pos"]))
    n_steps = max(1, math.ceil(t_run / dt))
    try:
        sim = given_state(config_scene(cfg, method, integrator, e_n, mu, dt, n_steps), cfg["pos"], vel,
                          cfg["radius"], spin, dt_safety=math.inf)
        peak = PeakKinetic()
        sim.add_recorder(peak)
        sim.run(progress=False)
        return peak.peak
    except SimulationError:
        return math.inf


def blows_up(cfg, method, integrator, e_n, mu, dt, t_run, reference) -> bool:
    """True if the kinetic energy at some step of a t_run run at dt exceeds GROWTH times the
    reference (the same run at a small dt): growth that a smaller dt does not show. Checked
    every step: an unstable contact saturates, once the oscillation reaches the overlap (the
    contact opens, the dashpots calm it) or the tangential force its Coulomb cap (the spin
    then chatters from step to step at the cap, without end), so it need not end in NaN or a
    guard stop. Against a reference rather than the start, since a DCDEM pack built from the
    DEM equilibrium is not in equilibrium and moves whatever the dt."""
    return not peak_kinetic(cfg, method, integrator, e_n, mu, dt, t_run) < GROWTH * reference


# ------------------------------------------------------------------ critical step: linear analysis
def linear_system(cfg, law_k_n, law_k_t, e_n, mu):
    """timestep.linear_system for the study's grains (R, rho = 1000 kg/m^3) and its default
    tangential dashpot, sticking when mu > 0."""
    m, inertia = disk_mass(R)
    return timestep.linear_system(cfg, m, inertia, law_k_n, law_k_t, e_n, math.sqrt(law_k_t / law_k_n), mu > 0)


def critical_cases(quick: bool):
    cases = [("grain between walls, mu = 0", squeezed_grain(), 0.0),
             ("grain between walls, sticking (mu = 1)", squeezed_grain(), 1.0),
             ("hexagonal pack 6x4, frictionless", hex_pack(6, 4), 0.0),
             ("hexagonal pack 6x4, sticking (mu = 0.5)", hex_pack(6, 4), 0.5)]
    out = []
    from ..contact import damping_beta  # noqa: F401  (kernels imported below compile once)
    s0 = scene()
    k_n = s0["contact.k_n"]
    k_t = k_n * 2 * (1 - s0["contact.poisson"]) / (2 - s0["contact.poisson"])
    m, inertia = disk_mass(R)
    pair_limit = 2.0 / math.sqrt(k_n / (m / 2))  # the textbook limit of the lightest pair of two grains
    for label, cfg, mu in cases:
        n_grains = len(cfg["pos"])
        for e_n in ((1.0, 0.8) if not quick else (0.8,)):
            for integ in ("velocity_verlet", "semi_implicit_euler"):
                # what the code refuses and warns about for such a scene (simulation._time_step)
                law = dict(k_n=k_n, k_t=k_t, e_n=e_n, ct_ratio=math.sqrt(k_t / k_n))
                refuse = timestep.DT_SAFETY * timestep.pair_limit(law, (R, m, inertia), integ, mu > 0)
                warn = (timestep.DT_SAFETY * timestep.pack_limit(law, (R, m, inertia), integ, mu > 0)
                        if n_grains > 2 else math.nan)
                lsys = linear_system(cfg, k_n, k_t, e_n, mu)
                lin = linear_limit(lsys, integ, 0.05 * pair_limit, 3 * pair_limit)
                lin_run = linear_limit(lsys, integ, 0.05 * pair_limit, 3 * pair_limit,
                                       rho=GROWTH ** (1 / (2 * BLOWUP_STEPS)))
                stiff = lsys["K"] + lsys["k_t"] * lsys["G"].T @ lsys["G"]
                omega_max = math.sqrt(max(np.linalg.eigvals(stiff / lsys["M"][:, None]).real))
                measured = {}
                t_run = BLOWUP_STEPS * lin
                for method in (("dem", "dcdem") if "pack" in label else ("dem",)):
                    small = lin / (4 if method == "dem" else 10)
                    ref = peak_kinetic(cfg, method, integ, e_n, mu, small, t_run)
                    measured[method] = bisect_dt(lambda dt: blows_up(cfg, method, integ, e_n, mu, dt, t_run, ref),
                                                 small, 4 * lin, rel=5e-3 if not quick else 2e-2)
                out.append({"case": label, "e_n": e_n, "integrator": integ, "linear_limit": lin,
                            "linear_at_run_criterion": lin_run,
                            "undamped_2_over_omega_max": 2 / omega_max, "pair_limit": pair_limit,
                            "refusal_dt": refuse, "warning_dt": warn, "measured": measured, "grains": n_grains})
    return out


# ------------------------------------------------------------------ extreme cases
def impact(name="normal_impact", tail=0.3, **keys):
    """An impact to the end of contact (t_end from the analytic t_c), with its diagnostics."""
    from mpi4py import MPI

    from ..recorders import ImpactRecorder
    from ..simulation import Simulation, contact_time
    s = scene(name, **keys)
    r1, r2 = s["initial.radii"]
    m1, m2 = (s["grains.density"] * math.pi * r * r * s["grains.thickness"] for r in (r1, r2))
    t_c = contact_time(s["contact.k_n"], s["contact.e_n"], m1 * m2 / (m1 + m2))
    s = s.with_values(time__t_end=s["initial.gap"] / s["initial.normal_speed"] + (1 + tail) * t_c)
    sim = Simulation(s, MPI.COMM_SELF)
    rec = ImpactRecorder(1e9)
    sim.add_recorder(rec)
    e0 = sim.kinetic_energy()
    sim.run()
    tr = rec.traces()
    g = rec.rows[0][1]
    dt = sim.dt
    # impulse asymmetry of the pair: |J_1 + J_2| / |J_2| (0 for DEM)
    a = np.stack([r[1] for r in rec.rows])
    j1, j2 = a[:, 0, 6:8].sum(0) * dt, a[:, 1, 6:8].sum(0) * dt
    ft = float(np.max(np.abs(tr["tangential_force"])) / max(float(np.max(tr["normal_force"])), 1e-300))
    return {"summary": rec.summary, "energy_ratio": sim.kinetic_energy() / e0, "finite": bool(np.isfinite(a).all()),
            "tangential_ratio": ft,
            "impulse_asymmetry": float(np.linalg.norm(j1 + j2) / max(np.linalg.norm(j2), 1e-300)),
            "ledger": sim.ledger.summary()["relative_error"], "contact_over": bool(np.abs(tr["normal_force"][-1]) == 0),
            "mass": (g[0, 11], g[1, 11]), "radii": (g[0, 10], g[1, 10])}


def _refused(fn, must):
    """Run fn; a SimulationError/SceneError whose message names every word of `must` passes."""
    from ..scene import SceneError
    from ..simulation import SimulationError
    try:
        fn()
    except (SimulationError, SceneError) as e:
        msg = str(e)
        return all(w in msg for w in must), f"refused: {msg}"
    return False, "ran to the end (no refusal)"


def extreme_cases(quick: bool, log=print) -> list[dict]:
    rows = []

    def add(case, expected, run):
        t0 = time.perf_counter()
        try:
            ok, observed = run()
        except Exception as e:  # an unexpected exception is a failure of the case, not of the study
            ok, observed = False, f"{type(e).__name__}: {e}"
        rows.append({"case": case, "expected": expected, "observed": observed, "pass": bool(ok),
                     "seconds": time.perf_counter() - t0})
        log(f"  {'pass' if ok else 'FAIL'}  {case}: {observed[:150]}")

    methods = ("dem", "dcdem")
    for m in methods:
        add(f"head-on at 100 m/s, {m.upper()}", "refused by the overlap guard (0.2 R) naming grain, step, cause",
            lambda m=m: _refused(lambda: impact(scene__method=m, initial__normal_speed=100.0),
                                 ["grain", "step", "overlaps", "max_overlap_fraction"]))

    def physical(r, e_target=None, e_tol=None, gain_tol=1e-3, asym_tol=1e-2, extra=None):
        s = r["summary"]
        checks = [r["finite"], r["contact_over"], r["energy_ratio"] <= 1 + gain_tol, r["impulse_asymmetry"] <= asym_tol]
        text = (f"e = {s['restitution']:.4g}, KE after/before = {r['energy_ratio']:.6f}, impulse asymmetry "
                f"{r['impulse_asymmetry']:.1e}, energy ledger {r['ledger']:+.1e}")
        if e_target is not None:
            checks.append(abs(s["restitution"] - e_target) <= e_tol)
        if extra is not None:
            ok, more = extra(r)
            checks.append(ok)
            text += "; " + more
        return all(checks), text

    for m in methods:
        add(f"grazing 89 deg, {m.upper()}", "finite, energy kept (e_n = 1, KE gain < 1e-3), grains pass",
            lambda m=m: physical(impact("oblique_impact", scene__method=m, initial__impact_angle=89.0)))
    for m in methods:
        def mu0(r):
            ft, w = r["tangential_ratio"], abs(r["summary"]["spin_1"])
            return ft < 1e-12 and w < 1e-12, f"max |F_t| / max F_n = {ft:.1e} (F_t across the line of centres), spin {w:.1e}"
        add(f"mu = 0 (oblique 10 deg), {m.upper()}", "no spin, no force across the line of centres, KE kept",
            lambda m=m: physical(impact("oblique_impact", scene__method=m, contact__mu=0.0), extra=mu0))
    for m in methods:
        add(f"mu = 10 (sticking), {m.upper()}", "finite, KE after <= before (spring energy lost at separation)",
            lambda m=m: physical(impact("oblique_impact", scene__method=m, contact__mu=10.0)))
    for m in methods:
        add(f"e_n = 1, {m.upper()}", "e = 1 within 1e-3", lambda m=m: physical(
            impact(scene__method=m, contact__e_n=1.0), e_target=1.0, e_tol=1e-3))
        add(f"e_n = 0.01, {m.upper()}", "e = 0.01 within 5e-4 (abs.)", lambda m=m: physical(
            impact(scene__method=m, contact__e_n=0.01), e_target=0.01, e_tol=5e-4))
    for m in methods:
        add(f"radius ratio 1:20 (small grain moving), {m.upper()}", "e = 1 within 1e-3, momentum kept",
            lambda m=m: physical(impact(scene__method=m, contact__e_n=1.0, initial__radii=[0.0025, 0.05], tail=1.0),
                                 e_target=1.0, e_tol=1e-3))
    add("coincident surface points (gap 0, point facing point), DCDEM Np = 40", "finite, e = 1 within 1e-2",
        lambda: physical(impact(scene__method="dcdem", dcdem__points=40, initial__gap=0.0), e_target=1.0, e_tol=1e-2))
    add("vertical tangents (contact at the points with vertical chords), DCDEM Np = 50",
        "finite, e and peak force within 1% of DEM", lambda: _vertical_tangents(physical))
    add("Np = 3, DCDEM", "refused: points farther apart than the radius",
        lambda: _refused(lambda: impact(scene__method="dcdem", dcdem__points=3), ["dcdem.points", "radius"]))
    add("Np = 2000, DCDEM, the paper's candidate radius ds (overlap 0.3 mm > ds = 0.16 mm)",
        "lost-centre warning, then physical (e = 1 within 2e-3)",
        lambda: physical(impact(scene__method="dcdem", dcdem__points=2000, dcdem__candidate_radius="ds", tail=3.0),
                         e_target=1.0, e_tol=2e-3))
    add("Np = 2000, DCDEM (overlap 0.3 mm > ds = 0.16 mm)", "physical (e = 1 within 2e-3)",
        lambda: physical(impact(scene__method="dcdem", dcdem__points=2000, tail=3.0), e_target=1.0, e_tol=2e-3))
    for m in methods:
        add(f"dense hexagonal pack, 6 neighbours per grain, wall compression, {m.upper()}",
            "finite, overlaps bounded, kinetic energy decays (e_n = 0.8)", lambda m=m: _dense_pack(m, quick))
    for where in ("strip edge", "periodic seam", "Lees-Edwards seam"):
        add(f"grains exactly on the {where}", "finite, momentum balanced, 1 rank = 2 ranks bit for bit",
            lambda where=where: _seam_case(where))
    return rows


def _vertical_tangents(physical):
    dc = impact(scene__method="dcdem", dcdem__points=50, contact__e_n=0.8)
    dem = impact(scene__method="dem", contact__e_n=0.8)
    de = abs(dc["summary"]["restitution"] / dem["summary"]["restitution"] - 1)
    df = abs(dc["summary"]["peak_normal_force"] / dem["summary"]["peak_normal_force"] - 1)
    ok, text = physical(dc)
    return ok and de < 1e-2 and df < 1e-2, f"{text}; vs DEM: e {de:.1e}, peak force {df:.1e}"


def _dense_pack(method, quick):
    from ..simulation import SimulationError
    cfg = hex_pack()
    vel, spin = perturbation(len(cfg["pos"]), scale=1e-3)
    s0 = scene()
    m, _ = disk_mass(R)
    from ..simulation import contact_time
    dt = contact_time(s0["contact.k_n"], 0.8, m / 2) / 15.0
    n = 1500 if quick else 6000
    try:
        sim = given_state(config_scene(cfg, method, "velocity_verlet", 0.8, 0.5, dt, n), cfg["pos"], vel,
                          cfg["radius"], spin)
        k = [sim.kinetic_energy()]
        max_ov = 0.0
        for _ in range(10):
            sim.run(n // 10, progress=False)
            k.append(sim.kinetic_energy())
            max_ov = max(max_ov, sim.stats[0])
    except SimulationError as e:
        return False, f"stopped: {e}"
    y = sim.global_rows(("gid", "pos"))["pos"][:, 1]
    inside = bool(np.all((y > 0) & (y < cfg["length_y"])))
    ok = np.isfinite(k).all() and k[-1] < k[0] and max_ov < 0.05 and inside
    return ok, (f"{n} steps at 15 steps/collision: KE {k[0]:.2e} -> {k[-1]:.2e} J, max overlap {max_ov:.3f} R, "
                f"grains inside: {inside}, energy ledger {sim.ledger.summary()['relative_error']:+.1e}")


# ------------------------------------------------------------------ dense sheared pack (DCDEM)
DENSE_FRACTION, DENSE_SHEAR, DENSE_NOISE = 0.80, 2.0, 0.05


def sheared_lattice(n_cols, n_rows, fraction=DENSE_FRACTION, seed=7):
    """A triangular lattice of R-grains at the solid fraction in a Lees-Edwards cell (n_rows
    even, so it is periodic both ways), with the linear shear profile and seeded noise."""
    a = R * math.sqrt(2 * math.pi / (math.sqrt(3) * fraction))
    h = a * math.sqrt(3) / 2
    ii, jj = np.meshgrid(np.arange(n_cols), np.arange(n_rows))
    pos = np.c_[((ii + 0.5 * (jj % 2) + 0.25) * a).ravel(), ((jj + 0.5) * h).ravel()]
    vel = np.random.default_rng(seed).normal(0.0, DENSE_NOISE, pos.shape)
    vel[:, 0] += DENSE_SHEAR * (pos[:, 1] - 0.5 * n_rows * h)
    return dict(pos=pos, vel=vel, radius=np.full(len(pos), R), length_x=n_cols * a, length_y=n_rows * h)


def dense_shear(k_n, points, candidate, quick, strain=None, method="dcdem"):
    """DCDEM in the sheared lattice (k_n, 15 steps per collision, e_n 0.8, mu 0.5) to a shear
    strain (0.6, quick 0.25): the largest overlap, contacts and point contacts per grain, whether
    a pair lost its contact centre, the energy ledger; or the guard's stop."""
    from ..simulation import SimulationError
    cfg = sheared_lattice(*((8, 8) if quick else (14, 14)))
    strain = strain or (0.25 if quick else 0.6)
    dcdem = dict(dcdem__points=points, dcdem__candidate_radius=candidate) if method == "dcdem" else {}
    s = scene("lees_edwards_shear", scene__method=method, **dcdem, contact__k_n=k_n, domain__length_x=cfg["length_x"], domain__length_y=cfg["length_y"],
              domain__shear_rate=DENSE_SHEAR, grains__count=len(cfg["pos"]), output__profiles=False,
              time__t_end=strain / DENSE_SHEAR)
    out = {"k_n": k_n, "points": points, "candidate": candidate, "grains": len(cfg["pos"]), "strain": strain}
    sim = None
    try:
        sim = given_state(s, cfg["pos"], cfg["vel"], cfg["radius"])
        out["dt"], out["steps"] = sim.dt, sim.n_steps
        max_ov, lost, contacts, points_in, n = 0.0, 0, 0.0, 0.0, 0
        chunk = max(1, sim.n_steps // 20)
        while sim.step_count < sim.n_steps:
            sim.run(min(chunk, sim.n_steps - sim.step_count), progress=False)
            st = sim.stats
            max_ov, lost = max(max_ov, st[0]), lost + int(st[4] > 0)
            if sim.step_count > sim.n_steps // 2:  # the sheared state, not the lattice's start
                contacts, points_in, n = contacts + st[2], points_in + st[3], n + 1
        out.update(ended="end", max_overlap=max_ov, lost_centre_samples=lost,
                   contacts_per_grain=contacts / max(n, 1) / len(cfg["pos"]),
                   points_per_contact=points_in / max(contacts, 1),
                   ledger=sim.ledger.summary()["relative_error"], finite=True)
    except SimulationError as e:
        out.update(ended="stopped", message=str(e), step=sim.step_count if sim is not None else 0)
    return out


def dense_cases(quick: bool, log=print) -> list[dict]:
    """DCDEM Np = 30, 90, 300 at the paper's k_n and 10x: the default candidate radius must
    end physical (no guard stop, no lost centre, overlap below 0.15 R: three quarters of the
    guard's small-deformation limit); DEM in the same pack, and the paper's rule ds, beside it
    (ds loses the contact centre in this pack: docs/model.md §4)."""
    k0 = scene()["contact.k_n"]
    rows = []
    for k_n in ((k0,) if quick else (k0, 10 * k0)):
        dem = dense_shear(k_n, 0, "", quick, method="dem")
        log(f"  dense k_n={k_n:.0e} DEM: {_dense_text(dem)}")
        for points in ((90,) if quick else (30, 90, 300)):
            t0 = time.perf_counter()
            d = dense_shear(k_n, points, "ds_plus_overlap", quick)
            ds = dense_shear(k_n, points, "ds", quick)
            d["pass"] = bool(d["ended"] == "end" and d["lost_centre_samples"] == 0 and d["max_overlap"] < 0.15)
            rows.append({"default": d, "ds": ds, "dem": dem, "seconds": time.perf_counter() - t0})
            log(f"  dense k_n={k_n:.0e} Np={points}: default {_dense_text(d)}; ds {_dense_text(ds)}")
    return rows


def _dense_text(d) -> str:
    if d["ended"] != "end":
        return f"stopped at step {d['step']} of {d.get('steps', '?')}: {d['message']}"
    return (f"{d['steps']} steps, max overlap {d['max_overlap']:.3f} R, Z = {d['contacts_per_grain']:.2f}"
            + (f", {d['points_per_contact']:.2f} points per contact, lost centre in {d['lost_centre_samples']} of 20 "
               "samples" if d.get("points") else "") + f", energy ledger {d['ledger']:+.1e}")


# ------------------------------------------------------------------ seam cases (1 and 2 ranks)
def seam_configuration(where: str, method: str = "dem"):
    """Grains exactly on a strip edge (y = L_y/2, the edge of 2 equal strips), on the periodic
    x seam (x = 0) or on the Lees-Edwards seam (y = 0), each pressed against neighbours across it."""
    ly, lx = 0.4, 0.4
    d = 2 * R * 0.99
    if where == "strip edge":
        pos = [[0.2, 0.5 * ly], [0.2, 0.5 * ly + d], [0.2, 0.5 * ly - d], [0.2 + d, 0.5 * ly]]
        keys = {}
    elif where == "periodic seam":
        pos = [[0.0, 0.2], [lx - d, 0.2], [d, 0.2], [0.0, 0.2 + d]]
        keys = {}
    else:
        pos = [[0.2, 0.0], [0.2, ly - d], [0.2, d], [0.2 + d, 0.0]]
        keys = {"domain__y_boundary": "lees_edwards", "domain__shear_rate": 1.0}
    vel = [[-0.3, -0.3], [-0.03, 0.01], [0.0, 0.04], [0.02, 0.0]]  # grain 0 leaves across the seam
    s = scene(scene__method=method, dcdem__points=60, contact__e_n=0.8, contact__mu=0.5, time__t_end=0.05,
              domain__length_x=lx, domain__length_y=ly, domain__wall_velocity_bottom=0.0,
              domain__wall_velocity_top=0.0, grains__count=len(pos), **keys)
    return s, pos, vel


def seam_run(where: str, comm=None) -> dict:
    where, method = where.split(":")
    s, pos, vel = seam_configuration(where, method)
    sim = given_state(s, pos, vel, [R] * len(pos), comm=comm)
    p0 = sim.momentum()
    sim.run()
    rows = sim.global_rows(("gid", "pos", "vel", "spin"))
    le = float(sim.strips.sum([sim.strips.le_momentum])[0])
    p1 = sim.momentum()
    n = int(sim.strips.sum([len(sim.grains)])[0])
    counters = {k: int(sim.strips.sum([v])[0]) for k, v in sim.strips.counters.items()}
    if rows is None:
        return {}
    return {"pos": rows["pos"].tolist(), "vel": rows["vel"].tolist(), "spin": rows["spin"].tolist(), "n": n,
            "dp": (p1[:2] - p0[:2] - [le, 0.0]).tolist(), "p0": p0.tolist(),
            "folds": counters, "ledger": sim.ledger.summary()["relative_error"]}


def mpi_worker(task: str, arg: str, out: str):
    """Entry point of the 2-rank runs (python -m pdcdem.studies.stability --worker ...)."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    if task == "seam":
        res = seam_run(arg, comm)
    else:
        res = guard_timing(arg, comm, int(os.environ.get("PDCDEM_BENCH_STEPS", "400")))
    if comm.Get_rank() == 0:
        Path(out).write_text(json.dumps(res))


def launch_2_ranks(task: str, arg: str, timeout=900) -> dict:
    from .runner import launcher
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        args = launcher() + ["-n", "2", sys.executable, "-m", "pdcdem.studies.stability", "--worker", task, arg, str(out)]
        env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1",
                   PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
        r = subprocess.run(args, capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT)
        if r.returncode != 0:
            raise RuntimeError(f"{shlex.join(args)} failed ({r.returncode}): {r.stderr[-800:]}")
        return json.loads(out.read_text())


def _seam_case(where: str):
    """DEM (momentum must balance to round-off: no force lost or doubled across the seam) and
    DCDEM (surface points in the halo), each on 1 and 2 ranks."""
    ok, text = True, []
    for method in ("dem", "dcdem"):
        one = seam_run(f"{where}:{method}")
        two = launch_2_ranks("seam", f"{where}:{method}")
        same = all(np.array_equal(np.array(one[k]), np.array(two[k])) for k in ("pos", "vel", "spin"))
        finite = bool(np.isfinite(np.array(one["pos"])).all())
        dp = float(np.max(np.abs(one["dp"]))) / max(float(np.max(np.abs(one["p0"]))), 1e-300)
        crossed = {k: v for k, v in two["folds"].items() if v}
        ok &= same and finite and one["n"] == 4 and two["n"] == 4 and (dp < 1e-12 if method == "dem" else True)
        text.append(f"{method.upper()}: 1 rank = 2 ranks bit for bit {same}, grains kept {one['n']}/{two['n']}, "
                    f"momentum change (seam jump accounted) {dp:.1e} of |p0|, 2-rank crossings {crossed or 'none'}")
    return ok, "; ".join(text)


# ------------------------------------------------------------------ guard cost
def guard_timing(name: str, comm=None, n_steps: int = 400, rounds: int = 5) -> dict:
    """Median step time with the guard and with a stub that only reduces the statistics and
    the rebuild test's displacement (what a step needs without any check), in interleaved
    rounds on the same run. On the step path (compiled_loop=False) on every rank count: on one
    rank the compiled loop folds the guard's pass into the correcting kick, where neither the
    guard nor the stub is a separate call to time."""
    from mpi4py import MPI

    from ..physics.bundles import STATS_SIZE
    from ..simulation import Simulation
    comm = comm or MPI.COMM_SELF
    method = "dcdem" if "dcdem" in name else "dem"
    base = "shear_cell" if "shear" in name else "normal_impact"
    keys = dict(scene__method=method, time__t_end=1e3)
    sim = Simulation(scene(base, **keys), comm, compiled_loop=False)
    sim.run(20, progress=False)  # compile
    real = sim.guard.check

    def stub():
        """What a step needs without the checks: the statistics and the rebuild test's
        displacement, in the same one reduction."""
        checked, sim._checked = sim._checked, None
        moved = checked[1] if checked is not None else None
        if sim.strips.size > 1:
            buf = sim.strips.guard_reduction(np.append(sim._stats_local, moved or 0.0), STATS_SIZE)
            sim.stats, moved = buf[:STATS_SIZE], buf[-1] if moved is not None else None
        else:
            sim.stats = sim._stats_local
        sim.neighbours.predicted_move = math.sqrt(moved) if moved is not None else None

    times = {"guard": [], "stub": [], "no_ledger": []}
    guard_own = []
    for _ in range(rounds):
        for kind in ("guard", "stub", "no_ledger"):
            sim.guard.check = real if kind != "stub" else stub
            if kind == "no_ledger":
                sim.remove_recorder(sim.ledger)
            g0 = sim.timers["guard"]
            comm.Barrier()
            t0 = time.perf_counter()
            sim.run(n_steps, progress=False)
            t = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
            times[kind].append(t / n_steps)
            if kind == "no_ledger":
                sim.add_recorder(sim.ledger)  # it missed steps: it starts its books again
            if kind == "guard":
                guard_own.append(comm.allreduce((sim.timers["guard"] - g0) / n_steps, op=MPI.MAX))
    sim.guard.check = real
    g, s, nl = (statistics.median(times[k]) for k in ("guard", "stub", "no_ledger"))
    return {"case": name, "ranks": comm.Get_size(), "step_guard": g, "step_stub": s, "step_no_ledger": nl,
            "guard_call": statistics.median(guard_own), "overhead": (g - s) / g, "ledger_overhead": (g - nl) / g}


# ------------------------------------------------------------------ the study
SECTIONS = ("stiff", "critical", "extreme", "dense", "guard")


def study(quick: bool, log=print, only=SECTIONS) -> dict:
    res = {}
    if "dense" in only:
        log("dense sheared pack, DCDEM")
        res["dense"] = dense_cases(quick, log)
    if "stiff" in only:
        _stiff(res, quick, log)
    if "critical" in only:
        log("critical time step")
        res["critical"] = critical_cases(quick)
        for c in res["critical"]:
            log(f"  {c['case']} e_n={c['e_n']} {c['integrator']}: linear {c['linear_limit']:.4g}, measured "
                f"{c['measured']}, refusal {c['refusal_dt']:.4g}")
    if "extreme" in only:
        log("extreme cases")
        res["extreme"] = extreme_cases(quick, log)
    if "guard" in only:
        _guard(res, quick, log)
    return res


def _stiff(res, quick, log):
    ks = (1e4, 1e6, 1e8, 1e10) if quick else (1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10)
    log("stiff springs: 100 elastic bounces between walls")
    res["stiff"] = []
    for k in ks:
        for method in ("dem", "dcdem"):
            r = stiff_bounce(k, method, "velocity_verlet", spc=200.0, collisions=100)
            res["stiff"].append(r)
            log(f"  k_n = {k:.0e} {method}: {r.get('energy_error', r.get('error'))}")
    res["stiff_spc"] = [stiff_bounce(1e6, m, i, spc=s, collisions=100)
                        for m in ("dem", "dcdem") for i in ("velocity_verlet", "semi_implicit_euler")
                        for s in ((50, 200) if quick else (50, 200, 1000))]


def _guard(res, quick, log):
    log("guard cost")
    res["guard"] = []
    for name in ("normal_impact_dem", "shear_dem", "shear_dcdem"):
        res["guard"].append(guard_timing(name, n_steps=200 if quick else 500, rounds=3 if quick else 5))
    for name in ("shear_dem", "shear_dcdem"):
        try:
            os.environ["PDCDEM_BENCH_STEPS"] = "200" if quick else "500"
            res["guard"].append(launch_2_ranks("guard", name))
        except Exception as e:  # no launcher: say so in the report
            res["guard"].append({"case": name, "ranks": 2, "error": str(e)})
    for g in res["guard"]:
        log(f"  {g}")


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _short_case(c) -> str:
    name = c["case"].replace("grain between walls", "grain, walls").replace("hexagonal pack 6x4", "hex pack")
    return f"{name}, e_n = {c['e_n']:g}, {'VV' if c['integrator'] == 'velocity_verlet' else 'SIE'}"


def blowup_figure(res: dict, out: Path) -> str:
    """Measured blow-up dt of every critical case against the code's refusal and warning dt,
    the scheme's linear limit and the textbook 2/omega_0 (one row per case)."""
    plt = _plt()
    rows = res["critical"]
    fig, ax = plt.subplots(figsize=(9.0, 0.42 * len(rows) + 1.6))
    y = np.arange(len(rows))[::-1]
    seen = set()

    def once(label):  # each legend entry once
        if label in seen:
            return None
        seen.add(label)
        return label

    ms = 1e3
    for k, c in zip(y, rows):
        ax.plot([c["refusal_dt"] * ms] * 2, [k - 0.35, k + 0.35], color="C3", lw=3, label=once("refused above"))
        warn = c.get("warning_dt")
        if warn is not None and warn == warn:
            ax.plot([warn * ms] * 2, [k - 0.35, k + 0.35], color="C1", lw=3, label=once("warned above (packs)"))
        ax.plot(c["linear_limit"] * ms, k, "k|", ms=14, mew=1.5, label=once("linear limit of the scheme"))
        ax.plot(c["pair_limit"] * ms, k, marker="x", color="0.5", ls="none", label=once("textbook 2/omega_0"))
        for method, marker, colour in (("dem", "o", "C0"), ("dcdem", "s", "C2")):
            if method in c["measured"]:
                ax.plot(c["measured"][method] * ms, k, marker=marker, color=colour, ls="none", ms=7,
                        label=once(f"measured blow-up, {method.upper()}"))
    ax.set_yticks(y)
    ax.set_yticklabels([_short_case(c) for c in rows], fontsize=8)
    ax.set_xscale("log")
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter
    ticks = [t for t in (0.1, 0.15, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0)
             if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("time step dt [ms] (log scale)")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, framealpha=0.9)
    ax.set_title("Critical time step: measured blow-ups against the code's refusal and warning", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "blowup_dt.png", dpi=110)
    plt.close(fig)
    return "blowup_dt.png"


def energy_figure(res: dict, out: Path) -> str:
    """Energy error after 100 elastic bounces against k_n (200 steps per collision), and at
    k_n = 1e6 N/m against steps per collision, DEM and DCDEM."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for method, marker in (("dem", "o"), ("dcdem", "s")):
        rows = [r for r in res["stiff"] if r["method"] == method and r["ok"]]
        a.loglog([r["k_n"] for r in rows], [max(abs(r["energy_error"]), 1e-16) for r in rows], marker + "-",
                 label=f"{method.upper()}: |energy error| after 100 bounces")
        a.loglog([r["k_n"] for r in rows], [max(r["ledger"], 1e-16) for r in rows], marker + ":", alpha=0.7,
                 label=f"{method.upper()}: max ledger balance error")
        for integ, ls in (("velocity_verlet", "-"), ("semi_implicit_euler", "--")):
            sel = [r for r in res["stiff_spc"] if r["method"] == method and r["integrator"] == integ and r.get("ok")]
            if sel:
                b.loglog([r["spc"] for r in sel], [max(abs(r["energy_error"]), 1e-16) for r in sel], marker + ls,
                         label=f"{method.upper()} {'VV' if integ == 'velocity_verlet' else 'SIE'}")
    a.axhline(1e-6, color="0.5", lw=0.8, ls="--", label="1e-6 target")
    a.set_xlabel("normal stiffness k_n [N/m]")
    a.set_ylabel("relative energy error")
    a.set_title(f"{res['stiff'][0]['spc']:g} steps per collision (dt ~ 1/sqrt(k_n))", fontsize=9)
    a.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.24), ncol=2)
    b.set_xlabel("steps per collision")
    b.set_ylabel("|energy error| after 100 bounces")
    b.set_title("k_n = 1e6 N/m (VV and SIE coincide: e_n = 1, the same positions)", fontsize=9)
    b.legend(fontsize=7)
    for ax in (a, b):
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out / "energy_vs_stiffness.png", dpi=110)
    plt.close(fig)
    return "energy_vs_stiffness.png"


def summary_section(res: dict) -> str:
    """What to take away and what to do, from the measured numbers."""
    lines = ["## Summary: what to take away\n\n"]
    crit = res.get("critical", [])
    pairs = [c for c in crit if c["grains"] <= 2]
    packs = [c for c in crit if c["grains"] > 2]
    if pairs:
        m = min(pairs, key=lambda c: min(c["measured"].values()) / c["refusal_dt"])
        ratio = min(m["measured"].values()) / m["refusal_dt"]
        text = (f"- **The code refuses a dt before it blows up a grain in lasting contact**: every measured blow-up of "
                f"a grain between walls lies above the refusal dt, by {ratio:.2f}x at least ({_short_case(m)}). ")
        sticking = [c for c in pairs if "sticking" in c["case"]]
        if sticking:
            worst = min(sticking, key=lambda c: c["measured"]["dem"] / c["pair_limit"])
            text += (f"The textbook 2/omega_0 would have let a sticking grain run at "
                     f"{worst['pair_limit'] / worst['measured']['dem']:.1f}x its blow-up dt ({_short_case(worst)}).")
        lines.append(text + "\n")
    if packs:
        dem = [(c["measured"]["dem"] / c["warning_dt"], c) for c in packs if "dem" in c["measured"]]
        r, c = min(dem, key=lambda x: x[0])
        lines.append(f"- **Dense packs**: DEM blows up above the warning dt in every case (by {r:.2f}x at least, "
                     f"{_short_case(c)}), below the refusal in some: **heed the warning** in dense flows, it is the "
                     "limit that applies there.\n")
        low = [(c["measured"]["dcdem"] / c["warning_dt"], c) for c in packs if "dcdem" in c["measured"]
               and c["measured"]["dcdem"] < c["warning_dt"]]
        if low:
            r, c = min(low, key=lambda x: x[0])
            vv_ok = all(x["measured"]["dcdem"] > x["warning_dt"] for x in packs
                        if "dcdem" in x["measured"] and x["integrator"] == "velocity_verlet")
            caught = "sticking" in c["case"] and c["integrator"] == "semi_implicit_euler" and \
                r > timestep.DCDEM_SIE_FRICTION
            lines.append(f"- **A DCDEM dense pack blew up below the warning**: {_short_case(c)} at {r:.2f} of the "
                         "warning dt, a response of the DCDEM force, not of the integrator (DEM's pack is stable "
                         "there). " + (f"The dt check warns such scenes (DCDEM with the paper's candidate radius ds, "
                                       "semi-implicit Euler, friction: the default ds + overlap holds there, "
                                       f"docs/model.md §12) above {timestep.DCDEM_SIE_FRICTION} of the warning dt "
                                       "(`pdcdem/timestep.py`)"
                                       if caught else "The code neither refuses nor warns it")
                         + ("; with velocity Verlet (the default) every DCDEM pack held above the warning: keep it "
                            "for dense DCDEM flows" if vv_ok else "; stay well below the warning with dense DCDEM "
                            "flows") + ".\n")
    stiff = [r for r in res.get("stiff", []) if r.get("ok")]
    if stiff:
        d = max(abs(r["energy_error"]) for r in stiff if r["method"] == "dem")
        c = max(abs(r["energy_error"]) for r in stiff if r["method"] == "dcdem")
        ks = sorted({r["k_n"] for r in stiff})
        lines.append(f"- **Stiffness costs steps, not accuracy**: at {stiff[0]['spc']:g} steps per collision, 100 "
                     f"elastic bounces keep their energy to {d:.1e} (DEM) and {c:.1e} (DCDEM) at every k_n from "
                     f"{ks[0]:.0e} to {ks[-1]:.0e} N/m; dt falls as 1/sqrt(k_n).\n")
    dense = res.get("dense", [])
    if dense:
        ok = sum(d["default"]["pass"] for d in dense)
        lost = [d for d in dense if d["ds"]["ended"] != "end"]
        lines.append(f"- **Dense sheared pack (DCDEM)**: {ok} of {len(dense)} cases (Np, k_n) end physical with the "
                     "default candidate radius ds + overlap; with the paper's ds "
                     + (f"{len(lost)} of {len(dense)} collapse (the lost contact centre: the guard stops them)"
                        if lost else "every case also ran") + " (table 'Dense sheared pack').\n")
    ext = res.get("extreme", [])
    if ext:
        fails = [r["case"] for r in ext if not r["pass"]]
        lines.append(f"- **Extreme cases**: {len(ext) - len(fails)} of {len(ext)} end physical or with a named refusal"
                     + (f"; not: {'; '.join(fails)} (the DCDEM limits of docs/model.md)" if fails else "") + ".\n")
    g = [x for x in res.get("guard", []) if "error" not in x and x["ranks"] == 1]
    if g:
        lines.append(f"- **The guards are cheap**: {min(x['guard_call'] for x in g) * 1e6:.1f}-"
                     f"{max(x['guard_call'] for x in g) * 1e6:.1f} us a step on one rank (table 'Guard cost').\n")
    lines.append("\nDeveloper detail follows: every table and how it was measured.\n\n")
    return "".join(lines)


def write_report(res: dict, out: Path, command: str, elapsed: float):
    out.mkdir(parents=True, exist_ok=True)
    t = [header("Numerical stability: stiff springs, critical time step, extreme cases, guards", command,
                res.get("load"))]
    t.append(summary_section(res))
    t.append(f"Study run time {elapsed / 60:.1f} min. Raw numbers: `results.json`.\n\n")
    runs = res.get("section_runs", {})
    if len(set(runs.values())) > 1:
        t.append("Sections from different runs (`--only`): " + "; ".join(f"{k}: {v}" for k, v in runs.items())
                 + ".\n\n")
    t.append("## Stiff springs\n\nOne elastic frictionless grain (R = 0.02 m, 1.26 kg) bounces 100 times between two "
             "static walls (flight between them t_c/pi, so the bounces fall on different phases of the step grid); "
             f"dt = t_c/{res['stiff'][0]['spc']:g} from `steps_per_collision`; the speed gives a peak overlap of 0.05 R at every k_n (the "
             "cases differ only in scale). Energy error = KE in flight after the 100th bounce / KE before - 1.\n\n"
             "| k_n [N/m] | method | integrator | dt [s] | steps | energy error | max ledger error |\n"
             "| --- | --- | --- | --- | --- | --- | --- |\n")
    for r in res["stiff"]:
        if r["ok"]:
            t.append(f"| {r['k_n']:.0e} | {r['method'].upper()} | {r['integrator']} | {r['dt']:.3g} | {r['steps']} | "
                     f"{r['energy_error']:+.2e} | {r['ledger']:.1e} |\n")
        else:
            t.append(f"| {r['k_n']:.0e} | {r['method'].upper()} | {r['integrator']} | - | - | {r['error']} | |\n")
    ran = all(r["ok"] for r in res["stiff"])
    for method in ("dem", "dcdem"):
        vv = [abs(r["energy_error"]) for r in res["stiff"] if r["ok"] and r["method"] == method]
        t.append(f"\n{method.upper()}, velocity Verlet, {res['stiff'][0]['spc']:g} steps per collision: largest |energy error| over 100 "
                 f"bounces {max(vv):.1e} ({'within' if max(vv) < 1e-6 else '**not within**'} the 1e-6 target).")
    t.append(f" {'Every case ran to its end.' if ran else '**Some cases did not run to the end** (table).'}\n\n"
             "k_n = 1e6 N/m against steps per collision:\n\n| method | integrator | spc | energy error after 100 "
             "bounces | max ledger error (in contact) |\n| --- | --- | --- | --- | --- |\n")
    for r in res["stiff_spc"]:
        t.append(f"| {r['method'].upper()} | {r['integrator']} | {r['spc']:g} | {r['energy_error']:+.2e} | "
                 f"{r['ledger']:.1e} |\n")
    t.append("\nSIE and VV give the same velocities in flight for e_n = 1 (the same positions, and no force out of "
             "contact); the ledger during contact sees SIE's O(dt) energy error. DCDEM's ledger error during contact "
             "does not shrink with dt: it is the gap between the DCDEM wall force and the spring energy the ledger "
             "defines for it (alpha-weighted mean of 1/2 k dx^2 over the points), not an integration error.\n")
    t.append(f"\n![energy error against stiffness]({energy_figure(res, out)})\n")
    t.append("\n## Critical time step\n\nPersistent contacts, perturbed from equilibrium (velocities 1e-4 m/s, "
             "spins 1e-4/R rad/s), each run for the same simulated time (1500 steps at the linear limit) at a "
             "bisected dt; it blows up when the kinetic energy at some step exceeds 100 times the largest of the same "
             "run at a 4x smaller dt (10x for DCDEM, whose pack built from the DEM equilibrium is not at rest), or a "
             "guard stops it. *Linear limit*: the dt where the spectral radius of the code's own one-step map "
             "(VV with the predicted dashpot velocity, or SIE) for the linearised springs and dashpots passes 1. "
             "*Pair limit*: the textbook 2/omega_0 = 2/sqrt(k_n/m*) for two grains. *Refusal*: the largest dt the code "
             f"accepts (`pdcdem/timestep.py`), DT_SAFETY = {timestep.DT_SAFETY} of the linear limit of two grains in "
             "contact, sticking when mu > 0 (a scene with walls or more than two grains, where contacts last). "
             f"*Warning*: the dt above which a scene of more than two grains is warned, DT_SAFETY of the linear limit "
             "of a dense hexagonal pack of its grains.\n\n"
             "| configuration | e_n | integrator | linear limit [s] | measured blow-up [s] | 2/omega_max | "
             "pair limit | refusal dt | blow-up / refusal | warning dt | blow-up / warning |\n"
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n")
    for c in res["critical"]:
        meas = ", ".join(f"{m.upper()} {v:.4g}" for m, v in c["measured"].items())
        low = min(c["measured"].values())
        warn = c.get("warning_dt", math.nan)
        t.append(f"| {c['case']} | {c['e_n']:g} | {c['integrator']} | {c['linear_limit']:.4g} | {meas} | "
                 f"{c['undamped_2_over_omega_max']:.4g} | {c['pair_limit']:.4g} | {c['refusal_dt']:.4g} | "
                 f"**{low / c['refusal_dt']:.2f}** | " + (f"{warn:.4g} | **{low / warn:.2f}** |\n" if warn == warn
                                                           else "- | - |\n"))
    t.append(f"\n![measured blow-up dt against the code's limits]({blowup_figure(res, out)})\n\n"
             "Each row is one case of the table: the measured blow-up dt of DEM and DCDEM against the code's refusal "
             "(red: a scene with that dt does not start) and warning (orange) thresholds, the linear limit of the "
             "scheme, and the textbook 2/omega_0. A blow-up right of the threshold that applies to the case (refusal "
             "for two grains, warning for a pack) is caught before it happens.\n")
    guarded = [min(c["measured"].values()) / (c["warning_dt"] if c.get("warning_dt", math.nan) == c.get(
        "warning_dt", math.nan) else c["refusal_dt"]) for c in res["critical"]]
    refused = [min(c["measured"].values()) / c["refusal_dt"] for c in res["critical"]]
    t.append(f"\nSmallest margin blow-up / refusal: {min(refused, default=math.nan):.2f}; blow-up over the lower "
             f"of refusal and warning: {min(guarded, default=math.nan):.2f}. " +
             ("Every measured blow-up lies above the threshold the code refuses or warns at. " if min(guarded) > 1 else
              "**A measured blow-up lies below the threshold the code refuses or warns at** (rows with a margin "
              "below 1). ") +
             "".join(f"DCDEM's blow-up in '{c['case']}' (e_n = {c['e_n']:g}, {c['integrator']}) at "
                     f"{c['measured']['dcdem']:.4g} s lies far below DEM's {c['measured']['dem']:.4g} s and the linear "
                     "limit of the scheme: it is not a time-step limit of the integrator but the DCDEM force's own "
                     "response (its pair force is not conservative, docs/accuracy), which the bisection takes for "
                     "the lower edge; " + (f"the dt check warns it (DCDEM, semi-implicit Euler and friction: "
                                           f"above {timestep.DCDEM_SIE_FRICTION} of the warning dt). "
                                           if c["integrator"] == "semi_implicit_euler" and "sticking" in c["case"]
                                           and c["measured"]["dcdem"] > timestep.DCDEM_SIE_FRICTION * c["warning_dt"]
                                           else "the code neither refuses nor warns it. ")
                     for c in res["critical"] if "dcdem" in c["measured"]
                     and c["measured"]["dcdem"] < 0.5 * c["measured"]["dem"]) +
             "The textbook pair limit counts one normal spring; a grain with several contacts, and above all the "
             "tangential springs acting on the spin (J = m R^2/2, lever R: the rotational mode of a sticking contact "
             "is faster than its normal mode), have higher frequencies, and velocity Verlet integrates the tangential "
             "springs with its predicted velocity (xi += v_pred dt), which the linear analysis shows lowers its limit "
             "below SIE's. So the code takes its thresholds from the same linear analysis of its own scheme. The "
             "dense-pack limit only warns: a scene's packing is not known before it runs, and the paper's shear cell "
             "at 15 steps per collision is below it while a dilute flow at 10 would be refused for a density it never "
             "reaches. Above the limit a contact that can open or slide need not end in NaN: the oscillation saturates "
             "when it reaches the overlap or the Coulomb cap, and the spin then chatters from step to step at the cap "
             "(energy pumped in by the scheme, dissipated by friction): no guard sees it.\n\n")
    if res.get("dense"):
        d0 = res["dense"][0]["default"]
        t.append(f"## Dense sheared pack\n\nDCDEM in a triangular lattice of {d0['grains']} grains (R = {R} m) at a "
                 f"solid fraction of {DENSE_FRACTION} in a Lees-Edwards cell sheared at {DENSE_SHEAR:g} /s, e_n = 0.8, "
                 f"mu = 0.5, 15 steps per collision, started with {DENSE_NOISE} m/s of seeded noise, run to a shear "
                 f"strain of {d0['strain']:g}; statistics sampled 20 times, contacts over the second half. Each case "
                 "with the default candidate radius (ds + the pair's overlap) and with the paper's ds, and DEM in "
                 "the same pack. Z: contacts per grain; max overlap: the largest of the 20 samples. Pass: the "
                 "default run ends (no guard stop), no pair lost its contact centre, overlap below 0.15 R (three "
                 "quarters of the guard's small-deformation limit).\n\n"
                 "| k_n [N/m] | Np | steps | default (ds_plus_overlap) | pass | paper's ds | DEM |\n"
                 "| --- | --- | --- | --- | --- | --- | --- |\n")
        for d in res["dense"]:
            a, b = d["default"], d["ds"]
            dem = _dense_text(d["dem"]) if "dem" in d else "-"
            t.append(f"| {a['k_n']:.0e} | {a['points']} | {a.get('steps', '-')} | {_dense_text(a)} | "
                     f"{'pass' if a['pass'] else '**FAIL**'} | {_dense_text(b).replace('|', '/')} | {dem} |\n")
        t.append("\n")
    t.append("## Extreme cases\n\n| case | expected | observed | pass |\n| --- | --- | --- | --- |\n")
    for r in res["extreme"]:
        obs = r["observed"].replace("|", "/").replace("\n", " ")
        t.append(f"| {r['case']} | {r['expected']} | {obs} | {'pass' if r['pass'] else '**FAIL**'} |\n")
    n_fail = sum(not r["pass"] for r in res["extreme"])
    t.append(f"\n{len(res['extreme']) - n_fail} of {len(res['extreme'])} pass. 'Impulse asymmetry' is "
             "|J_1 + J_2| / |J_2| over the run (0 for DEM: Newton's third law to the bit); KE after/before above 1 "
             "means the run created energy. No case gave NaN or hung.\n\n")
    t.append("## Guard cost\n\nThe guard (per step, collective: non-finite state, overlap beyond "
             "`guards.max_overlap_fraction`, history overflow, stop requests; its checks are taken in the step's "
             "last pass over the grains, and on 2 ranks one reduction carries them with the statistics and the "
             "rebuild test's displacement) against a stub that only reduces the statistics and the displacement "
             "(what a step needs without checks). The energy ledger keeps its own running sums and reduces them "
             "at its rows only. Median of interleaved rounds, on the step path (`compiled_loop=False`): one "
             "rank's runs otherwise take the compiled loop, where the guard's pass is the correcting kick's "
             "own (physics/steploop.py) and has no call of its own to time.\n\n"
             "| case | ranks | step with guard [us] | step with stub [us] | guard call [us] | guard overhead | "
             "step without ledger [us] | ledger overhead |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n")
    for g in res["guard"]:
        if "error" in g:
            t.append(f"| {g['case']} | {g['ranks']} | {g['error'][:80]} | | | | | |\n")
        else:
            t.append(f"| {g['case']} | {g['ranks']} | {g['step_guard'] * 1e6:.1f} | {g['step_stub'] * 1e6:.1f} | "
                     f"{g['guard_call'] * 1e6:.1f} | {g['overhead'] * 100:+.1f}% | {g['step_no_ledger'] * 1e6:.1f} | "
                     f"{g['ledger_overhead'] * 100:+.1f}% |\n")
    t.append("\n'guard call' is the time inside the guard itself (timers['guard']), which bounds its cost from above "
             "(it includes the reduction the stub also does, and on 2 ranks the wait for the other rank). The "
             "overhead column is the difference of two noisy medians.\n")
    (out / "README.md").write_text("".join(t))
    (out / "results.json").write_text(json.dumps(res, indent=1, default=float))


def add_arguments(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_true", help="a subset that finishes in a few minutes")
    p.add_argument("-o", "--out", type=Path, default=None, help="report folder (default docs/stability)")
    p.add_argument("--only", default=None,
                   help=f"comma-separated sections to run ({', '.join(SECTIONS)}), the others kept from the report "
                        "folder's results.json (the report says which run each section comes from)")
    p.add_argument("--from-raw", action="store_true",
                   help="rewrite the report and figures from the report folder's results.json, without running")


def main(args) -> int:
    from mpi4py import MPI
    if MPI.COMM_WORLD.Get_size() > 1:
        print("pdcdem study stability: run it on one rank (it launches its own 2-rank runs)", file=sys.stderr)
        return 2
    out = args.out or ROOT / "docs" / "stability"
    command = "python -m pdcdem study stability" + (" --quick" if args.quick else "")
    if args.from_raw:
        raw = out / "results.json"
        if not raw.exists():
            print(f"pdcdem study stability: --from-raw: no {raw}; run the study first", file=sys.stderr)
            return 2
        res = json.loads(raw.read_text())
        write_report(res, out, res.get("command", command), res.get("elapsed", math.nan))
        print(f"report: {out / 'README.md'}")
        return 0
    only = SECTIONS
    earlier = {}
    if args.only:
        only = tuple(x.strip() for x in args.only.split(","))
        bad = [x for x in only if x not in SECTIONS]
        raw = out / "results.json"
        if bad or not raw.exists():
            print(f"pdcdem study stability: --only: " + (f"unknown sections {bad}; choose from {', '.join(SECTIONS)}"
                  if bad else f"no {raw} to keep the other sections from; run the whole study first"),
                  file=sys.stderr)
            return 2
        earlier = json.loads(raw.read_text())
        command += f" --only {','.join(only)}"
    t0 = time.perf_counter()
    load_start = os.getloadavg()[0]
    res = study(args.quick, log=lambda s: print(s, flush=True), only=only)
    res["load"] = (load_start, os.getloadavg()[0])
    res["elapsed"] = time.perf_counter() - t0
    now = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    res["section_runs"] = {k: now for k in only}
    res["command"] = command
    if earlier:
        kept = {k: v for k, v in earlier.items() if k not in res and k not in ("load", "elapsed", "section_runs")}
        runs = earlier.get("section_runs", {k: "the earlier run" for k in SECTIONS if k in earlier})
        res["section_runs"] = {k: runs.get(k, "the earlier run") for k in kept if k in SECTIONS} | res["section_runs"]
        res |= kept
        res["elapsed"] += earlier.get("elapsed", 0.0)
    write_report(res, out, command, res["elapsed"])
    print(f"report: {out / 'README.md'}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        mpi_worker(*sys.argv[2:])
    else:
        sys.exit("usage: python -m pdcdem study stability [--quick]")
