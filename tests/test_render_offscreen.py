"""MuJoCo's offscreen renderer (OSMesa, no display) on the plant after 2 s on a curve: a
segmentation render puts the steered units' tyres where the camera projection of the
plant's *reported* pose (and the vehicle's wheel positions) puts them, turned by the
reported steer angles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from concic.vehicles import PRESETS

CHILD = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import mujoco
    from concic.run.runner import make_scenario_plant, simulate
    from concic.run.scenario import scenario_from_mapping

    scenario = scenario_from_mapping(
        {
            "name": "render", "plant": "mujoco", "vehicle": {"preset": "concic3"},
            "path": {"shape": "circle", "radius_m": 3.0}, "speed": {"speed_mps": 1.0},
            "controller": {"name": "lqr_double"}, "simulation": {"duration_s": 2.0},
        },
        "render",
    )
    plant = make_scenario_plant(scenario)
    result = simulate(scenario, plant=plant)
    model, data = plant.model, plant.data
    mujoco.mj_forward(model, data)  # geom poses of the final state
    # draw only the tyres: the shell and chassis would hide them from above
    tyres = {w: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{w}_tyre")
             for w in plant.wheel_names}
    for g in range(model.ngeom):
        model.geom_group[g] = 3 if g in tyres.values() else 5
    model.vis.global_.fovy = 6.0  # far and narrow: all but orthographic
    x, y = result.signal("x_m")[-1], result.signal("y_m")[-1]
    height, width = 480, 640
    renderer = mujoco.Renderer(model, height, width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (x + 0.1, y - 0.05, 0.0)  # off the vehicle's centre on purpose
    cam.distance, cam.elevation, cam.azimuth = 20.0, -90.0, 90.0
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[3] = 1
    renderer.enable_segmentation_rendering()
    renderer.update_scene(data, camera=cam, scene_option=option)
    seg = renderer.render()
    # two eyes (stereo, ipd apart): a mono render looks from their midpoint
    gl, other = renderer.scene.camera[0], renderer.scene.camera[1]
    print(json.dumps({
        "ids": seg[:, :, 0].tolist(),
        "types": seg[:, :, 1].tolist(),
        "tyres": tyres,
        "geom_type": int(mujoco.mjtObj.mjOBJ_GEOM),
        "cam": dict(
            {k: np.asarray(getattr(gl, k)).tolist() for k in
             ("forward", "up", "frustum_center", "frustum_bottom", "frustum_top",
              "frustum_near")},
            pos=(0.5 * (np.asarray(gl.pos) + np.asarray(other.pos))).tolist(),
        ),
        "pose": [x, y, result.signal("yaw_rad")[-1]],
        "steer": {"front": result.signal("front_steer_rad")[-1],
                  "rear": result.signal("rear_steer_rad")[-1]},
        "size": [height, width],
    }))
    """
)


@pytest.fixture(scope="module")
def render() -> dict:
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    env.pop("DISPLAY", None)
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, timeout=240
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _project(cam: dict, point: np.ndarray, size: list[int]) -> np.ndarray:
    """Pixel (column, row) of a world point through MuJoCo's GL camera (pinhole, own math)."""
    pos, fwd, up = (np.array(cam[k], dtype=float) for k in ("pos", "forward", "up"))
    right = np.cross(fwd, up)
    v = point - pos
    depth = v @ fwd
    near = cam["frustum_near"]
    xn, yn = (v @ right) * near / depth, (v @ up) * near / depth
    bottom, top = cam["frustum_bottom"], cam["frustum_top"]
    height, width = size
    half_w = 0.5 * (top - bottom) * width / height  # the renderer keeps square pixels
    centre = cam["frustum_center"]
    col = (xn - (centre - half_w)) / (2 * half_w) * width
    row = (top - yn) / (top - bottom) * height
    return np.array([col, row])


def _pixels(render: dict, wheel: str) -> np.ndarray:
    ids, types = np.array(render["ids"]), np.array(render["types"])
    mask = (ids == render["tyres"][wheel]) & (types == render["geom_type"])
    rows, cols = np.nonzero(mask)
    return np.column_stack([cols + 0.5, rows + 0.5])


def test_the_steered_units_sit_where_the_reported_pose_projects_turned_by_their_steer(
    render: dict,
) -> None:
    """Both checks on one render (one MuJoCo run and one OSMesa context per test worker)."""
    for wheel in ("front", "rear"):
        _check_position(render, wheel)
        _check_steer(render, wheel)


def _check_position(render: dict, wheel: str) -> None:
    vehicle = PRESETS["concic3"]
    spec = next(w for w in vehicle.wheels() if w.name == wheel)
    x, y, yaw = render["pose"]
    c, s = np.cos(yaw), np.sin(yaw)
    centre = np.array([x + c * spec.x_m - s * spec.y_m, y + s * spec.x_m + c * spec.y_m, 0.0])
    # the tyre's top half faces the camera: its outline centre is the wheel centre's column
    top = centre + np.array([0.0, 0.0, spec.radius_m])
    expected = _project(render["cam"], top, render["size"])
    px = _pixels(render, wheel)
    assert len(px) > 100, f"{wheel} tyre hardly visible ({len(px)} pixels)"
    # 240 px per metre here: 3 px is about 1.3 cm
    np.testing.assert_allclose(px.mean(axis=0), expected, atol=3.0)


def _check_steer(render: dict, wheel: str) -> None:
    """The tyre's outline from above is a 0.15 m x 0.03 m rectangle along its rolling
    direction: its principal axis, back in world terms, is yaw + the reported steer."""
    x, y, yaw = render["pose"]
    steer = render["steer"][wheel]
    assert abs(steer) > np.radians(3.0), "the curve must need a visible steer angle"
    px = _pixels(render, wheel)
    d = px - px.mean(axis=0)
    _, vecs = np.linalg.eigh(d.T @ d)
    col, row = vecs[:, -1]  # the long axis, in pixels (rows grow downwards)
    # the image's world directions: one pixel step right / down, through the projection
    origin = _project(render["cam"], np.array([x, y, 0.0]), render["size"])
    east = _project(render["cam"], np.array([x + 1.0, y, 0.0]), render["size"]) - origin
    north = _project(render["cam"], np.array([x, y + 1.0, 0.0]), render["size"]) - origin
    world = np.linalg.solve(np.column_stack([east, north]), np.array([col, row]))
    heading = np.arctan2(world[1], world[0])
    diff = np.remainder(heading - (yaw + steer) + np.pi / 2, np.pi) - np.pi / 2  # axis: mod pi
    assert abs(diff) < np.radians(1.5), f"tyre at {np.degrees(diff):.2f} deg from yaw + steer"
    unsteered = np.remainder(heading - yaw + np.pi / 2, np.pi) - np.pi / 2
    assert abs(unsteered) > np.radians(2.0), "the render does not show the steer angle"
