"""``render_mode="rgb_array"`` for real, offscreen (OSMesa, no display, in a child process):
the camera tracks the vehicle along the path, frames move with it, and a machine without
an OpenGL context gets one line, not a traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from concic.core.errors import InputError
from concic.envs.gym_env import PathTrackingEnv

SIZE = (96, 128)  # (height, width)

CHILD = textwrap.dedent(
    f"""
    import json, warnings
    import gymnasium
    import numpy as np
    import mujoco
    from gymnasium.utils.env_checker import check_env
    import concic.envs

    size = {SIZE!r}
    made = gymnasium.make(concic.envs.ENV_ID, scenario="circle",
                          overrides=("simulation.duration_s=4.0",), render_mode="rgb_array",
                          render_size=size)
    env = made.unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)  # gymnasium's own render checks included (made again without render)
    env.reset(seed=0)
    model, data = env.task.plant.model, env.task.plant.data
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    seg = mujoco.Renderer(model, *size)
    seg.enable_segmentation_rendering()
    out = []
    for k in range(1, 301):
        env.step(env.policy_action())
        if k % 100:
            continue
        frame = env.render()
        again = env.render()  # the same state
        seg.update_scene(data, camera=env.camera)  # the env's camera, as render() leaves it
        ids = seg.render()
        vehicle = (ids[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids[:, :, 0] >= 0)
        vehicle &= ids[:, :, 0] != floor
        rows, cols = np.nonzero(vehicle)
        state = env.task.loop.state
        out.append(dict(
            shape=list(frame.shape), dtype=str(frame.dtype), frame=frame.tolist(),
            again=int(np.abs(frame.astype(int) - again).max()),
            lookat=np.asarray(env.camera.lookat).tolist(), pose=[state.x_m, state.y_m],
            pixels=int(vehicle.sum()), centroid=[float(rows.mean()), float(cols.mean())],
        ))
    seg.close()
    env.close()
    print(json.dumps(out))
    """
)


def _child_env(gl: str) -> dict[str, str]:
    env = dict(os.environ, MUJOCO_GL=gl)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    if gl == "osmesa":
        env["PYOPENGL_PLATFORM"] = "osmesa"
    else:
        env.pop("PYOPENGL_PLATFORM", None)
    return env


def _run_in_child(code: str, gl: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter with MUJOCO_GL=gl (a process picks its GL back end
    once, at its first mujoco import)."""
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_child_env(gl),
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def frames() -> list[dict]:
    out = _run_in_child(CHILD, "osmesa")
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_frames_have_the_render_size_and_follow_the_vehicle_round_the_circle(frames) -> None:
    assert len(frames) == 3  # t = 1, 2, 3 s
    poses = np.array([f["pose"] for f in frames])
    # 1 m/s on the 3 m circle: the vehicle moves about a metre between frames
    assert np.all(np.linalg.norm(np.diff(poses, axis=0), axis=1) > 0.8)
    centre = np.array([(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2])
    for f in frames:
        assert f["shape"] == [*SIZE, 3] and f["dtype"] == "uint8"
        # the camera looks at the vehicle's CG (its base body's subtree), where it is reported
        np.testing.assert_allclose(f["lookat"][:2], f["pose"], atol=0.01)
        # so the vehicle is drawn at the frame's centre: within 4 % of the frame, wherever
        # it is on the circle
        assert f["pixels"] > 200
        np.testing.assert_allclose(f["centroid"], centre, atol=0.04 * SIZE[1])


def test_frames_one_second_apart_differ_and_one_state_renders_one_picture(frames) -> None:
    # rendered twice, one state gives the same picture to a shading level or two (the first
    # render after a step differs by <= 2 of 255 on some pixels, OSMesa's own doing)
    assert all(f["again"] <= 3 for f in frames)
    for i in (0, 1):
        a, b = (np.array(frames[j]["frame"], dtype=int) for j in (i, i + 1))
        # the floor's checker slides under the tracking camera: much of the frame changes,
        # by far more than a re-render does
        assert np.mean(np.any(np.abs(a - b) > 10, axis=2)) > 0.2


def test_no_gl_context_is_one_line_not_a_traceback() -> None:
    """GLFW without a display cannot make a context: render() says so in one line."""
    code = textwrap.dedent(
        """
        from concic.core.errors import InputError
        from concic.envs.gym_env import PathTrackingEnv
        env = PathTrackingEnv("circle", ("simulation.duration_s=1.0",), render_mode="rgb_array")
        env.reset(seed=0)
        try:
            env.render()
        except InputError as err:
            print("REFUSED", err)
        """
    )
    out = _run_in_child(code, "glfw")
    (line,) = [ln for ln in out.stdout.splitlines() if ln.startswith("REFUSED")]
    assert "render_mode: rgb_array needs an OpenGL context" in line
    assert "MUJOCO_GL=glfw" in line and "MUJOCO_GL=egl" in line
    assert "Traceback" not in out.stderr


def test_an_analytical_plant_is_refused_rgb_array_when_the_env_is_made() -> None:
    with pytest.raises(InputError, match="plant: render_mode='rgb_array' needs the MuJoCo"):
        PathTrackingEnv("circle", ("plant=kinematic",), render_mode="rgb_array")


def test_a_bad_render_size_is_refused_in_one_line() -> None:
    with pytest.raises(InputError, match=r"render_size: \(height, width\)"):
        PathTrackingEnv("circle", ("plant=kinematic",), render_size=(0, 10))
