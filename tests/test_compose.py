"""The layouts composed from models/parts/ with PyMJCF (concic.plants.mujoco.compose).

The committed models/<name>/*.xml must equal a fresh composition, so a part and
the layouts built from it can never drift apart. Names are checked against the
naming rule of ``concic.plants.mujoco.model.WheelParts`` (the plant's lookup), positions
and mass balance against the preset Vehicle, read back through MuJoCo and
dm_control's ``Physics.named`` indexers.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from concic.plants.mujoco import compose
from concic.plants.mujoco.model import MODELS_DIR, WheelParts
from concic.vehicles import PRESETS

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "disable"

from dm_control import mujoco as dm_mujoco

LAYOUTS = compose.layout_names()
PARTS = sorted(compose.PARTS_DIR.glob("*.xml"))


def test_committed_files_equal_a_fresh_composition():
    stale = compose.stale_files()
    assert stale == [], (
        f"run `python -m concic.plants.mujoco.compose --write`: {[str(p) for p in stale]} differ"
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
    """Each part compiles alone and carries the concic3 preset's physics (vehicles.md, the
    template the composer and concic.plants.mujoco.model rewrite per vehicle): checked against the
    preset and model.py's stated design fractions and formulas, recomputed here."""
    model = mujoco.MjModel.from_xml_path(str(part))
    if part.stem != "floor":  # the one part without defaults.xml (scene only)
        assert model.opt.timestep == pytest.approx(0.001)  # the plant's default physics step
    PART_CHECKS[part.stem](model)


V3 = PRESETS["concic3"]
REL = 5e-3  # the parts write 3-4 significant digits (1.99 for 1.9911 kg)


def _axis(model: mujoco.MjModel, joint: str) -> np.ndarray:
    return model.jnt_axis[model.joint(joint).id]


def _chassis(model: mujoco.MjModel) -> None:
    base, sprung = model.body("base"), model.body("sprung")
    # the base origin is the CG at h' above the ground; the roll hinge h below it, along
    # -U so that roll > 0 leans toward +W (equations.md), with the preset's K_phi, C_phi
    np.testing.assert_allclose(base.pos, [0.0, 0.0, V3.cg_height_m])
    np.testing.assert_allclose(sprung.pos, [0.0, 0.0, -V3.roll_arm_m])
    np.testing.assert_array_equal(_axis(model, "roll"), [-1.0, 0.0, 0.0])
    roll = model.joint("roll")
    assert model.jnt_stiffness[roll.id] == pytest.approx(V3.roll_stiffness_nm_per_rad)
    assert model.dof_damping[roll.dofadr[0]] == pytest.approx(V3.roll_damping_nms_per_rad)
    # the sprung body: M_s, CG at the roll arm above the hinge, I_x about its CG such that
    # the inertia about the roll axis is the preset's (I_x,CG = I_x - M_s h^2, thesis 4.4)
    assert sprung.mass[0] == pytest.approx(V3.sprung_mass_kg)
    np.testing.assert_allclose(sprung.ipos, [0.0, 0.0, V3.roll_arm_m])
    i_x = V3.roll_inertia_kgm2 - V3.sprung_mass_kg * V3.roll_arm_m**2
    assert sprung.inertia[0] == pytest.approx(i_x, rel=REL)
    # the base carries what the sprung body and concic3's wheel parts leave of the total:
    # two steer units (3 % of the unsprung mass each), two drive wheels (2 J / r^2, a solid
    # disc), two casters (1 % fork + 2 % wheel)
    unsprung = V3.mass_kg - V3.sprung_mass_kg
    drive = 2.0 * V3.wheel_inertia_kgm2 / V3.wheel_radius_m**2
    parts = 2 * (0.03 * unsprung + drive) + 2 * (0.01 + 0.02) * unsprung
    assert base.mass[0] == pytest.approx(V3.mass_kg - V3.sprung_mass_kg - parts, rel=REL)


def _drive_wheel(model: mujoco.MjModel) -> None:
    wheel = model.body("wheel")
    # a solid disc of the preset's spin inertia J and radius r: m = 2 J / r^2, J about the
    # spin axis (W, the hinge's axis) and J / 2 about the diameters
    j, r = V3.wheel_inertia_kgm2, V3.wheel_radius_m
    assert wheel.mass[0] == pytest.approx(2.0 * j / r**2, rel=REL)
    np.testing.assert_allclose(wheel.inertia, [0.5 * j, j, 0.5 * j], rtol=REL)
    np.testing.assert_array_equal(_axis(model, "wheel"), [0.0, 1.0, 0.0])
    tyre = model.geom("tyre")
    assert tyre.size[0] == pytest.approx(r)
    assert tyre.condim[0] == 1  # frictionless contact: the tyre forces are concic's own
    assert model.nu == 1 and model.actuator(0).trntype[0] == mujoco.mjtTrn.mjTRN_JOINT


def _steer_unit(model: mujoco.MjModel) -> None:
    unit = model.body("unit")
    assert unit.mass[0] == pytest.approx(0.03 * (V3.mass_kg - V3.sprung_mass_kg), rel=REL)
    # the steering hinge turns about the vertical Z; its servo is the first-order lag tau
    # with the steer limit, and the joint may pass the limit by 5 % (servo overshoot room)
    np.testing.assert_array_equal(_axis(model, "steer"), [0.0, 0.0, 1.0])
    act = model.actuator("steer")
    assert act.dynprm[0] == pytest.approx(V3.steer_lag_s)
    np.testing.assert_allclose(act.ctrlrange, [-V3.max_steer_rad, V3.max_steer_rad])
    limit = 1.05 * V3.max_steer_rad
    np.testing.assert_allclose(model.jnt_range[model.joint("steer").id], [-limit, limit], rtol=REL)


def _caster(model: mujoco.MjModel) -> None:
    unsprung = V3.mass_kg - V3.sprung_mass_kg
    fork, wheel = model.body("fork"), model.body("wheel")
    assert fork.mass[0] == pytest.approx(0.01 * unsprung, rel=REL)
    m_w, r = 0.02 * unsprung, V3.caster_wheel_radius_m
    assert wheel.mass[0] == pytest.approx(m_w, rel=REL)
    # a solid disc again: m r^2 / 2 about the spin axis W
    j = 0.5 * m_w * r**2
    np.testing.assert_allclose(wheel.inertia, [0.5 * j, j, 0.5 * j], rtol=REL)
    np.testing.assert_array_equal(_axis(model, "wheel"), [0.0, 1.0, 0.0])
    # the swivel is a free hinge about Z with the wheel's axle the trail t behind it
    np.testing.assert_array_equal(_axis(model, "swivel"), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(wheel.pos, [-V3.caster_trail_m, 0.0, 0.0])
    assert model.geom("tyre").size[0] == pytest.approx(r)
    assert model.nu == 0  # nothing drives or steers a caster


def _defaults(model: mujoco.MjModel) -> None:
    assert model.nbody == 1  # classes only: no bodies of its own
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _floor(model: mujoco.MjModel) -> None:
    floor = model.geom("floor")
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE
    np.testing.assert_array_equal(floor.pos, [0.0, 0.0, 0.0])  # the ground is z = 0
    assert floor.condim[0] == 1  # normal force only, like the tyres


PART_CHECKS = {
    "chassis": _chassis,
    "drive_wheel": _drive_wheel,
    "steer_unit": _steer_unit,
    "caster": _caster,
    "defaults": _defaults,
    "floor": _floor,
}


def test_every_part_is_checked():
    assert {p.stem for p in PARTS} == set(PART_CHECKS)


def _names(model: mujoco.MjModel, kind: str, count: int) -> set[str]:
    return {getattr(model, kind)(i).name for i in range(count)}


@pytest.mark.parametrize("name", LAYOUTS)
def test_names_follow_the_plant_naming_rule(name):
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / name / "scene.xml"))
    wheels = compose.template_vehicle(name).wheels()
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
    v = compose.template_vehicle(name)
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
        data.subtree_com[base], [0.0, 0.0, compose.template_vehicle(name).cg_height_m], atol=1e-6
    )
