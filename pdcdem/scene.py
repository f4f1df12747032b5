"""Scene files: TOML -> validated, frozen `Scene`.

Every key lives in `SCHEMA` with its unit, default and meaning; `python -m pdcdem scenes --keys`
and `docs/scene-keys.md` are generated from it, so docs and code cannot drift. Unknown keys,
wrong types and impossible values are refused with a message that names the key and the fix.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Callable

# Physical checks the scene can only make after all keys are read (overlaps, dt limit) live
# in `Scene.check_physics`, called by the simulation once grains are placed.


class SceneError(ValueError):
    """Bad scene input. The message names the key and says how to fix it."""


@dataclasses.dataclass(frozen=True)
class Key:
    section: str
    name: str
    type: type | tuple
    default: Any
    unit: str
    doc: str
    check: Callable[[Any], str | None] | None = None  # returns an error text or None
    choices: tuple | None = None

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"


def _positive(v):
    return None if v > 0 else "must be > 0"


def _non_negative(v):
    return None if v >= 0 else "must be >= 0"


def _unit_interval(v):
    return None if 0 < v <= 1 else "must lie in (0, 1]"


def _at_least(n):
    return lambda v: None if v >= n else f"must be >= {n}"


def _poisson(v):
    return None if 0 <= v < 0.5 else "must lie in [0, 0.5)"


def _angle(v):
    return None if 0 <= v < 90 else "must lie in [0, 90) degrees"


def _fraction01(v):
    return None if 0 <= v <= 1 else "must lie in [0, 1]"


def _vector2(v):
    if len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                              for x in v):
        return "must list two finite numbers [x, y]"
    return None


def _radii(v):
    if len(v) != 2:
        return "must list exactly two radii (grain 1, grain 2)"
    if not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in v):
        return "must list two numbers (radii in m)"
    if not all(math.isfinite(r) for r in v):
        return "must list finite radii"
    return None if all(r > 0 for r in v) else "every radius must be > 0"


def _at_most(n, why):
    return lambda v: None if v <= n else f"must be <= {n} ({why})"


def _between(lo, hi, why=""):
    return lambda v: None if lo <= v <= hi else f"must lie in [{lo}, {hi}]{why}"


def _file_name(v):
    """scene.name names the output files (OUT/NAME.h5): it must stay a name inside -o."""
    if not v.strip() or v in (".", "..") or any(c in v for c in "/\\\0"):
        return "must be a file name: not empty, no '/', '\\' or NUL, not '.' or '..' (it names OUT/NAME.h5)"
    return None


# the largest step count a run may have: step counts and step*dt stay exact in float64 below it
MAX_STEPS = 2 ** 53


FLOAT = (float, int)
OPT_FLOAT = (float, int, type(None))
OPT_INT = (int, type(None))

SCHEMA: tuple[Key, ...] = (
    # --- what the scene is
    Key("scene", "name", str, "unnamed", "-", "Scene name, stored in every output file; names them (OUT/NAME.h5).",
        _file_name),
    Key("scene", "description", str, "", "-", "One line saying what the scene shows."),
    Key("scene", "method", str, "dcdem", "-", "Contact model: standard DEM or distributed-contact DEM.",
        choices=("dem", "dcdem")),
    Key("scene", "seed", int, 1, "-", "Seed of the random initial packing (0 to 2^32 - 1).",
        _between(0, 2 ** 32 - 1, " (a 32-bit seed)")),
    # --- grains
    Key("grains", "density", FLOAT, 1000.0, "kg/m^3", "Grain material density rho.", _positive),
    Key("grains", "mass_model", str, "disk", "-",
        "disk: m = rho*pi*R^2*thickness, J = m R^2/2; sphere: m = 4/3 pi R^3 rho, J = 2/5 m R^2.",
        choices=("disk", "sphere")),
    Key("grains", "thickness", FLOAT, 1.0, "m", "Out-of-plane thickness of a disk (mass_model = disk).",
        _positive),
    Key("grains", "radius", FLOAT, 0.02, "m", "Grain radius R of a random packing (distribution = monodisperse).",
        _positive),
    Key("grains", "distribution", str, "monodisperse", "-",
        "Grain radii: monodisperse (grains.radius), uniform in [radius_min, radius_max], bidisperse "
        "(bidisperse_radii, a number fraction of the first), lognormal (median, sigma) truncated to "
        "[radius_min, radius_max]; drawn from scene.seed.",
        choices=("monodisperse", "uniform", "bidisperse", "lognormal")),
    Key("grains", "radius_min", OPT_FLOAT, None, "m", "uniform, lognormal: smallest radius R_min.", _positive),
    Key("grains", "radius_max", OPT_FLOAT, None, "m", "uniform, lognormal: largest radius R_max.", _positive),
    Key("grains", "bidisperse_radii", (list, type(None)), None, "m", "bidisperse: the two radii [R_1, R_2].",
        _radii),
    Key("grains", "number_fraction", FLOAT, 0.5, "-",
        "bidisperse: number fraction of grains of radius R_1 (rounded to a whole count).", _fraction01),
    Key("grains", "median", OPT_FLOAT, None, "m", "lognormal: median radius exp(mean of ln R).", _positive),
    Key("grains", "sigma", OPT_FLOAT, None, "-", "lognormal: standard deviation of ln R (before truncation).",
        _positive),
    Key("grains", "count", int, 357, "-", "Number of grains of a random packing.", _at_least(1)),
    # --- initial state
    Key("initial", "kind", str, "random_pack", "-",
        "impact_pair: two grains on a collision course; random_pack: seeded non-overlapping packing; "
        "compressed_pack: a random packing whose radii grow to initial.target_fraction or "
        "initial.target_pressure; file: a frame of a snapshot file or a checkpoint (initial.file).",
        choices=("impact_pair", "random_pack", "compressed_pack", "file")),
    Key("initial", "radii", list, [0.05, 0.05], "m", "impact_pair: radii of grain 1 and grain 2.", _radii),
    Key("initial", "impact_angle", FLOAT, 10.0, "deg",
        "impact_pair: angle theta between the relative velocity and the line of centres.", _angle),
    Key("initial", "normal_speed", FLOAT, 0.6, "m/s",
        "impact_pair: normal approach speed v_n of grain 1 towards grain 2 (grain 2 starts at rest).",
        _positive),
    Key("initial", "gap", FLOAT, 6e-4, "m",
        "impact_pair: initial surface gap along the line of centres (< 0 overlaps and is refused).", _non_negative),
    Key("initial", "velocity", str, "linear_shear", "-",
        "random_pack: start at rest or with the linear profile between the two wall speeds.",
        choices=("rest", "linear_shear")),
    Key("initial", "fluctuation", FLOAT, 0.0, "m/s",
        "random_pack: standard deviation of a seeded random velocity added to each component.",
        _non_negative),
    Key("initial", "target_fraction", OPT_FLOAT, None, "-",
        "compressed_pack: solid fraction to compress to (give this or target_pressure).", _positive),
    Key("initial", "target_pressure", OPT_FLOAT, None, "N/m",
        "compressed_pack: static pressure (force per length in 2D, from the contact virial or the walls) "
        "to compress to.", _positive),
    Key("initial", "compress_frictionless", bool, True, "-",
        "compressed_pack: compress with mu = 0 (the usual protocol for dense random states)."),
    Key("initial", "relax_kinetic", OPT_FLOAT, None, "J",
        "compressed_pack: relax until the kinetic energy per grain is below this "
        "(default 1e-9 k_n <R>^2: grain speeds ~1e-4 omega_0 R)."),
    Key("initial", "file", str, "", "-", "file: a snapshot file (.h5) or a checkpoint (.checkpoint.h5) to start from."),
    Key("initial", "frame", int, -1, "-", "file: snapshot frame index (-1: the last; ignored for a checkpoint)."),
    Key("initial", "reset_velocities", bool, False, "-",
        "file: start at rest (velocities and spins zero); tangential springs always start empty."),
    # --- contact law (docs/model.md 2)
    Key("contact", "k_n", FLOAT, 5e5, "N/m", "Normal spring stiffness.", _positive),
    Key("contact", "e_n", FLOAT, 0.8, "-", "Normal coefficient of restitution; sets C_n from the pair's reduced mass.",
        _unit_interval),
    Key("contact", "mu", FLOAT, 0.5, "-", "Coulomb friction coefficient.", _non_negative),
    Key("contact", "poisson", FLOAT, 0.3, "-", "Poisson ratio nu, used for the default k_t.", _poisson),
    Key("contact", "k_t", OPT_FLOAT, None, "N/m", "Tangential spring stiffness (default k_n*2(1-nu)/(2-nu)).",
        _non_negative),
    Key("contact", "damping_t_ratio", OPT_FLOAT, None, "-",
        "C_t / C_n (default sqrt(k_t/k_n)).", _non_negative),
    Key("contact", "clip_tensile", bool, False, "-",
        "Clip the normal force at 0 so the dashpot never pulls (raises e_n above the set value)."),
    Key("contact", "slip_reset", str, "spring", "-",
        "What a sliding contact's spring is reset to: spring, k_t |xi| = mu |F_n| (the spring alone holds the "
        "Coulomb limit); or force, spring plus tangential dashpot = mu |F_n| (LAMMPS's gran/hooke/history).",
        choices=("spring", "force")),
    Key("contact", "history_slots", OPT_INT, None, "-",
        "Tangential springs kept per grain: one per touching partner (DEM) or per touching surface point and "
        "partner (DCDEM); default 16 for DEM (equal grains: the most partners they can touch within "
        "guards.max_overlap_fraction, 6 up to 0.26, plus one per wall), dcdem.points within 96-300 for DCDEM; "
        "at most 100000.",
        lambda v: _at_least(1)(v) or _at_most(100_000, "a grain's points times its partners stay far below")(v)),
    # --- distributed contacts (docs/model.md 4)
    Key("dcdem", "points", int, 90, "-", "Number of surface points Np per grain (at most 100000).",
        lambda v: _at_least(3)(v) or _at_most(100_000, "the paper uses 30 to 900")(v)),
    Key("dcdem", "weight_exponent", FLOAT, 4.0, "-",
        "Exponent q of the weight alpha = (|n_A.n_B| dx)^q (paper eq. 4: q = 4).", _positive),
    Key("dcdem", "candidate_radius", str, "ds_plus_overlap", "-",
        "Radius of the partner-point search: ds_plus_overlap, ds + the pair's overlap (keeps the contact centre "
        "at any overlap, docs/model.md 4), or ds (the paper's rule, which loses it once the overlap passes ds).",
        choices=("ds", "ds_plus_overlap")),
    Key("dcdem", "overlap_measure", str, "symmetric", "-",
        "Point overlap: paper (r_A-r_B).n_A, partner (r_B-r_A).n_B, or symmetric (their mean).",
        choices=("paper", "partner", "symmetric")),
    # --- time integration (docs/model.md 7-8)
    Key("time", "integrator", str, "velocity_verlet", "-", "Time integrator.",
        choices=("velocity_verlet", "semi_implicit_euler")),
    Key("time", "steps_per_collision", FLOAT, 15.0, "-",
        "Time steps per contact duration t_c of the stiffest grain pair; sets dt unless dt is given.",
        _at_least(1)),
    Key("time", "dt", OPT_FLOAT, None, "s", "Explicit time step (overrides steps_per_collision).", _positive),
    Key("time", "t_end", FLOAT, 1.0, "s", "Simulated end time.", _positive),
    # --- domain and boundaries (docs/model.md 6)
    Key("domain", "length_x", FLOAT, 1.0, "m", "Periodic length of the cell in x (random_pack).", _positive),
    Key("domain", "length_y", FLOAT, 1.0, "m", "Height of the cell in y (random_pack).", _positive),
    Key("domain", "y_boundary", str, "walls", "-",
        "none (open, impacts), walls (flat moving walls at y=0 and y=length_y) or lees_edwards.",
        choices=("none", "walls", "lees_edwards")),
    Key("domain", "wall_velocity_bottom", FLOAT, -0.5, "m/s", "x velocity of the bottom wall."),
    Key("domain", "wall_velocity_top", FLOAT, 0.5, "m/s", "x velocity of the top wall."),
    Key("domain", "shear_rate", FLOAT, 1.0, "1/s", "lees_edwards: imposed shear rate gamma_dot."),
    Key("domain", "top_wall", str, "fixed", "-",
        "walls: the top wall at a fixed height (length_y) or pressure-controlled (moves in y under the grains' "
        "force and the load wall_pressure; operations/walls.py).", choices=("fixed", "pressure")),
    Key("domain", "wall_pressure", OPT_FLOAT, None, "N/m",
        "top_wall = pressure: normal stress on the top wall (force per unit length of wall).", _positive),
    Key("domain", "wall_mass", OPT_FLOAT, None, "kg/m",
        "top_wall = pressure: mass of the top wall per unit length (default: one layer of grains, "
        "mean grain mass / mean diameter).", _positive),
    Key("domain", "wall_damping", FLOAT, 1.0, "-",
        "top_wall = pressure: damping of the wall's y motion as a fraction of critical for the wall on the bed "
        "(stiffness k_n length_x / length_y); 1 neither rings nor lags.", _non_negative),
    Key("domain", "wall_roughness_radius", OPT_FLOAT, None, "m",
        "walls: radius of the grains glued to each wall (rough walls, centred on the wall line); none: flat walls.",
        _positive),
    Key("domain", "wall_roughness_spacing", OPT_FLOAT, None, "m",
        "walls: centre spacing of the wall grains (rounded to fit length_x); must lie in (2 r_w, "
        "2 sqrt(r_w (r_w + 2 R_min))]; default 0.9 of the upper bound (deep pockets: no slip).", _positive),
    Key("domain", "barostat_pressure", OPT_FLOAT, None, "N/m",
        "lees_edwards: the cell height follows this normal stress P_yy (contact + kinetic, force per unit length "
        "in 2D; operations/barostat.py); none: a fixed height (length_y).", _positive),
    Key("domain", "barostat_mass", OPT_FLOAT, None, "kg/m",
        "barostat_pressure: inertia of the cell height per unit length (default: one layer of grains, mean grain "
        "mass / mean diameter).", _positive),
    Key("domain", "barostat_damping", FLOAT, 1.0, "-",
        "barostat_pressure: damping of the height's motion about its slow mean, as a fraction of critical for the "
        "height on the pack (stiffness ~ k_n length_x / length_y); 1 neither rings nor lags.", _non_negative),
    Key("domain", "gravity", list, [0.0, 0.0], "m/s^2", "Body acceleration [g_x, g_y] on every grain.", _vector2),
    # --- outputs (docs/output.md)
    Key("output", "snapshot_every", OPT_FLOAT, None, "s", "Simulated time between snapshots (none: first and last only).",
        _positive),
    Key("output", "profiles", bool, False, "-", "Write binned y-profiles (velocity, temperature, solid fraction, spin)."),
    Key("output", "profile_bins", int, 25, "-", "Number of y bins of the profiles (at most 100000).",
        lambda v: _at_least(1)(v) or _at_most(100_000, "bins far thinner than a grain hold no grain")(v)),
    Key("output", "profile_every", FLOAT, 0.01, "s", "Simulated time between profile samples.", _positive),
    Key("output", "profile_window", FLOAT, 1.0, "s", "Averaging window of a written profile.", _positive),
    Key("output", "stress", bool, False, "-",
        "Write the binned stress tensor (kinetic + contact), P, shear stress, mu_eff, shear rate, inertial number, "
        "coordination, sliding fraction and fabric per y bin and for the cell, on the profiles' bins, samples and "
        "windows (output.profile_*), and the walls' stresses at every sample (docs/output.md)."),
    Key("output", "contacts", bool, False, "-",
        "Write every contact (ids, point, F_n, F_t, force; DCDEM per surface point) with each snapshot."),
    Key("output", "impact", bool, False, "-",
        "Record impact diagnostics (pair force traces, surface forces, overlap, restitution)."),
    Key("output", "surface_force_time", FLOAT, 4e-3, "s", "impact: time at which the force along the contact surface is saved.",
        _non_negative),
    Key("output", "progress", bool, True, "-", "Rank-0 progress bar on long runs."),
    # --- neighbour lists
    Key("neighbours", "skin", OPT_FLOAT, None, "m",
        "Verlet skin: neighbour lists and halos reach this far beyond the interaction range and are kept "
        "(no folding, migration or new halo) until a grain has moved half of it; default 0.3 x the smallest "
        "radius; 0 rebuilds every step.", _non_negative),
    # --- guards
    Key("guards", "max_overlap_fraction", FLOAT, 0.2, "-",
        "Stop when a grain overlap exceeds this fraction of the smaller radius (small-deformation limit).",
        _positive),
    # --- parallel
    Key("parallel", "balance_every", int, 0, "-",
        "Steps between moves of the strip edges to balance work (0: never).", _non_negative),
)

KEYS = {k.path: k for k in SCHEMA}
SECTIONS = tuple(dict.fromkeys(k.section for k in SCHEMA))


def _is_type(value, typ) -> bool:
    types = typ if isinstance(typ, tuple) else (typ,)
    if isinstance(value, bool) and bool not in types:
        return False  # TOML true is not a number
    return isinstance(value, types)


def _type_name(typ) -> str:
    types = typ if isinstance(typ, tuple) else (typ,)
    names = {float: "number", int: "integer", str: "string", bool: "true/false", list: "list",
             type(None): "absent"}
    return " or ".join(dict.fromkeys(names[t] for t in types if t is not type(None) or len(types) == 1))


class Scene:
    """A validated, immutable scene. Read values as `scene["contact.k_n"]` or `scene.contact.k_n`."""

    def __init__(self, values: dict[str, Any], source: str, notes: tuple[str, ...] = (), stated=frozenset()):
        object.__setattr__(self, "_values", dict(values))
        object.__setattr__(self, "source", source)
        object.__setattr__(self, "notes", tuple(notes))  # warnings for the user (keys set but unused)
        object.__setattr__(self, "_stated", frozenset(stated))

    def is_stated(self, path: str) -> bool:
        """Whether the scene file, an override or with_values gave the key (not its default)."""
        return path in self._stated

    def __getitem__(self, path: str):
        return self._values[path]

    def __getattr__(self, section: str):
        if section.startswith("_") or section not in SECTIONS:
            raise AttributeError(section)
        return _Section({k.name: self._values[k.path] for k in SCHEMA if k.section == section})

    def __setattr__(self, *_):
        raise dataclasses.FrozenInstanceError("Scene is frozen; use Scene.with_values")

    def as_dict(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for k in SCHEMA:
            v = self._values[k.path]
            if v is not None:
                out.setdefault(k.section, {})[k.name] = v
        return out

    def to_toml(self) -> str:
        lines = []
        for section, table in self.as_dict().items():
            lines.append(f"[{section}]")
            for name, v in table.items():
                lines.append(f"{name} = {_toml_value(v)}")
            lines.append("")
        return "\n".join(lines)

    def with_values(self, **changes) -> "Scene":
        """A copy with `section__name=value` changes, validated again."""
        table = self.as_dict()
        for key, v in changes.items():
            section, name = key.split("__", 1)
            table.setdefault(section, {})[name] = v
        out = from_dict(table, self.source)
        object.__setattr__(out, "_stated", self._stated | {k.replace("__", ".", 1) for k in changes})
        return out

    # derived quantities used across the code
    @property
    def is_dcdem(self) -> bool:
        return self["scene.method"] == "dcdem"

    def __repr__(self):
        return f"Scene({self['scene.name']!r} from {self.source})"


class _Section(dict):
    __getattr__ = dict.__getitem__


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


# keys of earlier versions, with what replaced them
RETIRED = {
    "dcdem.history_slots": "is now contact.history_slots (one key for DEM and DCDEM)",
    "dcdem.symmetrise": "was removed: no code read it (each grain computes its own DCDEM pair force; "
                        "docs/model.md, \"Aggregation\")",
}


def from_dict(table: dict[str, Any], source: str = "<dict>") -> Scene:
    values = {k.path: k.default for k in SCHEMA}
    stated = set()
    errors = []
    for section, sub in table.items():
        if section not in SECTIONS:
            errors.append(f"unknown section [{section}]; known sections: {', '.join(SECTIONS)}")
            continue
        if not isinstance(sub, dict):
            errors.append(f"[{section}] must be a table of keys")
            continue
        for name, v in sub.items():
            path = f"{section}.{name}"
            key = KEYS.get(path)
            if path in RETIRED:
                errors.append(f"'{path}' {RETIRED[path]}")
                continue
            if key is None:
                near = [k.name for k in SCHEMA if k.section == section]
                errors.append(f"unknown key '{path}'; keys of [{section}]: {', '.join(near)}")
                continue
            err = _check(key, v)
            stated.add(path)
            if err:
                errors.append(err)
            elif key.type is list:
                values[path] = [float(x) for x in v]
            else:
                values[path] = float(v) if key.type in (FLOAT, OPT_FLOAT) and v is not None else v
    if not errors:
        errors = _cross_checks(values)
    if errors:
        raise SceneError(f"{source}: " + "; ".join(errors))
    return Scene(values, source, stated=stated)


# densest packing of equal disks (hexagonal, pi/sqrt(12) = 0.9069); dense random 2D packs of
# a size distribution jam near 0.84, and a solid fraction above 0.9 is reached only by
# overlaps beyond the small-deformation limit
MAX_TARGET_FRACTION = 0.9


def _cross_checks(v: dict) -> list[str]:
    """Checks between keys (each key's own range is checked by its Key row)."""
    errors = []
    dist = v["grains.distribution"]
    need = {"uniform": ("radius_min", "radius_max"), "lognormal": ("radius_min", "radius_max", "median", "sigma"),
            "bidisperse": ("bidisperse_radii",)}.get(dist, ())
    missing = [f"grains.{k}" for k in need if v[f"grains.{k}"] is None]
    if missing:
        errors.append(f"grains.distribution = {dist!r} needs {', '.join(missing)}")
    elif dist in ("uniform", "lognormal") and v["grains.radius_min"] >= v["grains.radius_max"]:
        errors.append(f"grains.radius_min = {v['grains.radius_min']!r} must be below grains.radius_max = "
                      f"{v['grains.radius_max']!r}")
    elif dist == "lognormal":
        lo, hi, med, sig = (v[f"grains.{k}"] for k in ("radius_min", "radius_max", "median", "sigma"))
        cdf = [0.5 * math.erfc(-math.log(r / med) / (sig * math.sqrt(2.0))) for r in (lo, hi)]
        if cdf[1] - cdf[0] < 1e-3:
            errors.append(f"grains.median = {med!r} and grains.sigma = {sig!r} put {cdf[1] - cdf[0]:.1e} of the "
                          f"lognormal in [grains.radius_min, grains.radius_max] = [{lo!r}, {hi!r}]; move the "
                          "median inside the bounds or widen them")
    kind = v["initial.kind"]
    if kind == "compressed_pack":
        targets = [k for k in ("target_fraction", "target_pressure") if v[f"initial.{k}"] is not None]
        if len(targets) != 1:
            errors.append("initial.kind = 'compressed_pack' needs exactly one of initial.target_fraction and "
                          f"initial.target_pressure (given: {', '.join(targets) or 'neither'})")
        frac = v["initial.target_fraction"]
        if frac is not None and frac > MAX_TARGET_FRACTION:
            errors.append(f"initial.target_fraction = {frac!r} is above what disks can reach without large overlaps "
                          f"({MAX_TARGET_FRACTION}: the hexagonal packing is 0.907, dense random packs jam near "
                          "0.84); lower it, or give initial.target_pressure")
        if v["domain.y_boundary"] == "none":
            errors.append("initial.kind = 'compressed_pack' needs domain.y_boundary = 'walls' or 'lees_edwards'")
    if kind == "file" and not v["initial.file"]:
        errors.append("initial.kind = 'file' needs initial.file (a snapshot .h5 or a .checkpoint.h5)")
    if v["domain.y_boundary"] == "lees_edwards" and v["domain.gravity"][1] != 0:
        errors.append(f"domain.gravity = {v['domain.gravity']!r} pulls in y, but Lees-Edwards boundaries have no "
                      "floor (the grains would fall for ever); set g_y = 0 or use domain.y_boundary = 'walls'")
    return errors


def _check(key: Key, v) -> str | None:
    if not _is_type(v, key.type):
        return f"'{key.path}' = {v!r} has the wrong type: expected {_type_name(key.type)} ({key.unit})"
    if isinstance(v, float) and not math.isfinite(v):
        return f"'{key.path}' = {v!r} must be finite"
    if key.choices and v not in key.choices:
        return f"'{key.path}' = {v!r} is not one of {', '.join(map(repr, key.choices))}"
    if key.check and v is not None:
        msg = key.check(v)
        if msg:
            return f"'{key.path}' = {v!r} {msg} (unit {key.unit})"
    return None


def parse_override(text: str) -> tuple[str, Any]:
    """`--set contact.k_n=1e6` -> ('contact.k_n', 1e6), typed by TOML rules."""
    if "=" not in text:
        raise SceneError(f"--set {text!r}: expected section.key=value, e.g. --set contact.k_n=1e6")
    path, raw = (s.strip() for s in text.split("=", 1))
    if path not in KEYS:
        if path in RETIRED:
            raise SceneError(f"--set '{path}' {RETIRED[path]}")
        raise SceneError(f"--set {path!r}: unknown key; `python -m pdcdem scenes --keys` lists them")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word is a string: --set scene.method=dem
    return path, value


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("pdcdem.scenes").iterdir() if p.name.endswith(".toml"))


# key -> (does it apply to this scene?, when it does): a key set where it does not apply is
# ignored, and the user is told (Scene.notes)
PACKS = ("random_pack", "compressed_pack")  # the initial states drawn from the seed
APPLIES = {
    **{f"initial.{k}": (lambda v: v["initial.kind"] == "impact_pair", "initial.kind = 'impact_pair'")
       for k in ("radii", "impact_angle", "normal_speed", "gap")},
    **{k: (lambda v: v["initial.kind"] in PACKS, "initial.kind = 'random_pack' or 'compressed_pack'")
       for k in ("grains.count", "initial.velocity", "initial.fluctuation", "scene.seed")},
    "grains.radius": (lambda v: v["initial.kind"] in PACKS and v["grains.distribution"] == "monodisperse",
                      "initial.kind = 'random_pack' or 'compressed_pack' and grains.distribution = 'monodisperse'"),
    **{f"domain.{k}": (lambda v: v["domain.y_boundary"] != "none", "domain.y_boundary = 'walls' or 'lees_edwards'")
       for k in ("length_x", "length_y")},
    **{f"domain.wall_velocity_{k}": (lambda v: v["domain.y_boundary"] == "walls", "domain.y_boundary = 'walls'")
       for k in ("bottom", "top")},
    "domain.shear_rate": (lambda v: v["domain.y_boundary"] == "lees_edwards", "domain.y_boundary = 'lees_edwards'"),
    "grains.thickness": (lambda v: v["grains.mass_model"] == "disk", "grains.mass_model = 'disk'"),
    **{f"dcdem.{k}": (lambda v: v["scene.method"] == "dcdem", "scene.method = 'dcdem'")
       for k in ("points", "weight_exponent", "candidate_radius", "overlap_measure")},
    "time.steps_per_collision": (lambda v: v["time.dt"] is None, "time.dt is not given"),
    "contact.poisson": (lambda v: v["contact.k_t"] is None, "contact.k_t is not given (it sets the default k_t)"),
    **{f"output.profile_{k}": (lambda v: v["output.profiles"], "output.profiles = true")
       for k in ("bins", "every", "window")},
    "output.surface_force_time": (lambda v: v["output.impact"], "output.impact = true"),
}


def unused_keys(table: dict, scene: Scene) -> list[str]:
    """Warnings for the keys `table` sets that `scene` does not use."""
    notes = []
    for section, sub in table.items():
        for name in sub if isinstance(sub, dict) else ():
            path = f"{section}.{name}"
            rule = APPLIES.get(path)
            if rule is not None and not rule[0](scene._values):
                notes.append(f"{scene.source}: '{path}' is set but not used by this scene (it applies only with "
                             f"{rule[1]}); remove it, or set the key it depends on")
    return notes


def _read_scene_file(path: Path, name_or_path: str) -> str:
    if not path.exists():
        raise SceneError(f"scene file {name_or_path!r} does not exist")
    if not path.is_file():
        raise SceneError(f"scene file {name_or_path!r} is a {'folder' if path.is_dir() else 'special file'}, "
                         "not a .toml file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(f"scene file {name_or_path!r} cannot be read ({e.strerror or e})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(f"scene file {name_or_path!r} is not a text (UTF-8) file (byte {e.start}); a scene is a "
                         "TOML file: `python -m pdcdem scenes --keys` lists its keys") from None


def load(name_or_path: str, overrides: list[str] = ()) -> Scene:
    """Load a built-in scene by name or a TOML file by path, then apply `--set` overrides.
    The scene's `notes` warn of keys it sets but does not use, and of a file that sets none."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        text, source = _read_scene_file(path, name_or_path), str(path)
    elif name_or_path in builtin_names():
        text = resources.files("pdcdem.scenes").joinpath(name_or_path + ".toml").read_text()
        source = f"built-in scene {name_or_path}"
    else:
        raise SceneError(f"no scene {name_or_path!r}: give a .toml path or one of {', '.join(builtin_names())}")
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{source}: not valid TOML: {e}") from None
    notes = []
    if not table:
        notes.append(f"{source} sets no keys: every key takes its default (`python -m pdcdem scenes --keys` lists "
                     "them)")
    else:  # the file's keys, against the file's own settings (a --set scene.method=dem is no mistake in it)
        try:
            notes += unused_keys(table, from_dict(table, source))
        except SceneError:
            pass  # refused below, with the overrides applied
    changed: dict = {}
    for item in overrides:
        key, value = parse_override(item)
        section, name = key.split(".")
        if not isinstance(table.get(section, {}), dict):
            raise SceneError(f"{source}: [{section}] must be a table of keys")
        table.setdefault(section, {})[name] = value
        changed.setdefault(section, {})[name] = value
    scene = from_dict(table, source)
    return Scene(scene._values, source, notes + [n.replace(f"{source}: ", "--set ", 1) for n in
                                                 unused_keys(changed, scene)], stated=scene._stated)


def step_count(scene: Scene, dt: float) -> int:
    """Steps to time.t_end with time step dt; SceneError if too many to count exactly."""
    steps = scene["time.t_end"] / dt
    if not steps < MAX_STEPS:
        raise SceneError(f"{scene.source}: time.t_end = {scene['time.t_end']:g} s is {steps:.3g} steps of "
                         f"dt = {dt:.4g} s, more than the {MAX_STEPS:.3g} a run can count exactly; lower time.t_end")
    return int(math.ceil(steps - 1e-9))


def memory_estimate(scene: Scene) -> dict[str, float]:
    """Bytes of the largest arrays a run of this scene makes, by the key that sizes them
    (all ranks together): surface points, tangential-spring slots, profile bins."""
    n = 2 if scene["initial.kind"] == "impact_pair" else scene["grains.count"]
    points = scene["dcdem.points"] if scene.is_dcdem else 0
    out = {
        # owned, assembled and halo copies of (x, y) per point; per-point force buffers with impact
        "dcdem.points": n * points * 8.0 * (6 + (3 if scene["output.impact"] else 0)),
        # current, spare and new lists of (partner, point, xi, weight) per slot
        "contact.history_slots": n * 28.0 * 3 * (scene["contact.history_slots"]
                                                 or (max(96, min(points, 300)) if scene.is_dcdem else 16)),
        "output.profile_bins": 0.0,
    }
    if scene["output.profiles"]:
        bins = scene["output.profile_bins"]
        span = min(bins, 2.0 * scene["grains.radius"] * bins / scene["domain.length_y"] + 2)
        out["output.profile_bins"] = bins * 8.0 * 40 + n * span * 8.0 * 6  # sums; grain-bin overlaps
    return out


def check_memory(scene: Scene, ranks: int = 1, memory: float | None = None):
    """Refuse, before anything is allocated, a scene whose arrays need more memory than
    `ranks` machines like this one have (`memory`: bytes of one; default this machine's)."""
    import os
    if memory is None:
        try:
            memory = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            return
    need = memory_estimate(scene)
    key = max(need, key=need.get)
    if sum(need.values()) > memory * max(1, ranks):
        raise SceneError(f"{scene.source}: {key} = {scene[key]} needs about {need[key] / 1e9:.3g} GB of memory "
                         f"({sum(need.values()) / 1e9:.3g} GB in all), more than the {memory / 1e9:.3g} GB of this "
                         f"machine{f' times {ranks} ranks' if ranks > 1 else ''}; lower {key}")


def keys_markdown() -> str:
    """The scene-key reference, generated from SCHEMA (docs/scene-keys.md)."""
    out = ["# Scene keys", "",
           "Generated by `python -m pdcdem scenes --keys --markdown` from `pdcdem/scene.py`; do not edit.", ""]
    for section in SECTIONS:
        out += [f"## [{section}]", "", "| key | unit | default | meaning |", "| --- | --- | --- | --- |"]
        for k in SCHEMA:
            if k.section == section:
                default = "derived" if k.default is None else _toml_value(k.default)
                doc = k.doc + (f" One of: {', '.join(k.choices)}." if k.choices else "")
                out.append(f"| `{k.name}` | {k.unit} | `{default}` | {doc} |")
        out.append("")
    return "\n".join(out)
