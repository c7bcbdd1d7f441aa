"""Plausibility monitors: where a run left the physics its models are valid for.

A simulation can finish without diverging and still mean nothing: a wheel that carries no
load (lift-off), a lateral acceleration above what the tyres' friction allows (mu g, which a
linear tyre never enforces), or a body rolled past the static tip-over angle. Each monitor
scans the run's physics-rate signals and reports its first violation with the time, the value
and the limit; the runner then marks the run ``implausible`` (README: statuses). Pure
functions of the arrays, so a recording can be checked the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from concic.core.units import GRAVITY_MPS2
from concic.vehicles import Vehicle

GRIP_MARGIN = 1.02
"""|a_y| may exceed mu g by 2 % before it counts: the roll and load-transfer terms of a
saturated tyre set's steady turn sit within about that of mu g."""


@dataclass(frozen=True)
class Finding:
    """The first violation of one monitor."""

    monitor: str  # "wheel_lift_off" | "grip_exceeded" | "tip_over"
    time_s: float
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict[str, object]:
        return {
            "monitor": self.monitor,
            "time_s": self.time_s,
            "value": self.value,
            "limit": self.limit,
            "message": self.message,
        }


def tip_over_angle_rad(vehicle: Vehicle) -> float:
    """Static tip-over angle: the roll at which the CG stands over the outer wheels' line."""
    return math.atan2(vehicle.half_track_m, vehicle.cg_height_m)


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def check_plausibility(
    time_s: np.ndarray, signals: np.ndarray, names: tuple[str, ...], vehicle: Vehicle
) -> list[Finding]:
    """Every monitor's first violation in the run, earliest first (empty: plausible)."""
    col = {n: i for i, n in enumerate(names)}
    found: list[Finding] = []

    loads = [i for n, i in col.items() if n.startswith("wheel_load_n/")]
    if loads:
        block = signals[:, loads]
        k = _first(np.any(block <= 0.0, axis=1))
        if k is not None:
            wheel = names[loads[int(np.argmin(block[k]))]].split("/", 1)[1]
            found.append(
                Finding(
                    "wheel_lift_off",
                    float(time_s[k]),
                    float(np.min(block[k])),
                    0.0,
                    f"wheel {wheel} lifted off (normal load {np.min(block[k]):.3g} N) at "
                    f"t = {time_s[k]:.3f} s",
                )
            )

    if "lateral_accel_mps2" in col:
        a_y = np.abs(signals[:, col["lateral_accel_mps2"]])
        limit = vehicle.tyre_friction_coefficient * GRAVITY_MPS2
        k = _first(a_y > GRIP_MARGIN * limit)
        if k is not None:
            found.append(
                Finding(
                    "grip_exceeded",
                    float(time_s[k]),
                    float(a_y[k]),
                    limit,
                    f"|a_y| {a_y[k]:.3g} m/s^2 exceeds the tyres' grip mu g = {limit:.3g} m/s^2 "
                    f"at t = {time_s[k]:.3f} s (the tyre model's forces are not bounded by it)",
                )
            )

    if "roll_rad" in col:
        roll = np.abs(signals[:, col["roll_rad"]])
        limit = tip_over_angle_rad(vehicle)
        k = _first(roll >= limit)
        if k is not None:
            found.append(
                Finding(
                    "tip_over",
                    float(time_s[k]),
                    float(roll[k]),
                    limit,
                    f"roll {math.degrees(roll[k]):.3g} deg passed the tip-over angle "
                    f"{math.degrees(limit):.3g} deg at t = {time_s[k]:.3f} s",
                )
            )
    return sorted(found, key=lambda f: f.time_s)
