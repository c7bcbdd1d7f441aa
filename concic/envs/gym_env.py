"""``PathTrackingEnv``: the path-tracking task as a gymnasium environment (``concic[rl]``).

Registered as ``concic/PathTracking-v0`` when ``concic.envs`` is imported, so
``gymnasium.make("concic.envs:concic/PathTracking-v0", scenario="circle")``
works from a fresh interpreter (gymnasium imports the module named before the
colon). Spaces, reward and episode ends: ``concic.envs.task``. Seeding:
``reset(seed=n)`` seeds ``np_random``, from which every episode's sensor-noise
seed is drawn, so a seeded sequence of episodes repeats exactly.
``render_mode="rgb_array"`` renders the MuJoCo plant's scene (a GL context
is needed: ``MUJOCO_GL=egl`` or ``osmesa`` on a headless machine).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from concic.core.errors import InputError
from concic.envs.task import PathTrackingTask, RewardWeights
from concic.run.scenario import Scenario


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
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise InputError(
                "environment", "render_mode", f"None or 'rgb_array', got {render_mode!r}"
            )
        self.task = PathTrackingTask(
            scenario,
            overrides,
            speed_command=speed_command,
            reward_weights=reward_weights,
            max_offset_m=max_offset_m,
        )
        self.render_mode = render_mode
        self.render_size = render_size
        self._renderer: Any = None
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.task.action_size,), dtype=np.float64)
        low, high = self.task.observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        # the scenario's duration bounds an episode (truncation); it is the loop's, not a wrapper's
        self.control_dt_s = self.task.scenario.simulation.control_dt_s

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs = self.task.reset(episode_seed)
        return obs.copy(), {"time_s": 0.0, "seed": episode_seed}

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
        model, data = getattr(plant, "model", None), getattr(plant, "data", None)
        if model is None:
            raise InputError(
                "environment", "render_mode", "rgb_array needs the MuJoCo plant (plant = 'mujoco')"
            )
        if self._renderer is None:
            import mujoco

            height, width = self.render_size
            self._renderer = mujoco.Renderer(model, height, width)
        self._renderer.update_scene(data)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
