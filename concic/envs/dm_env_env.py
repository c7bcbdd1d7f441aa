"""``DmPathTrackingEnv``: the path-tracking task as a ``dm_env.Environment``.

Specs: a bounded action in [-1, 1] (``concic.envs.task``), one float64
observation array, a scalar reward, discount 1 (0 once the task terminates:
left the path, reached its end or diverged; 1 at truncation by the scenario's
duration). A ``step`` after the last one starts a new episode, as dm_env asks.
Each episode's sensor noise is drawn from ``numpy.random.default_rng(seed)``.
Observation bounds and clipping: ``concic.envs.bounds`` (a clipped value is in
``env.task.last_clipped``). ``record_to=FOLDER`` records every episode as a run
folder ``concic replay`` opens (``concic.envs.episode_recording``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import dm_env
import numpy as np
from dm_env import specs

from concic.envs.task import PathTrackingTask, RewardWeights
from concic.run.scenario import Scenario


class DmPathTrackingEnv(dm_env.Environment):
    """A scenario (name, file or object, with overrides) as a dm_env Environment."""

    def __init__(
        self,
        scenario: Scenario | str | Path = "circle",
        overrides: Sequence[str] = (),
        *,
        seed: int = 0,
        speed_command: bool = False,
        reward_weights: RewardWeights | None = None,
        max_offset_m: float | None = None,
        record_to: str | Path | None = None,
    ) -> None:
        self.task = PathTrackingTask(
            scenario,
            overrides,
            speed_command=speed_command,
            reward_weights=reward_weights,
            max_offset_m=max_offset_m,
            record_to=record_to,
        )
        self._rng = np.random.default_rng(seed)
        self._needs_reset = True

    def reset(self) -> dm_env.TimeStep:
        obs = self.task.reset(int(self._rng.integers(0, 2**31 - 1)))
        self._needs_reset = False
        return dm_env.restart(obs.copy())

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        obs, reward, terminated, truncated, _ = self.task.step(action)
        if terminated or truncated:
            self._needs_reset = True
            if terminated:
                return dm_env.termination(reward, obs.copy())
            return dm_env.truncation(reward, obs.copy())
        return dm_env.transition(reward, obs.copy())

    def policy_action(self) -> np.ndarray:
        """The scenario's own controller's action for the current observation."""
        return self.task.policy_action()

    def observation_spec(self) -> specs.BoundedArray:
        low, high = self.task.observation_bounds()
        return specs.BoundedArray(low.shape, np.float64, low, high, name="observation")

    def close(self) -> None:
        self.task.close()

    def action_spec(self) -> specs.BoundedArray:
        n = self.task.action_size
        return specs.BoundedArray((n,), np.float64, -1.0, 1.0, name="action")
