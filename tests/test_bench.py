"""The benchmark's machinery (pdcdem/bench.py, pdcdem/io/lammps.py, `./run lammps`): its dense
state, its counts, the LAMMPS input it writes and reads, the install path's handling of the MPI
alternatives, and the --quick pipeline end to end. Timings are never asserted."""
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pdcdem import bench
from pdcdem.io import lammps

ROOT = Path(__file__).resolve().parents[1]


def test_dense_lattice_is_at_the_solid_fraction_without_overlaps():
    n = 1428
    pos, vel, radius = bench.dense_lattice(n)
    lx, ly = bench.lattice_box(n)
    assert len(pos) == n
    assert np.sum(np.pi * radius ** 2) / (lx * ly) == pytest.approx(0.80, rel=1e-12)
    assert pos[:, 0].min() >= 0 and pos[:, 0].max() < lx and pos[:, 1].min() > 0 and pos[:, 1].max() < ly
    # nearest centres one lattice spacing apart, across the periodic images too: a gap of 6.5% of d
    a = bench.lattice_spacing()
    assert a / (2 * bench.DENSE_RADIUS) == pytest.approx(math.sqrt(math.pi / (2 * math.sqrt(3)) / 0.8), rel=1e-12)
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= lx * np.round(d[..., 0] / lx)
    d[..., 1] -= ly * np.round(d[..., 1] / ly)
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(n) * 1e9
    assert dist.min() == pytest.approx(a, rel=1e-9)
    # the linear Lees-Edwards profile under the noise: slope gamma_dot, mean zero
    slope = np.polyfit(pos[:, 1], vel[:, 0], 1)[0]
    assert slope == pytest.approx(bench.DENSE_SHEAR, rel=0.05)
    assert np.std(vel[:, 1]) == pytest.approx(bench.DENSE_NOISE, rel=0.1)


def test_warm_up_is_one_seam_period_in_whole_steps():
    for n in (480, 5712, 57120):
        dt, steps = bench.warm_schedule(n)
        lx, ly = bench.lattice_box(n)
        assert steps * dt * bench.DENSE_SHEAR * ly == pytest.approx(lx, rel=1e-12)
        # dt at most the scene's t_c / 15, and within one step of it
        dt15 = lx / (bench.DENSE_SHEAR * ly) / (steps - 1)
        assert dt < dt15
    assert bench.warm_schedule(5712)[1] == pytest.approx(3030, abs=2)  # the 3,000 warm steps


def test_lammps_data_file_is_triclinic_with_diameters_masses_and_spins(tmp_path):
    pos = np.array([[0.1, 0.2], [0.3, 0.4]])
    vel = np.array([[1.0, -2.0], [0.5, 0.25]])
    path = lammps.write_data(tmp_path / "x.data", pos, vel, np.array([0.02, 0.03]), 1000.0, 1.5, (0.0, 0.8),
                             tilt=0.0, spin=np.array([3.0, -4.0]))
    text = path.read_text().splitlines()
    assert "2 atoms" in text and "0.0 1.5 xlo xhi" in text and "0.0 0.8 ylo yhi" in text
    assert "-0.03 0.03 zlo zhi" in text and "0.0 0.0 0.0 xy xz yz" in text
    atoms = text[text.index("Atoms # sphere") + 2:][:2]
    assert atoms[1].split() == ["2", "1", "0.06", "1000.0", "0.3", "0.4", "0.0"]
    vels = text[text.index("Velocities") + 2:][:2]
    assert vels[0].split() == ["1", "1.0", "-2.0", "0.0", "0.0", "0.0", "3.0"]
    # orthogonal without tilt
    lammps.write_data(tmp_path / "y.data", pos, vel, np.array([0.02, 0.03]), 1000.0, 1.5, (0.0, 0.8))
    assert "xy xz yz" not in (tmp_path / "y.data").read_text()
    with pytest.raises(ValueError, match="expected"):
        lammps.write_data(tmp_path / "z.data", pos, vel[:1], np.array([0.02, 0.03]), 1000.0, 1.5, (0.0, 0.8))


def test_lammps_damping_matches_pdcdem_dashpot():
    # pdcdem: C_n = beta sqrt(m_eff k_n); LAMMPS's dashpot force is m_eff gamma_n v_n
    k_n, beta, m_eff = 5e5, 0.07, 0.6
    g_n, g_t = lammps.damping(k_n, beta, 0.8, m_eff)
    assert m_eff * g_n == pytest.approx(beta * math.sqrt(m_eff * k_n), rel=1e-14)
    assert g_t == pytest.approx(0.8 * g_n, rel=1e-14)


def test_lammps_deck_has_the_lees_edwards_box_and_the_law():
    text = lammps.deck(k_n=5e5, k_t=4e5, mu=0.5, beta=0.07, ct_ratio=0.9, mass=1.2, areal_density=1000.0, dt=2e-4,
                       skin=0.006, boundary="lees_edwards", shear_rate=2.0, warm=30, steps=10, repeats=2)
    lines = text.splitlines()
    assert "fix shear all deform 1 xy erate 2.0 remap v" in lines and "boundary p p p" in lines
    assert "comm_modify vel yes" in lines and "set type 1 density/disc 1000.0" in lines
    g_n = 0.07 * math.sqrt(5e5 / 0.6)
    law = [ln for ln in lines if ln.startswith("pair_style")][0].split()
    assert law[:4] == ["pair_style", "gran/hooke/history", "500000.0", "400000.0"]
    assert float(law[4]) == pytest.approx(g_n, rel=1e-14) and float(law[5]) == pytest.approx(0.9 * g_n, rel=1e-14)
    assert law[6:] == ["0.5", "1"]
    assert [ln for ln in lines if ln.startswith("run")] == ["run 30", "run 10", "run 10"]
    walls = lammps.deck(k_n=5e5, k_t=4e5, mu=0.5, beta=0.07, ct_ratio=0.9, mass=1.2, areal_density=1000.0, dt=2e-4,
                        skin=0.006, boundary="walls", walls=((0.0, -0.5), (1.0, 0.5)), warm=1, steps=1, repeats=1)
    assert "boundary p f p" in walls and "yplane NULL 1.0 shear x 0.5" in walls and "deform" not in walls
    with pytest.raises(ValueError, match="boundary"):
        lammps.deck(k_n=1, k_t=1, mu=0, beta=0, ct_ratio=1, mass=1, areal_density=1, dt=1, skin=0, boundary="open",
                    warm=1, steps=1, repeats=1)


def test_parse_log_reads_loops_builds_and_thermo():
    log = """LAMMPS (29 Sep 2021 - Update 2)
Step c_zbar c_p 
       0            0            0 
      30    1.5416667    812.84012 
Loop time of 0.0123 on 1 procs for 30 steps with 480 atoms
Neighbor list builds = 7
Step c_zbar c_p 
      30    1.5416667    812.84012 
      40        1.625    830.5 
Loop time of 0.00456 on 1 procs for 10 steps with 480 atoms
Neighbor list builds = 2
"""
    got = lammps.parse_log(log)
    assert got["loops"] == [0.0123, 0.00456] and got["builds"] == [7, 2]
    assert got["thermo"][1] == [(30.0, 1.5416667, 812.84012), (40.0, 1.625, 830.5)]
    assert got["version"] == "29 Sep 2021 - Update 2"


def test_the_summary_and_targets_are_computed_from_the_rows(monkeypatch):
    def row(regime, n, method, points, ranks, ms, z=1.8, **extra):
        return dict(regime=regime, n=n, method=method, points=points, ranks=ranks, steps=100, median=ms * 0.1,
                    timers={"contacts": ms * 5e-4}, contacts_per_grain=z, pressure=800.0, rss_per_grain=1e3, **extra)
    results = [row("dilute", 357, "dem", None, 1, 0.03, 0.05), row("dilute", 357, "dem", None, 2, 0.06, 0.05),
               row("dilute", 357, "dcdem", 90, 1, 0.06, 0.05),
               row("dense", 57120, "dem", None, 1, 24.0), row("dense", 57120, "dem", None, 2, 13.0),
               row("dense", 57120, "dcdem", 90, 1, 120.0, 2.2, contact_sides=1e5, points_in_contact=5e5,
                   point_pairs_evaluated=1e6, recall_reads=1e6)]
    lmp = [dict(regime="dilute", n=357, ranks=1, steps=100, median=0.001, contacts_per_grain=0.05, pressure=1.0),
           dict(regime="dense", n=57120, ranks=1, steps=100, median=2.5, contacts_per_grain=1.8, pressure=800.0)]
    monkeypatch.setattr(bench, "IMPACT_BEFORE", {"dem": 300.0, "dcdem": 0.0})  # (0: not measured, no target)
    impact = {m: dict(method=m, steps=200, wall=0.02, cpu=0.012) for m in ("dem", "dcdem")}  # 60 us a step
    run = dict(results=results, lammps=lmp, warm={}, cold={}, impact=impact)
    text = "\n".join(bench.summary(run))
    assert "0.33x LAMMPS's speed" in text  # dilute: 1 ms / 3 ms
    assert "1.04x" in text                # dense: 25 ms / 24 ms
    assert "costs 2.0 DEM steps" in text and "costs 5.0 DEM steps" in text
    assert "two ranks are slower than one at every size measured (up to 357)" in text
    assert "two ranks run DEM at 92% parallel efficiency" in text
    rows = bench.targets(run)
    assert any("dense N = 57120 | pdcdem/LAMMPS = 1.04" in r and r.endswith("| yes |") for r in rows)
    assert any("dense N = 57120 (1 rank) | 5.0x | no |" in r for r in rows)
    assert any("2-rank efficiency >= 85% at dense N = 57120, DEM | 92% | yes |" in r for r in rows)
    for r in results:  # with the segments: the fastest ones' efficiency in brackets (each row's own fastest)
        r["segments"] = [r["median"], 0.5 * r["median"] if r["ranks"] == 2 else r["median"]]
    assert any("at dense N = 57120, DEM | 92% (fastest segments: 185%) | yes |" in r for r in bench.targets(run))
    assert any("dilute N = 357 (the paper's cell) | pdcdem/LAMMPS = 0.33 (30.0 vs 10.0 us a step) | no |" in r for r in rows)
    assert any("DCDEM Np = 90 step <= 2x DEM step, dilute N = 357 (1 rank) | 2.00x | yes |" in r for r in rows)
    assert any("2-grain impact >= 3x faster than at d3eb7f2 (DEM, CPU per step) | 5.0x | yes |" in r for r in rows)
    assert not any("(DCDEM, CPU per step)" in r for r in rows)
    assert ("Targets: 5 of 7 met; missed: DEM at least as fast as LAMMPS on 1 rank, dilute N = 357 (the paper's cell); "
            "DCDEM Np = 90 step <= 4x DEM step, dense N = 57120 (1 rank).") in text
    assert "| DEM | 200 | 20.0 ms | 100.0 | 60.0 | 300.0 |" in bench.impact_table(run)


# ---------------------------------------------------------------- ./run lammps (the install path)
def _stub(folder: Path, name: str, body: str):
    p = folder / name
    p.write_text("#!/bin/bash\n" + body)
    p.chmod(0o755)


@pytest.fixture
def fake_system(tmp_path):
    """A PATH of stubs: apt-get (its install of lammps switches both alternatives to Open MPI
    and provides lmp), update-alternatives over a state folder, and the few tools `run` needs."""
    bin_, state = tmp_path / "bin", tmp_path / "state"
    bin_.mkdir()
    state.mkdir()
    for tool in ("dirname", "readlink", "sed", "cat"):
        os.symlink(shutil.which(tool), bin_ / tool)
    _stub(bin_, "update-alternatives", f"""S={state}
echo "update-alternatives $*" >> $S/calls
case "$1" in
--query) [[ -f $S/$2 ]] && echo "Name: $2" && echo "Value: $(cat $S/$2)" ;;
--set) echo "$3" > $S/$2 ;;
esac
""")
    _stub(bin_, "apt-get", f"""S={state}
echo "apt-get $*" >> $S/calls
if [[ " $* " == *" install "* ]]; then
  echo /usr/bin/mpicc.openmpi > $S/mpi
  echo /usr/bin/mpirun.openmpi > $S/mpirun
  printf '#!/bin/bash\\necho lmp\\n' > {bin_}/lmp; chmod +x {bin_}/lmp
fi
""")

    def run(before=("/usr/bin/mpicc.mpich", "/usr/bin/mpirun.mpich"), euid="0", lmp=False):
        for name, value in zip(("mpi", "mpirun"), before):
            if value:
                (state / name).write_text(value + "\n")
        if lmp:
            _stub(bin_, "lmp", "echo lmp\n")
        env = {"PATH": str(bin_), "PDCDEM_EUID": euid, "HOME": str(tmp_path)}
        r = subprocess.run(["/bin/bash", str(ROOT / "run"), "lammps"], env=env, capture_output=True, text=True,
                           timeout=60)
        calls = (state / "calls").read_text() if (state / "calls").exists() else ""
        read = lambda name: (state / name).read_text().strip() if (state / name).exists() else None  # noqa: E731
        return r, calls, read("mpi"), read("mpirun"), (bin_ / "lmp").exists()
    return run


def test_lammps_install_as_root_puts_the_alternatives_back_to_mpich(fake_system):
    r, calls, mpi, mpirun, has_lmp = fake_system()
    assert r.returncode == 0, r.stderr
    assert "apt-get -qq install -y lammps" in calls and has_lmp
    assert (mpi, mpirun) == ("/usr/bin/mpicc.mpich", "/usr/bin/mpirun.mpich")
    assert "update-alternatives --set mpi /usr/bin/mpicc.mpich" in calls
    assert "update-alternatives --set mpirun /usr/bin/mpirun.mpich" in calls


def test_lammps_install_leaves_alternatives_that_were_not_mpich(fake_system):
    r, calls, mpi, mpirun, _ = fake_system(before=("/usr/bin/mpicc.openmpi", "/usr/bin/mpirun.mpich"))
    assert r.returncode == 0, r.stderr
    assert mpi == "/usr/bin/mpicc.openmpi" and mpirun == "/usr/bin/mpirun.mpich"
    assert "--set mpi " not in calls


def test_lammps_install_without_mpi_alternatives_still_installs(fake_system):
    r, calls, _, _, has_lmp = fake_system(before=(None, None))
    assert r.returncode == 0, r.stderr
    assert has_lmp and "--set" not in calls


def test_lammps_without_root_says_how_and_installs_nothing(fake_system):
    r, calls, mpi, _, has_lmp = fake_system(euid="1000")
    assert r.returncode == 0
    assert "apt-get" not in calls and not has_lmp and mpi == "/usr/bin/mpicc.mpich"
    assert "sudo apt-get install lammps" in r.stderr and "update-alternatives --set mpi /usr/bin/mpicc.mpich" in r.stderr


def test_lammps_present_installs_nothing(fake_system):
    r, calls, _, _, _ = fake_system(lmp=True)
    assert r.returncode == 0 and calls == ""


# ---------------------------------------------------------------- the pipeline
def test_quick_bench_writes_a_page_with_both_regimes(tmp_path):
    """`bench --quick` end to end (dense state, cases on 1 and 2 ranks, the LAMMPS deck when lmp
    is installed, the page): the page's rows are there, with the counts the run measured."""
    page, raw = tmp_path / "bench.md", tmp_path / "bench.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "pdcdem", "bench", "--quick", "-o", str(page), "--json", str(raw)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    text, run = page.read_text(), json.loads(raw.read_text())
    assert text.startswith("# Benchmark\n\n## Summary\n")
    assert "## Dilute" in text and "## Dense" in text and "## DCDEM: the cost per contact" in text
    dense = [x for x in run["results"] if x["regime"] == "dense"]
    assert {(x["method"], x["ranks"]) for x in dense} == {("dem", 1), ("dem", 2), ("dcdem", 1), ("dcdem", 2)}
    for x in dense:
        assert x["contacts_per_grain"] >= 1.0 and x["pressure"] > 0
    dc = [x for x in dense if x["method"] == "dcdem"]
    for x in dc:  # the count reproduces the kernel's own statistics of that step
        assert x["candidate_radius"] == "ds_plus_overlap"
        assert x["points_counted"] == x["points_in_contact"] and x["sides_counted"] == x["contact_sides"]
        assert x["point_pairs_evaluated"] >= x["points_in_contact"] > 0
    if shutil.which("lmp"):
        assert {(x["regime"], x["ranks"]) for x in run["lammps"]} == {("dilute", 1), ("dilute", 2), ("dense", 1),
                                                                       ("dense", 2)}
        assert "## Do the two codes agree?" in text
        assert [c["mu"] for c in run["check"]] == [0.5, 0.0]
        for c in run["check"]:
            assert c["lammps"]["contacts_per_grain"] > 0.5 and c["pdcdem"]["pressure"] > 0
            assert c["early_samples"] == c["same_samples"] == 10 and len(c["pdcdem"]["pressure_starts"]) == 4


def test_point_pair_count_reproduces_the_kernels_contact_statistics():
    """_count_point_pairs, on a DCDEM step's state, finds the kernel's own contacts and points
    in contact (ST_CONTACTS, ST_POINTS): a squeezed lattice, every grain touching six."""
    from pdcdem import scene as scn
    from pdcdem.physics.bundles import ST_CONTACTS, ST_POINTS
    from pdcdem.simulation import InitialState, Simulation
    cols, rows, r = 6, 6, 0.02
    a = 1.97 * r  # overlaps of 1.5% R
    lx, ly = cols * a, rows * a * math.sqrt(3) / 2
    j, i = np.divmod(np.arange(cols * rows), cols)
    pos = np.stack([(i + 0.5 * (j % 2) + 0.25) * a, (j + 0.5) * ly / rows], axis=1)
    rng = np.random.default_rng(3)
    angle = rng.uniform(0, 2 * np.pi, len(pos))
    for candidate in ("ds", "ds_plus_overlap"):
        s = scn.load("lees_edwards_shear", [f"domain.length_x={lx}", f"domain.length_y={ly}", "dcdem.points=90",
                                             f"dcdem.candidate_radius={candidate}", "output.progress=false"])
        sim = Simulation(s, initial=InitialState(pos, np.zeros_like(pos), np.full(len(pos), r), angle=angle))
        sim.run(1)
        found, evaluated, points, sides, reads = bench.count_point_pairs(sim)
        assert sides == sim.stats[ST_CONTACTS] == 6 * len(pos)
        assert points == sim.stats[ST_POINTS] > sides
        assert found >= evaluated >= points
        assert reads > 0


def test_readme_paragraph_is_replaced_between_its_markers(tmp_path):
    def row(regime, n, method, points, ranks, ms, z):
        return dict(regime=regime, n=n, method=method, points=points, ranks=ranks, steps=100, median=ms * 0.1,
                    timers={}, contacts_per_grain=z, pressure=1.0, rss_per_grain=1.0)
    run = dict(results=[row("dilute", 357, "dem", None, 1, 0.03, 0.04), row("dilute", 357, "dem", None, 2, 0.05, 0.04),
                        row("dilute", 357, "dcdem", 90, 1, 0.045, 0.04),
                        row("dense", 57120, "dem", None, 1, 24.0, 1.8), row("dense", 57120, "dem", None, 2, 12.5, 1.8)],
               lammps=[dict(regime="dense", n=57120, ranks=1, steps=100, median=2.4, contacts_per_grain=1.8)],
               took=1500.0, started="2026-12-18 12:00", loads=["0.5 0.5 0.5"])
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{bench.README_BEGIN}\nold text\n{bench.README_END}\nrest\n")
    assert bench.update_readme(readme, run)
    text = readme.read_text()
    assert "old text" not in text and text.startswith("intro\n") and text.endswith(f"{bench.README_END}\nrest\n")
    assert "(`./run bench`, 25 min; taken 2026-12-18 12:00)" in text
    assert ("first collisions): N = 357 (the paper's size): DEM 0.03 ms a step, DCDEM (Np = 90) 1.5 DEM steps, two "
            "ranks at 30% parallel efficiency.") in text
    assert "N = 57120: DEM at 1.00x LAMMPS's speed on one rank, two ranks at 96% parallel efficiency" in text
    assert "0.04 contacts per grain" in text and "1.80 contacts per grain" in text
    assert "here up to 357 grains), use one rank" in text
    (tmp_path / "other.md").write_text("no markers\n")
    assert not bench.update_readme(tmp_path / "other.md", run)


def test_loop_split_takes_contacts_from_the_step_path_and_the_rest_from_the_loop():
    from pdcdem.bench import loop_split
    timers = {"loop": 10.0, "neighbours": 1.0, "halo": 0.5, "integrate": 0.2, "guard": 0.1, "contacts": 0.3}
    assert loop_split(timers, {"contacts": 6.0, "integrate": 3.0}) == {
        "neighbours": 1.0, "halo": 0.5, "contacts": 6.0, "integrate": 4.0 + 0.2 + 0.1, "guard": 0.0}
    # never more contacts than the loop's whole time
    assert loop_split(timers, {"contacts": 20.0})["contacts"] == 10.0
    assert loop_split(timers, {"contacts": 20.0})["integrate"] == pytest.approx(0.3)


def test_a_case_in_the_compiled_loop_reports_a_split_and_every_segments_contacts():
    """A 1-rank row runs in the loop; its timers still split contacts from the rest, and the
    contact-log probe after each of several segments reads the contacts."""
    import argparse
    from pdcdem.bench import run_case
    sets = ["scene.method=dem", "grains.count=120", "domain.length_x=0.6", "domain.length_y=0.6",
            "initial.fluctuation=0.3", "output.progress=false", "time.t_end=100.0"]
    args = argparse.Namespace(scene="shear_cell", set=sets, initial=None, steps=150, warm=30, repeats=3, snapshots=0,
                              probe_every=0)
    res = run_case(args)
    split, t = res["step_path_split"], res["timers"]
    assert split is not None and split["contacts"] > 0 and split.get("loop", 0.0) == 0.0
    assert "loop" not in t and 0 < t["contacts"] <= res["median"] / res["steps"] and t["integrate"] >= 0
    assert res["contacts_per_grain"] > 0
