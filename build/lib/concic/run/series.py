"""The recording's series layout: which run array goes to which entity and channel."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# plant signal -> series name; the parent path is the recording entity (one row of scalars
# per time, all channels of an entity at one rate), the leaf the channel's name
_SIGNAL_SERIES = {
    "x_m": "body/pose/x_m",
    "y_m": "body/pose/y_m",
    "yaw_rad": "body/pose/yaw_rad",
    "forward_speed_mps": "speed/forward_mps",
    "lateral_speed_mps": "speed/lateral_mps",
    "yaw_rate_radps": "body/motion/yaw_rate_radps",
    "lateral_accel_mps2": "body/motion/lateral_accel_mps2",
    "roll_rad": "body/roll/roll_rad",
    "roll_rate_radps": "body/roll/roll_rate_radps",
    "front_steer_rad": "steering/front_rad",
    "rear_steer_rad": "steering/rear_rad",
}


def series_columns(
    t: np.ndarray,
    tc: np.ndarray,
    signals: np.ndarray,
    names: Sequence[str],
    *,
    errors: tuple[np.ndarray, ...],
    control: tuple[np.ndarray, ...],
    wheel_commands: np.ndarray | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The recording's series: physics-rate ones at ``t``, control-rate ones at ``tc``.

    Keys are ``<entity>/<channel>``; the channels of one entity share one time
    base, so the recorder sends each entity as one row of scalars per time.
    What changes only at control instants (commands, held between them; the
    measured errors; the path point) is recorded at the control rate: the same
    information in a tenth of the rows.
    """
    offset, heading = errors
    meas_off, meas_head, v_ref, front_cmd, rear_cmd, speed_cmd, s_m, kappa = control
    out = {
        "errors/offset_m": (t, offset),
        "errors/heading_error_rad": (t, heading),
        "errors/measured/offset_m": (tc, meas_off),
        "errors/measured/heading_error_rad": (tc, meas_head),
        "path/s_m": (tc, s_m),
        "path/curvature_per_m": (tc, kappa),
        "steering/command/front_rad": (tc, front_cmd),
        "steering/command/rear_rad": (tc, rear_cmd),
        "speed/command/speed_mps": (tc, speed_cmd),
        "speed/reference/speed_mps": (tc, v_ref),
    }
    if wheel_commands is not None:  # differential drive steers by its wheel speeds
        out["steering/wheel_command/left_radps"] = (tc, wheel_commands[:, 0])
        out["steering/wheel_command/right_radps"] = (tc, wheel_commands[:, 1])
    for i, name in enumerate(names):
        # per-wheel channels are "<signal>/<wheel>": one entity per signal, a channel per wheel
        key = _SIGNAL_SERIES.get(name, f"tyres/{name}" if "/" in name else f"body/other/{name}")
        out[key] = (t, signals[:, i])
    return out
