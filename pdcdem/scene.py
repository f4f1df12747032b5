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


def _radii(v):
    if len(v) != 2:
        return "must list exactly two radii (grain 1, grain 2)"
    return None if all(r > 0 for r in v) else "every radius must be > 0"


FLOAT = (float, int)
OPT_FLOAT = (float, int, type(None))
OPT_INT = (int, type(None))

SCHEMA: tuple[Key, ...] = (
    # --- what the scene is
    Key("scene", "name", str, "unnamed", "-", "Scene name, stored in every output file."),
    Key("scene", "description", str, "", "-", "One line saying what the scene shows."),
    Key("scene", "method", str, "dcdem", "-", "Contact model: standard DEM or distributed-contact DEM.",
        choices=("dem", "dcdem")),
    Key("scene", "seed", int, 1, "-", "Seed of the random initial packing."),
    # --- grains
    Key("grains", "density", FLOAT, 1000.0, "kg/m^3", "Grain material density rho.", _positive),
    Key("grains", "mass_model", str, "disk", "-",
        "disk: m = rho*pi*R^2*thickness, J = m R^2/2; sphere: m = 4/3 pi R^3 rho, J = 2/5 m R^2.",
        choices=("disk", "sphere")),
    Key("grains", "thickness", FLOAT, 1.0, "m", "Out-of-plane thickness of a disk (mass_model = disk).",
        _positive),
    Key("grains", "radius", FLOAT, 0.02, "m", "Grain radius R of a random packing.", _positive),
    Key("grains", "count", int, 357, "-", "Number of grains of a random packing.", _at_least(1)),
    # --- initial state
    Key("initial", "kind", str, "random_pack", "-",
        "impact_pair: two grains on a collision course; random_pack: seeded non-overlapping packing.",
        choices=("impact_pair", "random_pack")),
    Key("initial", "radii", list, [0.05, 0.05], "m", "impact_pair: radii of grain 1 and grain 2.", _radii),
    Key("initial", "impact_angle", FLOAT, 10.0, "deg",
        "impact_pair: angle theta between the relative velocity and the line of centres.", _angle),
    Key("initial", "normal_speed", FLOAT, 0.6, "m/s",
        "impact_pair: normal approach speed v_n of grain 1 towards grain 2 (grain 2 starts at rest).",
        _positive),
    Key("initial", "gap", FLOAT, 6e-4, "m",
        "impact_pair: initial surface gap along the line of centres (< 0 overlaps and is refused)."),
    Key("initial", "velocity", str, "linear_shear", "-",
        "random_pack: start at rest or with the linear profile between the two wall speeds.",
        choices=("rest", "linear_shear")),
    Key("initial", "fluctuation", FLOAT, 0.0, "m/s",
        "random_pack: standard deviation of a seeded random velocity added to each component.",
        _non_negative),
    # --- contact law (SPEC section 2)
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
    Key("contact", "history_slots", OPT_INT, None, "-",
        "Tangential springs kept per grain: one per touching partner (DEM) or per touching surface point and "
        "partner (DCDEM); default 16 for DEM, 96 for DCDEM.", _at_least(1)),
    # --- distributed contacts (SPEC section 3)
    Key("dcdem", "points", int, 90, "-", "Number of surface points Np per grain.", _at_least(3)),
    Key("dcdem", "weight_exponent", FLOAT, 4.0, "-",
        "Exponent q of the weight alpha = (|n_A.n_B| dx)^q (paper eq. 4: q = 4).", _positive),
    Key("dcdem", "candidate_radius", str, "ds", "-",
        "Radius of the partner-point search: ds (paper) or ds + local grain overlap.",
        choices=("ds", "ds_plus_overlap")),
    Key("dcdem", "overlap_measure", str, "symmetric", "-",
        "Point overlap: paper (r_A-r_B).n_A, partner (r_B-r_A).n_B, or symmetric (their mean).",
        choices=("paper", "partner", "symmetric")),
    # --- time integration (SPEC section 4)
    Key("time", "integrator", str, "velocity_verlet", "-", "Time integrator.",
        choices=("velocity_verlet", "semi_implicit_euler")),
    Key("time", "steps_per_collision", FLOAT, 15.0, "-",
        "Time steps per contact duration t_c of the stiffest grain pair; sets dt unless dt is given.",
        _at_least(1)),
    Key("time", "dt", OPT_FLOAT, None, "s", "Explicit time step (overrides steps_per_collision).", _positive),
    Key("time", "t_end", FLOAT, 1.0, "s", "Simulated end time.", _positive),
    # --- domain and boundaries (SPEC section 5)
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
    # --- outputs (SPEC section 7)
    Key("output", "snapshot_every", OPT_FLOAT, None, "s", "Simulated time between snapshots (none: first and last only).",
        _positive),
    Key("output", "profiles", bool, False, "-", "Write binned y-profiles (velocity, temperature, solid fraction, spin)."),
    Key("output", "profile_bins", int, 25, "-", "Number of y bins of the profiles.", _at_least(1)),
    Key("output", "profile_every", FLOAT, 0.01, "s", "Simulated time between profile samples.", _positive),
    Key("output", "profile_window", FLOAT, 1.0, "s", "Averaging window of a written profile.", _positive),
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

    def __init__(self, values: dict[str, Any], source: str):
        object.__setattr__(self, "_values", dict(values))
        object.__setattr__(self, "source", source)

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
        return from_dict(table, self.source)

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
            if err:
                errors.append(err)
            else:
                values[path] = float(v) if key.type in (FLOAT, OPT_FLOAT) and v is not None else v
    if errors:
        raise SceneError(f"{source}: " + "; ".join(errors))
    return Scene(values, source)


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


def load(name_or_path: str, overrides: list[str] = ()) -> Scene:
    """Load a built-in scene by name or a TOML file by path, then apply `--set` overrides."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise SceneError(f"scene file {name_or_path!r} does not exist")
        text, source = path.read_text(), str(path)
    elif name_or_path in builtin_names():
        text = resources.files("pdcdem.scenes").joinpath(name_or_path + ".toml").read_text()
        source = f"built-in scene {name_or_path}"
    else:
        raise SceneError(f"no scene {name_or_path!r}: give a .toml path or one of {', '.join(builtin_names())}")
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{source}: not valid TOML: {e}") from None
    for item in overrides:
        key, value = parse_override(item)
        section, name = key.split(".")
        table.setdefault(section, {})[name] = value
    return from_dict(table, source)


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
