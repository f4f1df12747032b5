"""LAMMPS input for side-by-side runs of pdcdem's DEM: a data file of the grains and an input
deck with the same contact law, cell and time step, and the reading of LAMMPS's log.

    write_data(path, pos, vel, radius, areal_density, length_x, y_range, tilt=0.0, spin=None)
    deck(law, dt, boundary, ...)      the input script (walls or Lees-Edwards)
    parse_log(text)                   loop times, list builds and thermo rows of each `run`

The mapping (docs/bench.md, "The LAMMPS side"): `units si`, `dimension 2`, `atom_style
sphere`; disks of mass rho t pi R^2 (`set density/disc` with the areal density rho t) and
J = m R^2 / 2 (`fix nve/sphere disc`); `pair_style gran/hooke/history` with pdcdem's k_n, k_t
and mu. LAMMPS damps with m_eff gamma v: pdcdem's C_n = beta sqrt(m_eff k_n) gives gamma_n =
beta sqrt(k_n / m_eff) (m_eff = m / 2 between equal grains, m at a wall) and gamma_t = (C_t /
C_n) gamma_n. Flat moving walls are `fix wall/gran ... shear x V`; Lees-Edwards is a triclinic
box sheared by `fix deform ... xy erate gamma_dot remap v` (the image one cell up moves at
gamma_dot L_y and is shifted by the tilt xy, as pdcdem's seam), its tilt started one step ahead
(fix deform tilts after a step's forces). The laws differ in two terms by design, the slip reset
and the integrator; pdcdem's `contact.slip_reset = "force"` and `time.integrator =
"semi_implicit_euler"` are LAMMPS's (docs/model.md §2, "The slip reset, and LAMMPS").
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np


def _f(x) -> str:
    return repr(float(x))  # full precision, plain float syntax


def write_data(path, pos, vel, radius, areal_density: float, length_x: float, y_range: tuple[float, float],
               tilt: float | None = None, spin=None, title: str = "pdcdem grains") -> Path:
    """A LAMMPS data file (atom_style sphere) of these grains, one atom type, atom id = row + 1.

    The box is x in [0, length_x), y in y_range, z in [-R_max, R_max] (2D); `tilt` not None
    makes it triclinic with xy = tilt (Lees-Edwards: the seam's shift, 0 at the start).
    Each atom gets its diameter and the areal density (mass per area of disk: rho times
    thickness; LAMMPS's density/disc), velocities (vx, vy) and the spin about z."""
    pos, vel, radius = np.asarray(pos, float), np.asarray(vel, float), np.asarray(radius, float)
    n = len(pos)
    if pos.shape != (n, 2) or vel.shape != (n, 2) or radius.shape != (n,):
        raise ValueError(f"write_data: pos {pos.shape}, vel {vel.shape}, radius {radius.shape}: expected (n, 2), "
                         "(n, 2), (n,)")
    spin = np.zeros(n) if spin is None else np.asarray(spin, float)
    r = float(radius.max())
    lines = [f"{title} (written by pdcdem/io/lammps.py)", "", f"{n} atoms", "1 atom types", "",
             f"0.0 {_f(length_x)} xlo xhi", f"{_f(y_range[0])} {_f(y_range[1])} ylo yhi", f"{_f(-r)} {_f(r)} zlo zhi"]
    if tilt is not None:
        lines.append(f"{_f(tilt)} 0.0 0.0 xy xz yz")
    lines += ["", "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 {_f(2 * radius[i])} {_f(areal_density)} {_f(pos[i, 0])} {_f(pos[i, 1])} 0.0" for i in range(n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {_f(vel[i, 0])} {_f(vel[i, 1])} 0.0 0.0 0.0 {_f(spin[i])}" for i in range(n)]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


def damping(k_n: float, beta: float, ct_ratio: float, m_eff: float) -> tuple[float, float]:
    """LAMMPS's (gamma_n, gamma_t) [1/s] for pdcdem's dashpots C_n = beta sqrt(m_eff k_n) and
    C_t = ct_ratio C_n: LAMMPS's dashpot force is m_eff gamma v."""
    g_n = beta * math.sqrt(k_n / m_eff)
    return float(g_n), float(ct_ratio * g_n)


def deck(*, k_n: float, k_t: float, mu: float, beta: float, ct_ratio: float, mass: float, areal_density: float,
         dt: float, skin: float, boundary: str, warm: int, steps: int, repeats: int, data: str = "cell.data",
         shear_rate: float = 0.0, walls: tuple = (), sample_every: int | None = None) -> str:
    """The input script: read `data`, integrate `warm` steps, then `repeats` timed runs of
    `steps` steps each (their `Loop time` is the timing), with the contacts per grain
    (compute contact/atom, averaged) and the contact pressure (compute pressure NULL virial:
    compressive positive, force per length in 2D) in the thermo output every `sample_every`
    steps (default: at the end of each run).

    boundary  "walls": periodic x, flat walls; walls = ((y, x velocity) bottom, (y, x velocity)
              top) as `fix wall/gran hooke/history` planes; "lees_edwards": a triclinic box
              sheared at shear_rate (`fix deform 1 xy erate ... remap v`).
    mass      the grains' mass (equal grains: m_eff = m/2 between grains, m at a wall)."""
    g_pair = damping(k_n, beta, ct_ratio, mass / 2)
    law = lambda g: f"{_f(k_n)} {_f(k_t)} {_f(g[0])} {_f(g[1])} {_f(mu)} 1"  # noqa: E731
    out = ["# pdcdem's DEM contact law and cell (written by pdcdem/io/lammps.py)", "units si", "dimension 2",
           "atom_style sphere"]
    if boundary == "walls":
        out.append("boundary p f p")
    elif boundary == "lees_edwards":
        out.append("boundary p p p")
    else:
        raise ValueError(f"deck: boundary {boundary!r}: expected 'walls' or 'lees_edwards'")
    # ghosts carry velocities: the dashpots need them (and, sheared, the box velocity added)
    out += ["comm_modify vel yes", f"read_data {data}", f"set type 1 density/disc {_f(areal_density)}",
            f"pair_style gran/hooke/history {law(g_pair)}", "pair_coeff * *",
            f"neighbor {_f(skin)} bin", "neigh_modify delay 0 every 1 check yes",
            "fix integrate all nve/sphere disc", "fix plane all enforce2d"]
    if boundary == "walls":
        g_wall = damping(k_n, beta, ct_ratio, mass)
        (yb, vb), (yt, vt) = walls
        out += [f"fix wall_bottom all wall/gran hooke/history {law(g_wall)} yplane {_f(yb)} NULL shear x {_f(vb)}",
                f"fix wall_top all wall/gran hooke/history {law(g_wall)} yplane NULL {_f(yt)} shear x {_f(vt)}"]
    else:
        out.append(f"fix shear all deform 1 xy erate {_f(shear_rate)} remap v")
    out += ["compute z all contact/atom", "compute zbar all reduce ave c_z", "compute p all pressure NULL virial",
            "thermo_style custom step c_zbar c_p", f"thermo {max(1, sample_every or steps)}",
            f"timestep {_f(dt)}"]
    if boundary == "lees_edwards":
        # fix deform tilts the box at the end of a step, after that step's forces: the forces of
        # step n see the seam's images at the tilt of step n-1, gamma_dot L_y dt behind (0.03 R
        # a step in the bench's dense pack: 1% fewer contacts). Starting the tilt one step ahead
        # puts the images where pdcdem has them at every step's forces (docs/bench.md)
        out += [f"variable lead equal {_f(shear_rate)}*ly*dt", "change_box all xy final ${lead} units box"]
    out.append(f"run {warm}")
    out += [f"run {steps}" for _ in range(repeats)]
    return "\n".join(out) + "\n"


def parse_log(text: str) -> dict:
    """From a LAMMPS log: `loops` (the Loop time [s] of each run), `builds` (neighbour-list
    builds of each run), `thermo` (per run, the rows of step, contacts per grain, pressure)
    and `version`."""
    loops = [float(x) for x in re.findall(r"Loop time of ([0-9.eE+-]+) on", text)]
    builds = [int(x) for x in re.findall(r"Neighbor list builds = (\d+)", text)]
    thermo = []
    for block in re.findall(r"^\s*Step\s+c_zbar\s+c_p\s*\n(.*?)^Loop time", text, flags=re.M | re.S):
        rows = []
        for line in block.splitlines():
            parts = line.split()
            if len(parts) == 3:
                try:
                    rows.append(tuple(float(p) for p in parts))
                except ValueError:
                    continue  # a warning line inside the block
        thermo.append(rows)
    version = re.search(r"LAMMPS \(([^)]*)\)", text)
    return {"loops": loops, "builds": builds, "thermo": thermo, "version": version.group(1) if version else "?"}
