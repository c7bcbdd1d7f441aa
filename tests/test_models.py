"""MJCF models: every scene compiles and steps cleanly; the built model has the Vehicle's numbers.

Mass properties are read back from the compiled model with MuJoCo's own
functions (``mj_fullM``: the joint-space inertia, whose free-joint yaw entry
is the yaw inertia about the base origin and whose roll-hinge entry is the
sprung body's inertia about the roll axis; ``subtree_com``; body masses) and
compared with the dataclass, which the builder never reads back.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from concic.core.errors import InputError
from concic.plants.mujoco.model import MODELS_DIR, TEMPLATES, compile_model
from concic.vehicles import PRESETS, Vehicle, load_vehicle_file

SCENES = sorted(MODELS_DIR.glob("*/scene.xml"))
SIM_PRESETS = [name for name, v in PRESETS.items() if v.layout in TEMPLATES]

VEHICLE_FILES = {
    "double_steer_file.toml": """
base = "concic3"
name = "heavier_agv"
mass_kg = 180.0
sprung_mass_kg = 140.0
yaw_inertia_kgm2 = 22.0
roll_inertia_kgm2 = 11.0
cg_to_front_m = 0.45
cg_to_rear_m = 0.35
roll_arm_m = 0.10
cg_height_m = 0.32
half_track_m = 0.28
caster_x_m = 0.05
caster_trail_m = 0.04
wheel_radius_m = 0.09
wheel_inertia_kgm2 = 0.008
steer_lag_s = 0.15
max_steer_rad = 0.6
""",
    "tricycle_file.toml": """
base = "tricycle"
name = "wide_tricycle"
half_track_m = 0.32
cg_to_front_m = 0.5
cg_to_rear_m = 0.3
""",
}


def _warning_counts(data: mujoco.MjData) -> dict[str, int]:
    names = [k for k in mujoco.mjtWarning.__members__ if k != "mjNWARNING"]
    return {n: data.warning[i].number for i, n in enumerate(names) if data.warning[i].number}


def _vehicle(name: str, tmp_path: Path) -> Vehicle:
    if name in PRESETS:
        return PRESETS[name]
    path = tmp_path / name
    path.write_text(VEHICLE_FILES[name])
    return load_vehicle_file(path)


ALL_VEHICLES = SIM_PRESETS + sorted(VEHICLE_FILES)


def test_every_layout_template_has_a_scene():
    assert {p.parent.name for p in SCENES} == set(TEMPLATES.values())


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.parent.name)
def test_scene_file_compiles_and_steps_without_warnings(scene):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_step(model, data, nstep=round(1.0 / model.opt.timestep))
    assert _warning_counts(data) == {}
    assert np.all(np.isfinite(data.qpos))
    # standing on its wheels: base origin still at the CG height (the template preset's;
    # 0.30 m for the CONCIC III layouts), upright
    from concic.plants.mujoco.compose import template_vehicle

    cg_height = template_vehicle(scene.parent.name).cg_height_m
    assert data.qpos[2] == pytest.approx(cg_height, abs=2e-3)
    assert abs(data.xmat[model.body("base").id][8]) > 0.999


@pytest.mark.parametrize("name", ALL_VEHICLES)
def test_built_model_steps_without_warnings(name, tmp_path):
    v = _vehicle(name, tmp_path)
    model, _ = compile_model(v)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(11)
    for _ in range(10):  # 1 s of random actuator commands, 0.1 s each
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        data.ctrl[:] = rng.uniform(lo, hi) * np.where(np.abs(hi) > 2, 0.05, 1.0)
        mujoco.mj_step(model, data, nstep=100)
    assert _warning_counts(data) == {}
    assert np.all(np.isfinite(data.qpos))


def test_layout_without_model_is_refused_with_input_error(monkeypatch):
    # every layout has a model now (models/car/); take the car's away to check the refusal
    from concic.plants.mujoco import model as model_module

    monkeypatch.delitem(model_module.TEMPLATES, PRESETS["car_us"].layout)
    with pytest.raises(InputError, match="layout"):
        compile_model(PRESETS["car_us"])


def _upright(model: mujoco.MjModel, v: Vehicle) -> mujoco.MjData:
    """The model at zero roll, zero steer, base origin exactly at the CG height."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[0:3] = 0.0, 0.0, v.cg_height_m
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize("name", ALL_VEHICLES)
def test_mass_properties_match_the_vehicle(name, tmp_path):
    v = _vehicle(name, tmp_path)
    model, _ = compile_model(v)
    data = _upright(model, v)
    base, sprung = model.body("base").id, model.body("sprung").id
    full_m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full_m)
    free = model.joint("base").dofadr[0]
    roll = model.joint("roll").dofadr[0]

    assert model.body_subtreemass[base] == pytest.approx(v.mass_kg, rel=1e-12)
    assert full_m[free, free] == pytest.approx(v.mass_kg, rel=1e-12)
    assert model.body_mass[sprung] == pytest.approx(v.sprung_mass_kg, rel=1e-12)
    # CG: the base origin, h' above the ground
    np.testing.assert_allclose(data.subtree_com[base], [0.0, 0.0, v.cg_height_m], atol=1e-12)
    # yaw inertia about the CG (free joint's z rotation, body axes = world axes here)
    assert full_m[free + 5, free + 5] == pytest.approx(v.yaw_inertia_kgm2, rel=1e-9)
    # roll: inertia about the roll axis, sprung CG h above the hinge
    assert full_m[roll, roll] == pytest.approx(v.roll_inertia_kgm2, rel=1e-9)
    hinge = data.xanchor[model.joint("roll").id]
    assert data.xipos[sprung][2] - hinge[2] == pytest.approx(v.roll_arm_m, abs=1e-12)
    np.testing.assert_allclose(model.jnt_axis[model.joint("roll").id], [-1.0, 0.0, 0.0])
    assert model.jnt_stiffness[model.joint("roll").id] == v.roll_stiffness_nm_per_rad
    assert model.dof_damping[roll] == v.roll_damping_nms_per_rad
    # roll number (5.17) from the compiled model
    m_s_h = model.body_mass[sprung] * (data.xipos[sprung][2] - hinge[2])
    n_roll = m_s_h**2 / (full_m[roll, roll] * model.body_subtreemass[base])
    assert n_roll == pytest.approx(v.roll_number, rel=1e-9)


@pytest.mark.parametrize("name", ALL_VEHICLES)
def test_wheels_sit_where_the_vehicle_puts_them(name, tmp_path):
    v = _vehicle(name, tmp_path)
    model, _ = compile_model(v)
    data = _upright(model, v)
    for w in v.wheels():
        body = model.body(f"{w.name}_wheel").id
        centre = data.xpos[body]
        trail = v.caster_trail_m if w.caster else 0.0
        np.testing.assert_allclose(centre, [w.x_m - trail, w.y_m, w.radius_m], atol=1e-12)
        tyre = model.geom(f"{w.name}_tyre")
        assert tyre.size[0] == pytest.approx(w.radius_m, rel=1e-12)
        spin = model.joint(f"{w.name}_wheel")
        # spin axis along W (the wheel rolls along U when steered straight)
        axis = data.xaxis[spin.id]
        np.testing.assert_allclose(np.abs(axis), [0.0, 1.0, 0.0], atol=1e-12)
        if w.caster:
            swivel = data.xanchor[model.joint(f"{w.name}_swivel").id]
            np.testing.assert_allclose(swivel[:2], [w.x_m, w.y_m], atol=1e-12)
        if w.driven and not w.caster:
            full_m = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, data, full_m)
            dof = spin.dofadr[0]
            assert full_m[dof, dof] == pytest.approx(v.wheel_inertia_kgm2, rel=1e-9)


@pytest.mark.parametrize("name", ALL_VEHICLES)
def test_actuators_follow_the_vehicle(name, tmp_path):
    v = _vehicle(name, tmp_path)
    model, _ = compile_model(v)
    joints = {model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)}
    assert {model.actuator(i).name for i in range(model.nu)} == joints
    for w in v.wheels():
        if w.steered is not None:
            act = model.actuator(f"{w.name}_steer")
            np.testing.assert_allclose(act.ctrlrange, [-v.max_steer_rad, v.max_steer_rad])
            assert act.dyntype[0] == mujoco.mjtDyn.mjDYN_FILTEREXACT
            assert act.dynprm[0] == pytest.approx(v.steer_lag_s)
        assert (f"{w.name}_wheel" in joints) == w.driven
    # menagerie conventions: home keyframe, IMU site, one load sensor per tyre
    assert model.key("home").id == 0
    assert model.site("imu").id >= 0
    for w in v.wheels():
        assert model.sensor(f"{w.name}_load").type[0] == mujoco.mjtSensor.mjSENS_TOUCH
    assert math.isclose(model.opt.timestep, 0.001)
