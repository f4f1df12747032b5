"""Scene files are validated into a frozen Scene; bad input is refused naming key and fix."""
import re
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from pdcdem import scene as scn
from pdcdem.initial import check_no_overlap
from pdcdem.scene import SceneError
from pdcdem.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", scn.builtin_names())
def test_builtin_scenes_load(name):
    s = scn.load(name)
    assert s["scene.name"] == name
    assert s["scene.description"]


def test_paper_scenes_are_present():
    assert {"oblique_impact", "normal_impact", "soft_oblique_impact", "shear_cell",
            "lees_edwards_shear"} <= set(scn.builtin_names())


def test_scene_is_frozen_and_round_trips_through_toml(tmp_path):
    s = scn.load("shear_cell")
    with pytest.raises(Exception):
        s.x = 1
    f = tmp_path / "s.toml"
    f.write_text(s.to_toml())
    assert scn.load(str(f)).as_dict() == s.as_dict()


@pytest.mark.parametrize("override, words", [
    ("contact.k_nn=1", ["unknown key", "contact.k_nn", "k_n"]),
    ("contact.k_n='stiff'", ["contact.k_n", "wrong type", "number"]),
    ("contact.k_n=-5", ["contact.k_n", "> 0", "N/m"]),
    ("grains.radius=0", ["grains.radius", "> 0"]),
    ("initial.radii=[0.05, -0.01]", ["initial.radii", "radius must be > 0"]),
    ("contact.e_n=0", ["contact.e_n", "(0, 1]"]),
    ("contact.e_n=1.2", ["contact.e_n", "(0, 1]"]),
    ("dcdem.points=2", ["dcdem.points", ">= 3"]),
    ("scene.method=fem", ["scene.method", "'dem'", "'dcdem'"]),
    ("contact.mu=true", ["contact.mu", "wrong type"]),
    ("time.t_end=nan", ["time.t_end", "finite"]),
])
def test_bad_values_are_refused_with_the_key_named(override, words):
    with pytest.raises(SceneError) as err:
        scn.load("oblique_impact", [override])
    for w in words:
        assert w in str(err.value)


def test_unknown_section_and_bad_toml(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[grain]\nradius = 1\n")
    with pytest.raises(SceneError, match=r"unknown section \[grain\]"):
        scn.load(str(f))
    f.write_text("[grains\nradius = 1\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        scn.load(str(f))
    with pytest.raises(SceneError, match="no scene 'nosuch'"):
        scn.load("nosuch")
    with pytest.raises(SceneError, match="expected section.key=value"):
        scn.load("oblique_impact", ["contact.k_n"])


def test_overlapping_initial_grains_are_refused():
    # a negative gap is refused by its key (far below zero it would put the grains apart again)
    for gap in (-1e-3, -0.5):
        with pytest.raises(SceneError, match=re.escape(f"'initial.gap' = {gap!r} must be >= 0")):
            scn.load("oblique_impact", [f"initial.gap={gap}"])
    pos = np.array([[0.01, 0.5], [0.99, 0.5]])  # overlapping across the periodic x seam
    with pytest.raises(SceneError, match="overlap"):
        check_no_overlap(pos, np.full(2, 0.02), length_x=1.0)


def test_time_step_over_the_explicit_limit_is_refused():
    with pytest.raises(SceneError, match=r"time\.dt .*explicit stability limit.*use time\.dt <="):
        Simulation(scn.load("oblique_impact", ["time.dt=3e-3"]), MPI.COMM_SELF)
    # two grains in free flight: the limit of their normal contact (contacts do not last)
    with pytest.raises(SceneError, match=r"time\.steps_per_collision .*grains in contact\).*steps_per_collision >= 3"):
        Simulation(scn.load("oblique_impact", ["time.steps_per_collision=2"]), MPI.COMM_SELF)
    # walls and many grains: contacts last, and a sticking one has a faster mode (spin)
    with pytest.raises(SceneError, match=r"sticking contact\).*steps_per_collision >= 6"):
        Simulation(scn.load("shear_cell", ["scene.method='dem'", "time.steps_per_collision=4"]), MPI.COMM_SELF)


def test_time_step_above_the_dense_pack_limit_is_warned():
    sim = Simulation(scn.load("shear_cell", ["scene.method='dem'", "time.steps_per_collision=10"]), MPI.COMM_SELF)
    assert "dense hexagonal pack" in sim.dt_warning and "steps_per_collision >= 13" in sim.dt_warning
    assert Simulation(scn.load("shear_cell", ["scene.method='dem'"]), MPI.COMM_SELF).dt_warning is None  # 15


def test_overfull_packing_is_refused():
    with pytest.raises(SceneError, match="grains.count"):
        Simulation(scn.load("shear_cell", ["grains.count=500", "grains.radius=0.03"]), MPI.COMM_SELF)


def test_scene_key_docs_are_generated_from_the_schema():
    """docs/scene-keys.md is `python -m pdcdem scenes --keys --markdown`: regenerate it when
    this fails."""
    assert (ROOT / "docs" / "scene-keys.md").read_text().strip() == scn.keys_markdown().strip()
    text = scn.keys_markdown()
    for key in scn.SCHEMA:
        assert f"`{key.name}`" in text
