"""The path-tracking task behind both environments: actions, observations, reward, ends.

``PathTrackingTask`` wraps the scenario's ``ClosedLoop`` (the runner's own
loop: its sensor, disturbances and speed reference) and knows nothing of
gymnasium or dm_env; the two environment classes translate it.

Action (``action_size`` values in [-1, 1]): the front steer angle, then the
rear one where the vehicle steers its rear axle, each scaled by
``max_steer_rad``; with ``speed_command=True`` a last value commanding the
speed ``(a + 1) / 2 * max_speed_mps``. Otherwise the scenario's speed
reference is held.

Observation (``observation_names``, float64): the measured offset e_d (m)
and heading error e_theta (rad), the body velocities V_u, V_w (m/s) and Omega
(rad/s), the steer angles (rad) and the path curvature (1/m) at each of the
controller's preview distances. Every component has a finite, physically
argued bound (``concic.envs.bounds``; ``observation_bounds``); a value beyond
its bound (Gaussian sensor noise, a dynamic plant sliding far past the
kinematic yaw rate) is clipped to it and reported unclipped in
``info["clipped"]`` (``last_clipped`` for dm_env users).

Reward per control step: ``-(w_offset e_d^2 + w_heading e_theta^2 + w_steer
sum (delta_cmd / max_steer)^2)`` on the true errors, weights from
``RewardWeights``. Terminated when |e_d| exceeds ``max_offset_m`` (the
scenario's, else 1 m), at an open path's end, or when the simulation diverges
(``info["diverged"]`` holds the reason); truncated at the scenario's duration.

Recording: with ``record_to`` (a folder) every episode is written as a run
folder ``concic replay`` opens like a ``concic run`` recording
(``concic.envs.episode_recording``); ``recorded_episodes`` lists them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError, SimulationError
from concic.core.types import SteerCommand
from concic.envs.bounds import BASE_OBSERVATION_NAMES, observation_high, path_max_curvature
from concic.paths import wrap_angle
from concic.run.scenario import Scenario, load_scenario
from concic.vehicles import Axle, Layout

DEFAULT_MAX_OFFSET_M = 1.0


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the squared offset (1/m^2), heading error (1/rad^2) and steer effort."""

    offset: float = 1.0
    heading: float = 0.1
    steer: float = 0.01

    def __post_init__(self) -> None:
        for name in ("offset", "heading", "steer"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError("reward_weights", name, f"must be >= 0, got {value!r}")


def resolve_scenario(scenario: Scenario | str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """A Scenario from an object, a file, or a shipped scenario's name (``"circle"``)."""
    if isinstance(scenario, Scenario):
        if overrides:
            raise InputError("environment", "overrides", "apply overrides when loading the file")
        return scenario
    path = Path(scenario)
    if not path.exists() and path.suffix != ".toml":
        from concic.core.resources import scenarios_dir

        shipped = scenarios_dir() / f"{scenario}.toml"
        if shipped.exists():
            path = shipped
    return load_scenario(path, tuple(overrides))


class PathTrackingTask:
    """A scenario as a control task: see the module docstring."""

    def __init__(
        self,
        scenario: Scenario | str | Path = "circle",
        overrides: Sequence[str] = (),
        *,
        speed_command: bool = False,
        reward_weights: RewardWeights | None = None,
        max_offset_m: float | None = None,
        record_to: str | Path | None = None,
    ) -> None:
        from concic.run.runner import make_scenario_plant

        self.scenario = resolve_scenario(scenario, overrides)
        vehicle = self.scenario.vehicle
        if vehicle.layout is Layout.DIFFDRIVE:
            raise InputError(
                self.scenario.source, "vehicle", "the environments steer; diffdrive is not offered"
            )
        self.vehicle = vehicle
        self.weights = reward_weights or RewardWeights()
        limit = max_offset_m if max_offset_m is not None else self.scenario.simulation.max_offset_m
        self.max_offset_m = float(limit) if limit is not None else DEFAULT_MAX_OFFSET_M
        if not (math.isfinite(self.max_offset_m) and self.max_offset_m > 0.0):
            raise InputError("environment", "max_offset_m", f"must be > 0, got {limit!r}")
        if abs(self.scenario.initial.offset_m) >= self.max_offset_m:
            raise InputError(
                self.scenario.source,
                "initial.offset_m",
                f"must be inside the episode's max_offset_m {self.max_offset_m:g} m, "
                f"got {self.scenario.initial.offset_m:g} m (the episode would end at reset)",
            )
        self.scenario = _with_max_offset(self.scenario, self.max_offset_m)
        self.rear = Axle.REAR in vehicle.steered_axles
        # the steering misalignment acts on an agent's command as on the controller's
        self.steer_offset_rad = self.scenario.disturbances.steer_offset_rad
        self.speed_command = speed_command
        self.action_size = 1 + int(self.rear) + int(speed_command)
        self.plant = make_scenario_plant(self.scenario)  # built once, reset each episode
        self.loop: Any = None
        self.run: Any = None
        self._build(self.scenario.seed)
        self.preview_m = tuple(self.loop.preview_distances_m)
        self.observation_names = BASE_OBSERVATION_NAMES + tuple(
            f"preview_curvature_{d:g}m_per_m" for d in self.preview_m
        )
        self._high = observation_high(
            self.scenario, self.max_offset_m, path_max_curvature(self.loop.path), self.preview_m
        )
        self.last_observation = np.zeros(len(self.observation_names))
        self.last_clipped: dict[str, float] = {}
        self.recorder = None
        if record_to is not None:
            from concic.envs.episode_recording import EpisodeRecorder

            self.recorder = EpisodeRecorder(record_to, self.plant)

    # --- spaces -----------------------------------------------------------------------
    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of every observation component (``concic.envs.bounds``)."""
        return -self._high.copy(), self._high.copy()

    @property
    def recorded_episodes(self) -> list[Path]:
        """The run folders of the episodes recorded so far (``record_to``)."""
        return list(self.recorder.episodes) if self.recorder is not None else []

    # --- episodes ---------------------------------------------------------------------
    def _build(self, seed: int) -> None:
        from concic.run.runner import build_loop

        self.episode_scenario = dataclasses.replace(self.scenario, seed=int(seed))
        self.loop, self.run = build_loop(self.episode_scenario, plant=self.plant)

    def reset(self, seed: int) -> np.ndarray:
        """A new episode whose sensor noise is drawn from ``seed``."""
        self._build(seed)
        self.loop.reset()
        if self.recorder is not None:  # after the reset: a refused reset writes nothing
            self.recorder.start(self.episode_scenario, self.loop, self.run)
        self.last_observation = self._vector(self.loop.observation)
        return self.last_observation

    def command(self, action: np.ndarray) -> SteerCommand:
        a = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        if a.shape != (self.action_size,):
            raise InputError("action", "shape", f"must be ({self.action_size},), got {a.shape}")
        if not np.all(np.isfinite(a)):  # a NaN would reach the plant and read as divergence
            raise InputError("action", "value", f"must be finite numbers, got {a.tolist()}")
        lim = self.vehicle.max_steer_rad
        rear = float(a[1]) * lim if self.rear else 0.0
        if self.speed_command:
            speed = 0.5 * (float(a[-1]) + 1.0) * self.vehicle.max_speed_mps
        else:
            speed = self.loop.observation.speed_ref_mps
        front = float(a[0]) * lim + self.steer_offset_rad
        return SteerCommand(front, rear, speed_mps=speed)

    def step(self, action: np.ndarray | None) -> tuple[np.ndarray, float, bool, bool, dict]:
        """(observation, reward, terminated, truncated, info); None: the scenario's controller."""
        command = self.loop.controller_command() if action is None else self.command(action)
        info: dict[str, Any] = {"time_s": self.loop.time_s}
        try:
            result = self.loop.step(command)
        except SimulationError as err:
            info["diverged"] = f"at t = {err.time_s:.4f} s: {err.reason}"
            reward = -self._penalty_bound()
            if self.recorder is not None:
                self.recorder.add_reward(err.time_s, reward)
                self.recorder.finish("diverged", info["diverged"])
            return self.last_observation, reward, True, False, info
        errors = result.errors
        lim = self.vehicle.max_steer_rad
        front = command.front_steer_rad - self.steer_offset_rad
        effort = (front / lim) ** 2 + (command.rear_steer_rad / lim) ** 2
        w = self.weights
        reward = -(
            w.offset * errors.offset_m**2
            + w.heading * errors.heading_error_rad**2
            + w.steer * effort
        )
        self.last_observation = self._vector(result.observation)
        t = result.observation.time_s
        info.update(time_s=t, stop_reason=result.stop_reason)
        if self.last_clipped:
            info["clipped"] = dict(self.last_clipped)
        if self.recorder is not None:
            self.recorder.add_reward(t, float(reward))
            if result.done:
                from concic.run.runner import end_status

                self.recorder.finish(*end_status(self.loop))
        return self.last_observation, float(reward), result.terminated, result.truncated, info

    def close(self) -> None:
        """Close an episode still being recorded (its summary says it was cut short)."""
        if self.recorder is not None:
            self.recorder.close()

    def _penalty_bound(self) -> float:
        """The reward of a diverged step: the worst a step on the path can score."""
        w = self.weights
        return w.offset * self.max_offset_m**2 + w.heading * math.pi**2 + 2.0 * w.steer

    def policy_action(self) -> np.ndarray:
        """The scenario's controller's command as an action (for baselines and examples)."""
        cmd = self.loop.controller_command()
        lim = self.vehicle.max_steer_rad
        a = [(cmd.front_steer_rad - self.steer_offset_rad) / lim]
        if self.rear:
            a.append(cmd.rear_steer_rad / lim)
        if self.speed_command:
            speed = cmd.speed_mps if cmd.speed_mps is not None else 0.0
            a.append(2.0 * speed / self.vehicle.max_speed_mps - 1.0)
        return np.clip(np.array(a), -1.0, 1.0)

    def _vector(self, obs: Any) -> np.ndarray:
        st, e = obs.state, obs.errors
        head = [
            e.offset_m,
            wrap_angle(e.heading_error_rad),  # a biased, noisy measurement may pass pi
            st.forward_speed_mps,
            st.lateral_speed_mps,
            st.yaw_rate_radps,
            st.front_steer_rad,
            st.rear_steer_rad,
        ]
        raw = np.array(head + [p.curvature_per_m for p in obs.preview], dtype=float)
        vec = np.clip(raw, -self._high, self._high)
        beyond = np.flatnonzero(vec != raw)
        self.last_clipped = {self.observation_names[i]: float(raw[i]) for i in beyond}
        return vec


def _with_max_offset(scenario: Scenario, max_offset_m: float) -> Scenario:
    sim = dataclasses.replace(scenario.simulation, max_offset_m=max_offset_m)
    return dataclasses.replace(scenario, simulation=sim)
