"""``PathTrackingEnv``: the path-tracking task as a gymnasium environment (``concic[rl]``).

Registered as ``concic/PathTracking-v0`` when ``concic.envs`` is imported, so
``gymnasium.make("concic.envs:concic/PathTracking-v0", scenario="circle")``
works from a fresh interpreter (gymnasium imports the module named before the
colon). Spaces, reward and episode ends: ``concic.envs.task``. Seeding:
``reset(seed=n)`` seeds ``np_random``, from which every episode's sensor-noise
seed is drawn, so a seeded sequence of episodes repeats exactly.
``render_mode="rgb_array"`` renders the MuJoCo plant's scene, ``render_size``
(height, width) pixels, through a camera tracking the vehicle's base body (its
subtree's centre of mass, i.e. the CG) from behind-right and above, at a
distance of three body lengths, so the vehicle stays in the frame's centre on
any path. It needs an OpenGL context (``MUJOCO_GL=egl``, or ``osmesa`` with
``PYOPENGL_PLATFORM=osmesa``, on a headless machine); where none can be made,
``render()`` raises a one-line ``InputError`` saying so. An analytical plant
has no scene: ``render_mode="rgb_array"`` is refused when the env is made.
``record_to=FOLDER`` records every episode as a run folder ``concic replay``
opens (``concic.envs.episode_recording``).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from concic.core.errors import InputError
from concic.envs.task import PathTrackingTask, RewardWeights
from concic.run.scenario import Scenario

CAMERA_BODY_LENGTHS = 3.0  # the camera's distance from the vehicle, in body lengths
CAMERA_ELEVATION_DEG = -30.0
CAMERA_AZIMUTH_DEG = 135.0  # fixed in the world: the tracking camera follows, it does not turn


class PathTrackingEnv(gym.Env):
    """A scenario (name, file or object, with ``--set`` style overrides) as a gymnasium Env."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: Scenario | str | Path = "circle",
        overrides: Sequence[str] = (),
        *,
        speed_command: bool = False,
        reward_weights: RewardWeights | None = None,
        max_offset_m: float | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 320),
        record_to: str | Path | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise InputError(
                "environment", "render_mode", f"None or 'rgb_array', got {render_mode!r}"
            )
        size = tuple(render_size)
        if len(size) != 2 or not all(isinstance(n, int) and 1 <= n <= 4096 for n in size):
            raise InputError(
                "environment", "render_size", f"(height, width) in 1..4096, got {render_size!r}"
            )
        self.task = PathTrackingTask(
            scenario,
            overrides,
            speed_command=speed_command,
            reward_weights=reward_weights,
            max_offset_m=max_offset_m,
            record_to=record_to,
        )
        if render_mode is not None and getattr(self.task.plant, "model", None) is None:
            raise InputError(
                self.task.scenario.source,
                "plant",
                f"render_mode='rgb_array' needs the MuJoCo plant (plant = 'mujoco'), "
                f"got {self.task.scenario.plant!r}",
            )
        self.render_mode = render_mode
        self.render_size = size
        self._renderer: Any = None
        self.camera: Any = None  # the mujoco.MjvCamera render() uses, made with the renderer
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.task.action_size,), dtype=np.float64)
        low, high = self.task.observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        # the scenario's duration bounds an episode (truncation); it is the loop's, not a wrapper's
        self.control_dt_s = self.task.scenario.simulation.control_dt_s
        # one frame per control step: a recorded video plays in real time
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt_s)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs = self.task.reset(episode_seed)
        info: dict[str, Any] = {"time_s": 0.0, "seed": episode_seed}
        if self.task.last_clipped:
            info["clipped"] = dict(self.task.last_clipped)
        return obs.copy(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.task.step(action)
        return obs.copy(), reward, terminated, truncated, info

    def policy_action(self) -> np.ndarray:
        """The scenario's own controller's action for the current observation."""
        return self.task.policy_action()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        plant = self.task.plant
        if self._renderer is None:
            self._renderer, self.camera = make_renderer(
                plant.model, self.task.vehicle, self.render_size
            )
        self._renderer.update_scene(plant.data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        self.task.close()
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_renderer(model: Any, vehicle: Any, size: tuple[int, int]) -> tuple[Any, Any]:
    """A ``mujoco.Renderer`` of ``size`` and a camera tracking the vehicle's ``base`` body;
    a one-line ``InputError`` where no OpenGL context can be made."""
    import mujoco

    height, width = size
    # the offscreen buffer must hold the frame (MuJoCo's default is 640 x 480)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    try:
        with warnings.catch_warnings():  # glfw warns about each step of its failure, then fails
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, height, width)
    except Exception as err:  # GL loading fails in many ways: import, platform, context
        gl = os.environ.get("MUJOCO_GL", "unset")
        why = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise InputError(
            "environment",
            "render_mode",
            f"rgb_array needs an OpenGL context and none could be made (MUJOCO_GL={gl}: "
            f"{why}); on a headless machine set MUJOCO_GL=egl, or MUJOCO_GL=osmesa with "
            "PYOPENGL_PLATFORM=osmesa (libosmesa6)",
        ) from None
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    camera.distance = CAMERA_BODY_LENGTHS * vehicle.body_length_m
    camera.elevation = CAMERA_ELEVATION_DEG
    camera.azimuth = CAMERA_AZIMUTH_DEG
    return renderer, camera
