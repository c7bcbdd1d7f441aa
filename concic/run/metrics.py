"""Metrics of a finished run: error statistics, settling, effort, progress; the summary."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from concic.io.provenance import git_revision
from concic.run.result import FAILED_STATUSES

if TYPE_CHECKING:
    from concic.run.result import RunResult

SETTLE_BAND_M = 0.02


def travelled_m(s: np.ndarray, path: Any) -> float:
    """Arc length progressed, counting laps of a closed path."""
    if len(s) < 2:
        return 0.0
    ds = np.diff(s)
    if path.closed:
        ds = np.remainder(ds + 0.5 * path.length_m, path.length_m) - 0.5 * path.length_m
    return float(np.sum(ds))


def settling_time_s(t: np.ndarray, e: np.ndarray, band: float = SETTLE_BAND_M) -> float | None:
    """First time after which |e| stays within ``band`` to the end; None if it never does."""
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == len(e) - 1:
        return None
    return float(t[last + 1])


def wheel_speed_effort(
    control_time_s: np.ndarray, wheel_cmd_radps: np.ndarray, end_time_s: float
) -> float:
    """Steering effort of a differential drive: integral of (omega_R - omega_L)^2 dt (rad^2/s).

    The wheel-speed difference is what turns a differential drive (yaw rate
    r (omega_R - omega_L) / (2 d)), as the steering angle turns a steered
    vehicle, so this is the counterpart of the integral of delta^2. The
    commands are held between control instants (zero-order hold), so the
    integral is a sum over the holds; the last one lasts to the run's end.
    """
    if len(control_time_s) == 0:
        return 0.0
    diff = wheel_cmd_radps[:, 1] - wheel_cmd_radps[:, 0]
    ends = np.append(control_time_s[1:], max(end_time_s, float(control_time_s[-1])))
    return float(np.sum(diff**2 * (ends - control_time_s)))


def time_decimals(dt_s: float) -> int:
    """Fewest decimals that write the step ``dt_s`` exactly (0.001 -> 3, 0.0025 -> 4)."""
    for d in range(13):
        if abs(round(dt_s, d) - dt_s) <= 1e-12 * max(1.0, dt_s):
            return d
    return 12


TRACKING_METRICS = (
    "rms_offset_m",
    "max_abs_offset_m",
    "rms_heading_error_rad",
    "max_abs_heading_error_rad",
    "settling_time_2cm_s",
    "overshoot_m",
    "integral_steer_sq_rad2s",
    "integral_wheel_speed_diff_sq_rad2ps",
    "max_abs_lateral_accel_mps2",
)
"""A run's tracking metrics in its summary: null when the run failed (FAILED_STATUSES)."""


def summarize(result: RunResult, revision: str | bool | None = False) -> dict[str, Any]:
    """The run's summary (summary.json): status, error metrics, effort, provenance.

    ``revision`` is the git revision when the caller has it (False: look it up).
    """
    import concic

    t = result.time_s
    e = result.offset_m
    th = result.heading_error_rad
    e0 = float(e[0]) if len(e) else 0.0
    steer_effort, wheel_effort = None, None
    if result._wheel_commanded():
        wheel_effort = wheel_speed_effort(
            result.control_time_s, result.wheel_speed_cmd_radps, float(t[-1]) if len(t) else 0.0
        )
    else:  # a differential drive has no steering angle: its effort is not 0 but n/a
        steer_sq = np.zeros_like(t)
        for name in ("front_steer_rad", "rear_steer_rad"):
            if name in result.signal_names:
                steer_sq = steer_sq + result.signal(name) ** 2
        steer_effort = float(np.trapezoid(steer_sq, t)) if len(t) > 1 else 0.0
    overshoot = None
    if abs(e0) > 1e-9:
        overshoot = float(max(0.0, np.max(-np.sign(e0) * e)))
    completion = result.travelled_m / result.path_length_m if result.path_length_m > 0 else 0.0
    if not result.path_closed:
        completion = min(1.0, max(0.0, completion))
    sim_time = float(t[-1]) if len(t) else 0.0
    # the run's times are whole physics steps; rounding to the step's decimals drops the
    # float noise of k * dt (22.990000000000002) from the summary, not from the arrays
    decimals = time_decimals(result.scenario.simulation.physics_dt_s)
    settling = settling_time_s(t, e)
    summary = {
        "scenario": result.scenario.name,
        "status": result.status,
        "reason": result.reason,
        "end_time_s": round(sim_time, decimals),
        "plant": result.scenario.plant,
        "controller": result.scenario.controller.name,
        "vehicle": result.scenario.vehicle.name,
        "rms_offset_m": float(np.sqrt(np.mean(e**2))),
        "max_abs_offset_m": float(np.max(np.abs(e))),
        "rms_heading_error_rad": float(np.sqrt(np.mean(th**2))),
        "max_abs_heading_error_rad": float(np.max(np.abs(th))),
        "settling_time_2cm_s": None if settling is None else round(settling, decimals),
        "overshoot_m": overshoot,
        "integral_steer_sq_rad2s": steer_effort,
        "integral_wheel_speed_diff_sq_rad2ps": wheel_effort,
        "max_abs_lateral_accel_mps2": float(np.max(np.abs(result.signal("lateral_accel_mps2")))),
        "path_completion": float(completion),
        "wall_time_s": result.wall_time_s,
        "real_time_factor": sim_time / result.wall_time_s if result.wall_time_s > 0 else None,
        "compiled_steps": result.python_steps_reason is None,
        "python_steps_reason": result.python_steps_reason,
        "seed": result.scenario.seed,
        "concic_version": concic.__version__,
        "git_revision": git_revision() if revision is False else revision,
        "plausibility": [f.to_dict() for f in result.plausibility],
    }
    if result.status in FAILED_STATUSES:
        # what a failed run computed before failing is not a tracking result: null, never 0
        for key in TRACKING_METRICS:
            summary[key] = None
    return summary
