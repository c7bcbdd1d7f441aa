"""The recording's series layout: which run array goes to which entity and channel.

An entity is one row of scalars per time (all its channels at one rate). The
layout is written once, as blocks (``series_blocks``: ``{entity: (time_s,
values (rows, channels), channel names)}``), which is what the recorder sends;
``flatten(series_blocks(...))`` is the same layout one channel at a time, as ``read_series``
gives it back.
"""

from __future__ import annotations

import functools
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

# (time_s (rows,), values (rows, channels), channel names)
SeriesBlock = tuple[np.ndarray, np.ndarray, tuple[str, ...]]


def series_blocks(
    t: np.ndarray,
    tc: np.ndarray,
    signals: np.ndarray,
    names: Sequence[str],
    *,
    errors: tuple[np.ndarray, ...],
    control: tuple[np.ndarray, ...],
    wheel_commands: np.ndarray | None = None,
) -> dict[str, SeriesBlock]:
    """The recording's series by entity: physics-rate ones at ``t``, control-rate ones at
    ``tc``.

    What changes only at control instants (commands, held between them; the
    measured errors; the path point) is recorded at the control rate: the same
    information in a tenth of the rows. The plant signals' blocks are column
    slices of ``signals`` (views where an entity's signals are adjacent).
    """
    offset, heading = errors
    meas_off, meas_head, v_ref, front_cmd, rear_cmd, speed_cmd, s_m, kappa = control

    def block(*columns):
        return np.column_stack(columns) if len(columns) > 1 else np.reshape(columns[0], (-1, 1))

    out = {
        "errors": (t, block(offset, heading), ("offset_m", "heading_error_rad")),
        # the plot's unit
        "errors/heading": (t, block(np.degrees(heading)), ("heading_error_deg",)),
        "errors/measured": (tc, block(meas_off, meas_head), ("offset_m", "heading_error_rad")),
        "path": (tc, block(s_m, kappa), ("s_m", "curvature_per_m")),
        "steering/command": (tc, block(front_cmd, rear_cmd), ("front_rad", "rear_rad")),
        "speed/command": (tc, block(speed_cmd), ("speed_mps",)),
        "speed/reference": (tc, block(v_ref), ("speed_mps",)),
    }
    if wheel_commands is not None:  # differential drive steers by its wheel speeds
        out["steering/wheel_command"] = (
            tc,
            np.asarray(wheel_commands)[:, :2],
            ("left_radps", "right_radps"),
        )
    out.update(signal_blocks(t, signals, names))
    return out


def signal_blocks(
    t: np.ndarray, signals: np.ndarray, names: Sequence[str]
) -> dict[str, SeriesBlock]:
    """The plant signals' blocks (the recording's ``body/``, ``speed/``, ``steering/``,
    ``tyres/`` entities), each a column slice of ``signals``."""
    return {
        entity: (t, signals[:, columns], channels)
        for entity, columns, channels in _signal_layout(tuple(names))
    }


@functools.lru_cache(maxsize=64)
def _signal_layout(names: tuple[str, ...]) -> tuple[tuple[str, object, tuple[str, ...]], ...]:
    """(entity, columns of the signal array, channel names) per entity, in the order the
    signals first name them; columns is a slice where they are adjacent (a view, no gather)."""
    groups: dict[str, tuple[list[int], list[str]]] = {}
    for i, name in enumerate(names):
        # per-wheel channels are "<signal>/<wheel>": one entity per signal, a channel per wheel
        key = _SIGNAL_SERIES.get(name, f"tyres/{name}" if "/" in name else f"body/other/{name}")
        entity, _, channel = key.rpartition("/")
        columns, channels = groups.setdefault(entity, ([], []))
        columns.append(i)
        channels.append(channel)
    layout = []
    for entity, (columns, channels) in groups.items():
        adjacent = columns == list(range(columns[0], columns[0] + len(columns)))
        index = slice(columns[0], columns[-1] + 1) if adjacent else np.array(columns)
        layout.append((entity, index, tuple(channels)))
    return tuple(layout)


def flatten(blocks: dict[str, SeriesBlock]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{"<entity>/<channel>": (time_s, values)}``: the blocks one channel at a time."""
    return {
        f"{entity}/{channel}": (times, values[:, j])
        for entity, (times, values, channels) in blocks.items()
        for j, channel in enumerate(channels)
    }


def signal_series(
    t: np.ndarray, signals: np.ndarray, names: Sequence[str]
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The plant signals' series (the recording's ``body/``, ``speed/``, ``steering/``, ...)."""
    return flatten(signal_blocks(t, signals, names))
