"""The scenario in MuJoCo's own (passive) viewer, stepped by concic's loop in real time.

MuJoCo's ``launch`` viewer steps the model itself and so knows nothing of the tyre
forces, which live in concic's step loop: the scene slides on frictionless contacts.
Here the runner's closed loop steps the plant (tyre forces, controller, speed
loop, disturbances) and, after every control step, the passive viewer is synced,
the tyre forces are drawn into its user scene as arrows, and the loop waits for
the wall clock. Keys: space pauses, the right arrow steps one control step while
paused, N and M push the vehicle sideways (a lateral force pulse, left / right).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from concic.core.types import VehicleState

NUDGE_S = 0.3  # length of a nudge pulse (simulated seconds)
NUDGE_G = 0.25  # its lateral force, in vehicle weights
ARROW_N_PER_M = 30.0  # tyre force arrows: newtons per metre (as in the rerun recording)
KEY_SPACE, KEY_RIGHT, KEY_N, KEY_M = 32, 262, 78, 77  # GLFW key codes


class NudgedPlant:
    """A plant whose disturbance also carries the user's nudges, and that keeps its last
    state (the tyre forces to draw)."""

    def __init__(self, plant: Any) -> None:
        self._plant = plant
        self.state: VehicleState | None = None
        self.nudge_until_s = -math.inf
        self.nudge_n = 0.0
        self._disturbance = (0.0, 0.0)  # the scenario's, as the loop last set it

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def nudge(self, direction: float, weight_n: float) -> None:
        self.nudge_n = math.copysign(NUDGE_G * weight_n, direction)
        self.nudge_until_s = self._plant.time_s + NUDGE_S

    def set_disturbance(self, lateral_force_n: float = 0.0, yaw_moment_nm: float = 0.0) -> None:
        self._disturbance = (float(lateral_force_n), float(yaw_moment_nm))

    def _apply_disturbance(self) -> None:
        # every step, since the loop sets the scenario's disturbance only when it has one
        force, moment = self._disturbance
        extra = self.nudge_n if self._plant.time_s < self.nudge_until_s else 0.0
        self._plant.set_disturbance(force + extra, moment)

    def reset(self, *args: Any, **kwargs: Any) -> VehicleState:
        self.state = self._plant.reset(*args, **kwargs)
        return self.state

    def step(self, *args: Any, **kwargs: Any) -> VehicleState:
        self._apply_disturbance()
        self.state = self._plant.step(*args, **kwargs)
        return self.state


def tyre_force_arrows(plant: Any, state: VehicleState) -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, end) in world coordinates of each wheel's lateral tyre force arrow: from the
    contact (under the wheel centre) along the wheel's lateral axis l = z x h, where the
    rolling direction h = a x z comes from the wheel's spin axis a (its body's y axis)."""
    arrows = []
    data = plant.data
    for wd, force in zip(plant.designs, state.lateral_force_n, strict=True):
        body = plant.model.body(wd.parts.wheel_body).id
        axle = data.xmat[body].reshape(3, 3)[:, 1]
        roll = np.array([axle[1], -axle[0], 0.0])
        norm = np.linalg.norm(roll)
        if norm < 1e-9:
            continue
        lateral = np.array([-roll[1], roll[0], 0.0]) / norm
        contact = data.xpos[body] - np.array([0.0, 0.0, wd.spec.radius_m - 0.01])
        arrows.append((contact, contact + lateral * (force / ARROW_N_PER_M)))
    return arrows


def draw_arrows(scene: Any, arrows: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Replace the user scene's geoms with the arrows (red, 12 mm wide)."""
    import mujoco

    scene.ngeom = 0
    for start, end in arrows[: scene.maxgeom]:
        if np.linalg.norm(end - start) < 1e-4:
            continue
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            geom,
            mujoco.mjtGeom.mjGEOM_ARROW,
            np.zeros(3),
            np.zeros(3),
            np.eye(3).ravel(),
            np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32),
        )
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.012, start, end)
        scene.ngeom += 1


def view_scenario(scenario: Any, plant: Any) -> Any:
    """Run ``scenario`` on the MuJoCo ``plant`` in MuJoCo's passive viewer, in real time.
    Returns the run's result (status ``interrupted`` when the window is closed early)."""
    import mujoco.viewer

    from concic.run.runner import simulate

    nudged = NudgedPlant(plant)
    keys = {"paused": False, "steps": 0}
    weight_n = scenario.vehicle.weight_n

    def on_key(code: int) -> None:
        if code == KEY_SPACE:
            keys["paused"] = not keys["paused"]
        elif code == KEY_RIGHT:
            keys["steps"] += 1
        elif code in (KEY_N, KEY_M):
            nudged.nudge(1.0 if code == KEY_N else -1.0, weight_n)

    with mujoco.viewer.launch_passive(plant.model, plant.data, key_callback=on_key) as viewer:
        clock = {"wall0": time.perf_counter(), "t0": 0.0}

        def after_control_step(t_s: float) -> None:
            if not viewer.is_running():
                raise KeyboardInterrupt  # the window was closed: end the run there
            with viewer.lock():
                if nudged.state is not None:
                    draw_arrows(viewer.user_scn, tyre_force_arrows(plant, nudged.state))
            viewer.sync()
            while keys["paused"] and keys["steps"] == 0 and viewer.is_running():
                time.sleep(0.02)
                viewer.sync()
                clock["wall0"], clock["t0"] = time.perf_counter(), t_s
            if keys["steps"]:
                keys["steps"] -= 1
                clock["wall0"], clock["t0"] = time.perf_counter(), t_s
            ahead = (t_s - clock["t0"]) - (time.perf_counter() - clock["wall0"])
            if ahead > 0:
                time.sleep(ahead)

        return simulate(scenario, plant=nudged, on_control_step=after_control_step)
