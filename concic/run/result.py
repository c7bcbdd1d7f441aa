"""The result of one run: arrays at physics and control rate, its status and summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from concic.run.scenario import Scenario
from concic.run.series import flatten, series_blocks
from concic.vehicles import Layout

STATUSES = ("completed", "left_path", "implausible", "diverged", "error", "timeout", "interrupted")
"""completed / left_path: results; implausible: finished outside the models' physics (a wheel
lifted off, grip or tip-over exceeded: ``concic.run.monitors``); diverged: the simulation
became non-finite or unstable; error: an exception in a controller, plant or the run's own
writing (traceback in the run folder); timeout: stopped at a wall-time limit; interrupted:
SIGINT / SIGTERM."""

FAILED_STATUSES = ("diverged", "error", "timeout")
"""Runs whose metrics are null: what they computed before failing is not a result."""


@dataclass
class RunResult:
    """One run as arrays. Physics-rate arrays have one row per physics step, row 0 at t = 0.

    ``signals`` columns are ``signal_names`` (the plant's buffer layout);
    ``offset_m`` etc. are the true errors at physics rate; ``control_*`` are
    at control rate (commands and what the controller measured).
    """

    scenario: Scenario
    status: str
    reason: str
    end_time_s: float
    time_s: np.ndarray
    signals: np.ndarray
    signal_names: tuple[str, ...]
    wheel_names: tuple[str, ...]
    s_m: np.ndarray
    offset_m: np.ndarray
    heading_error_rad: np.ndarray
    curvature_per_m: np.ndarray
    front_steer_cmd_rad: np.ndarray  # held command at physics rate (zero-order hold)
    rear_steer_cmd_rad: np.ndarray
    speed_cmd_mps: np.ndarray
    control_time_s: np.ndarray
    measured_offset_m: np.ndarray
    measured_heading_error_rad: np.ndarray
    speed_ref_mps: np.ndarray
    wheel_speed_cmd_radps: np.ndarray  # (n_control, 2) left, right; NaN for steered layouts
    path_xy: np.ndarray
    path_length_m: float
    path_closed: bool
    travelled_m: float
    wall_time_s: float
    steps_per_control: int = 1  # physics steps per control step (the plant's)
    # why the control steps ran in Python (None: in compiled blocks, concic.run.compiled_loop)
    python_steps_reason: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    run_dir: Path | None = None
    traceback_text: str | None = None  # an ``error`` run's traceback
    plausibility: list[Any] = field(default_factory=list)  # monitors' Findings

    def signal(self, name: str) -> np.ndarray:
        return self.signals[:, self.signal_names.index(name)]

    def series(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """What the recording holds under ``series/``: ``{entity: (time_s, values)}``."""
        m = len(self.control_time_s)
        n_sub = self.steps_per_control
        at_control = np.arange(m) * n_sub  # the physics row of each control instant
        held = np.minimum(at_control + 1, len(self.time_s) - 1)  # first row of each hold
        blocks = series_blocks(
            self.time_s,
            self.control_time_s,
            self.signals,
            self.signal_names,
            errors=(self.offset_m, self.heading_error_rad),
            control=(
                self.measured_offset_m,
                self.measured_heading_error_rad,
                self.speed_ref_mps,
                self.front_steer_cmd_rad[held],
                self.rear_steer_cmd_rad[held],
                self.speed_cmd_mps[held],
                self.s_m[at_control],
                self.curvature_per_m[at_control],
            ),
            wheel_commands=self.wheel_speed_cmd_radps if self._wheel_commanded() else None,
        )
        return flatten(blocks)

    def _wheel_commanded(self) -> bool:
        return self.scenario.vehicle.layout is Layout.DIFFDRIVE
