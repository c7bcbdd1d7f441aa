"""The layouts composed from models/parts/ with PyMJCF (concic.sim.compose).

The committed models/<name>/*.xml must equal a fresh composition, so a part and
the layouts built from it can never drift apart. Names are checked against the
naming rule of ``concic.sim.model.WheelParts`` (the plant's lookup), positions
and mass balance against the preset Vehicle, read back through MuJoCo and
dm_control's ``Physics.named`` indexers.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from concic.sim import compose
from concic.sim.model import MODELS_DIR, WheelParts
from concic.vehicles import PRESETS

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "disable"

from dm_control import mujoco as dm_mujoco

LAYOUTS = compose.layout_names()
PARTS = sorted(compose.PARTS_DIR.glob("*.xml"))


def test_committed_files_equal_a_fresh_composition():
    stale = compose.stale_files()
    assert stale == [], (
        f"run `python -m concic.sim.compose --write`: {[str(p) for p in stale]} differ"
    )


def test_a_hand_edit_of_a_generated_file_is_detected(tmp_path):
    compose.write_all(tmp_path)
    assert compose.stale_files(tmp_path) == []
    edited = tmp_path / "tricycle" / "tricycle.xml"
    edited.write_text(edited.read_text().replace('mass="1.99"', 'mass="2.5"', 1))
    (tmp_path / "diffdrive" / "scene.xml").unlink()
    renamed = tmp_path / "concic3" / "concic3.xml"
    renamed.write_text(renamed.read_text().replace('"caster_left_load"', '"left_load"'))
    assert compose.stale_files(tmp_path) == [
        renamed,
        edited,
        tmp_path / "diffdrive" / "scene.xml",
    ]


def test_writer_spelling_is_not_drift(tmp_path):
    """Attribute order, number spelling and comments may change with the XML writer."""
    compose.write_all(tmp_path)
    path = tmp_path / "concic3" / "concic3.xml"
    text = path.read_text().replace('solmix="1e+06"', 'solmix="1000000"')
    text = text.replace('mass="0.9" diaginertia', "diaginertia", 1)
    text = text.replace('<inertial pos="0 0 0.06"', '<inertial mass="0.9" pos="0 0 0.06"', 1)
    path.write_text(text.replace("GENERATED", "generated"))
    assert path.read_text() != compose.compose_files("concic3")["concic3.xml"]
    assert compose.stale_files(tmp_path) == []


@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.stem)
def test_every_part_opens_on_its_own_in_mujoco(part):
    model = mujoco.MjModel.from_xml_path(str(part))
    assert model.opt.timestep > 0


def _names(model: mujoco.MjModel, kind: str, count: int) -> set[str]:
    return {getattr(model, kind)(i).name for i in range(count)}


@pytest.mark.parametrize("name", LAYOUTS)
def test_names_follow_the_plant_naming_rule(name):
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / name / "scene.xml"))
    wheels = PRESETS[name].wheels()
    parts = [WheelParts.of(w) for w in wheels]
    bodies = {"world", "base", "sprung"} | {p.wheel_body for p in parts}
    bodies |= {p.carrier_body for p in parts if p.carrier_body != "base"}
    joints = {"base", "roll"} | {p.spin_joint for p in parts}
    joints |= {p.steer_joint for p in parts if p.steer_joint}
    joints |= {p.swivel_joint for p in parts if p.swivel_joint}
    actuators = {p.steer_joint for p in parts if p.steer_joint}
    actuators |= {p.spin_joint for p, w in zip(parts, wheels, strict=True) if w.driven}
    sensors = {"imu_gyro", "imu_accel", "imu_quat"} | {p.load_sensor for p in parts}
    geoms = {"floor", "chassis", "shell", "shell_collision"} | {p.tyre_geom for p in parts}
    geoms |= {f"{p.name}_motor" for p in parts if p.steer_joint}
    geoms |= {f"{p.name}_stem" for p in parts if p.swivel_joint}
    sites = {"imu"} | {p.contact_site for p in parts}

    assert _names(model, "body", model.nbody) == bodies
    assert _names(model, "joint", model.njnt) == joints
    assert _names(model, "actuator", model.nu) == actuators
    assert _names(model, "sensor", model.nsensor) == sensors
    assert _names(model, "geom", model.ngeom) == geoms
    assert _names(model, "site", model.nsite) == sites
    # every actuator drives the joint of its name; the home keyframe starts at rest
    for i in range(model.nu):
        assert model.joint(model.actuator_trnid[i, 0]).name == model.actuator(i).name
    home = model.key("home")
    np.testing.assert_array_equal(home.qpos, model.qpos0)
    assert home.act.shape == (model.na,)


@pytest.mark.parametrize("name", LAYOUTS)
def test_parts_sit_where_the_preset_puts_them(name):
    v = PRESETS[name]
    physics = dm_mujoco.Physics.from_xml_path(str(MODELS_DIR / name / "scene.xml"))
    body_pos = physics.named.model.body_pos
    np.testing.assert_allclose(body_pos["base"], [0.0, 0.0, v.cg_height_m])
    for w in v.wheels():
        p = WheelParts.of(w)
        placed = p.carrier_body if p.carrier_body != "base" else p.wheel_body
        np.testing.assert_allclose(body_pos[placed], [w.x_m, w.y_m, w.radius_m - v.cg_height_m])
        # the undriven steer unit (tricycle fore wheel) spins freely: no motor on it
        assert (p.spin_joint in physics.named.model.actuator_gear.axes.row.names) == w.driven


@pytest.mark.parametrize("name", LAYOUTS)
def test_template_cg_is_the_base_origin(name):
    """The composer places the base's own mass so that the whole vehicle balances there."""
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / name / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base = model.body("base").id
    np.testing.assert_allclose(
        data.subtree_com[base], [0.0, 0.0, PRESETS[name].cg_height_m], atol=1e-6
    )
