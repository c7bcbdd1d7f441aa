"""Curvature-based speed regulation (announced in sections 2.3-2.4 for the lost chapter 9).

The surviving text only says the speed is adjusted "according to variations in the path
curvature" for "sharper curved trajectories"; the law below is concic's own.

The speed is held to what a lateral-acceleration bound allows on the
previewed path:

    v_lim(s) = sqrt(a_lat,max / |kappa(s)|)
    v_target(s) = clamp(min over d in [0, preview] of v_lim(s + d), v_min, v_max)

and the commanded speed follows v_target at no more than the acceleration
and deceleration bounds. With ``max_decel_mps2`` given to
``curvature_speed_limit``, each previewed point also allows for the braking
distance to it, min over d of sqrt(v_lim(s + d)^2 + 2 a_dec d): a vehicle
that brakes at a_dec then reaches the curve at v_lim whenever the preview
covers the braking distance (v_max^2 - v_lim^2) / (2 a_dec). A speed loop
trails a ramp of the command by some lag t_lag, so the vehicle covers
V t_lag more before it follows: ``reaction_m`` = V t_lag is taken off each
distance, min over d of sqrt(v_lim(s + d)^2 + 2 a_dec max(d - V t_lag, 0)),
as a stopping distance adds the reaction distance to the braking one.

``curvature_speed_limit`` and ``RateLimiter`` are the one implementation:
the scenario runner's curvature speed reference and the composable
``SpeedRegulatedController`` (any steering controller inside, named like a
scenario names a controller) both use them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from concic.controllers.base import Params, fit_check, param
from concic.core.errors import InputError
from concic.core.types import Command, Observation, SteerCommand
from concic.paths.base import Path
from concic.vehicles import Vehicle

# jerk bound of the curvature speed reference's S-curve (concic.run.inputs.SpeedReference and
# SpeedRegulatedController share it)
SPEED_REF_MAX_JERK_MPS3 = 0.1


def curvature_speed_limit(
    path: Path,
    s_m: float,
    *,
    preview_m: float,
    max_speed_mps: float,
    max_lateral_accel_mps2: float,
    min_speed_mps: float = 0.0,
    max_decel_mps2: float | None = None,
    reaction_m: float = 0.0,
    max_jerk_mps3: float | None = None,
) -> float:
    """The speed the lateral-acceleration bound allows at s, looking preview_m ahead.

    Curvature is linear between the path's nodes, so the largest |kappa| of
    the window sits on a node or an end of the window: those are the points
    looked at (the braking-aware minimum is then exact to a node spacing).
    With ``max_jerk_mps3`` as well, braking is planned as the jerk-limited
    S-curve ``RateLimiter`` follows (see ``s_curve_braking_distance_m``).
    """
    d = preview_window_points(path, s_m, preview_m)
    kappa = np.abs(np.array([path.curvature(s_m + float(x)) for x in d]))
    curved = kappa > 1e-9
    if not np.any(curved):
        return max(min_speed_mps, max_speed_mps)
    v_sq = max_lateral_accel_mps2 / kappa[curved]
    if max_decel_mps2 is not None:
        room = np.maximum(d[curved] - reaction_m, 0.0)
        if max_jerk_mps3 is None:
            v_sq = v_sq + 2.0 * max_decel_mps2 * room
        else:
            v_sq = (
                s_curve_braking_speed_mps(
                    np.sqrt(v_sq), room, max_decel_mps2, max_jerk_mps3, max_speed_mps
                )
                ** 2
            )
    return max(min_speed_mps, min(max_speed_mps, math.sqrt(float(np.min(v_sq)))))


def s_curve_braking_distance_m(
    v_mps: np.ndarray, v_end_mps: np.ndarray, max_decel_mps2: float, max_jerk_mps3: float
) -> np.ndarray:
    """Distance to slow from v to v_end from zero deceleration back to zero, jerk <= j,
    deceleration <= a: over dv = v - v_end it takes T = 2 sqrt(dv / j) (a triangle, when
    dv <= a^2 / j) or dv / a + a / j (a trapezoid). Both deceleration profiles are symmetric
    in time, so the speed is point-symmetric about the midpoint and the mean speed is
    (v + v_end) / 2: the distance is (v + v_end) T / 2."""
    dv = np.maximum(v_mps - v_end_mps, 0.0)
    a, j = max_decel_mps2, max_jerk_mps3
    duration = np.where(dv <= a * a / j, 2.0 * np.sqrt(dv / j), dv / a + a / j)
    return 0.5 * (v_mps + v_end_mps) * duration


def s_curve_braking_speed_mps(
    v_end_mps: np.ndarray,
    room_m: np.ndarray,
    max_decel_mps2: float,
    max_jerk_mps3: float,
    max_speed_mps: float,
) -> np.ndarray:
    """The highest speed (capped at max_speed_mps) whose S-curve braking distance to v_end is
    within room_m: the distance grows with the speed, so bisection (60 halvings: to 1e-18 of
    the bracket)."""
    lo = np.asarray(v_end_mps, dtype=float)
    hi = np.maximum(lo, max_speed_mps)
    fits = s_curve_braking_distance_m(hi, lo, max_decel_mps2, max_jerk_mps3) <= room_m
    low = lo.copy()
    high = hi.copy()
    for _ in range(60):
        mid = 0.5 * (low + high)
        ok = s_curve_braking_distance_m(mid, lo, max_decel_mps2, max_jerk_mps3) <= room_m
        low = np.where(ok, mid, low)
        high = np.where(ok, high, mid)
    return np.where(fits, hi, low)


def preview_window_points(path: Path, s_m: float, preview_m: float) -> np.ndarray:
    """Distances ahead of s (0 and preview_m included) of every path node within the window."""
    offsets = path.s_m - s_m
    if path.closed:
        length = path.length_m
        offsets = np.remainder(offsets, length)
        laps = int(preview_m // length) + 1
        offsets = np.concatenate([offsets + k * length for k in range(laps)])
    inside = offsets[(offsets > 0.0) & (offsets < preview_m)]
    return np.unique(np.concatenate([[0.0, preview_m], inside]))


class RateLimiter:
    """Follows a target at bounded rates; starts at the first value it is given.

    Without ``max_jerk_mps3`` the value moves toward the target by at most
    the acceleration (or deceleration) bound times dt: a ramp with corners.
    With it, the value's acceleration is itself rate-limited (an S-curve):
    the acceleration moves by at most jerk * dt a step toward

        a_des = sign(e) sqrt(2 j |e|),  e = target - value,

    plus the target's own rate over the last step, clamped to the bounds.
    sqrt(2 j |e|) is the acceleration that the jerk bound can still bring to
    zero in exactly the speed left to go (the speed gained while a falls
    from a to 0 at j is a^2 / (2 j)), so the value arrives at a still target
    without passing it. The target's rate is added because without it a
    target moving at rate r is trailed by r^2 / (2 j): 3 % of the speed at
    the end of the tightening spiral (r = 0.08 m/s^2, j = 0.1 m/s^3), above
    the lateral-acceleration limit the target stands for.
    """

    def __init__(
        self, max_accel_mps2: float, max_decel_mps2: float, max_jerk_mps3: float | None = None
    ) -> None:
        if max_jerk_mps3 is not None and not max_jerk_mps3 > 0.0:
            raise InputError("RateLimiter", "max_jerk_mps3", f"must be > 0, got {max_jerk_mps3}")
        self.max_accel_mps2 = max_accel_mps2
        self.max_decel_mps2 = max_decel_mps2
        self.max_jerk_mps3 = max_jerk_mps3
        self.value: float | None = None
        self.rate: float = 0.0  # the value's rate over the last step (m/s^2 for a speed)
        self._last_target: float | None = None

    def reset(self, value: float | None = None, rate: float = 0.0) -> None:
        self.value = value
        self.rate = rate
        self._last_target = None

    def __call__(self, target: float, dt_s: float) -> float:
        last_target, self._last_target = self._last_target, target
        if self.value is None:
            self.value = target
            self.rate = 0.0
            return target
        if dt_s <= 0.0:
            return self.value
        error = target - self.value
        if self.max_jerk_mps3 is None:
            dv = min(error, self.max_accel_mps2 * dt_s)
            dv = max(dv, -self.max_decel_mps2 * dt_s)
            self.rate = dv / dt_s
            self.value += dv
            return self.value
        jerk = self.max_jerk_mps3
        step = jerk * dt_s
        # seen from the target, which moved by `moving` dt into this step: the gap before it
        # and the rate relative to it (both as for a still target when it does not move)
        moving = 0.0 if last_target is None else (target - last_target) / dt_s
        gap = error - moving * dt_s
        # sampled form of sqrt(2 j |e|): the rate a with a dt + (a - j dt) dt + ... = |e|,
        # i.e. a^2 / (2 j) + a dt / 2 = |e|, so the held steps land on the target too
        wanted = -0.5 * step + math.sqrt(0.25 * step * step + 2.0 * jerk * abs(gap))
        wanted = math.copysign(wanted, gap) + moving
        wanted = min(max(wanted, -self.max_decel_mps2), self.max_accel_mps2)
        rate = self.rate + min(max(wanted - self.rate, -step), step)
        new = self.value + rate * dt_s
        before = self.value - (target if last_target is None else last_target)
        crossed = (new - target) * before <= 0.0
        if crossed and abs(self.rate - moving) <= step:
            # lands on the target this step moving with it within what the jerk bound can
            # take up in a step: stay on it (else the discrete sqrt law chatters by j dt^2)
            new, rate = target, moving
        self.value, self.rate = new, rate
        return self.value


@dataclass(frozen=True)
class SpeedRegulatedParams(Params):
    steering: str = field(
        default="stanley", metadata={"help": "steering controller: a registry name or module:Class"}
    )
    steering_params: Mapping[str, Any] = field(
        default_factory=dict, metadata={"help": "the steering controller's parameter table"}
    )
    max_speed_mps: float | None = param(
        None,
        "speed on straights (m/s); default: the scenario's speed reference",
        low=0.0,
        low_inclusive=False,
    )
    min_speed_mps: float = param(0.2, "lowest regulated speed (m/s)", low=0.0)
    max_lateral_accel_mps2: float = param(
        1.0, "lateral-acceleration bound V^2 |kappa| (m/s^2)", low=0.0, low_inclusive=False
    )
    max_accel_mps2: float = param(1.0, "acceleration bound (m/s^2)", low=0.0, low_inclusive=False)
    max_decel_mps2: float = param(2.0, "deceleration bound (m/s^2)", low=0.0, low_inclusive=False)
    max_jerk_mps3: float = param(
        SPEED_REF_MAX_JERK_MPS3,
        "bound on the speed command's rate of acceleration change (m/s^3): an S-curve, the "
        "runner's speed reference setting (see concic.run.inputs.SpeedReference for why)",
        low=0.0,
        low_inclusive=False,
    )
    preview_m: float = param(
        2.0,
        "how far ahead curvature is looked at (m); braking-aware, at least the jerk-limited "
        "braking distance from the top speed to min_speed_mps plus the reaction distance",
        low=0.0,
    )
    speed_lag_s: float = param(
        0.5,
        "how long the plant's speed loop trails a speed ramp (s); braking is planned to start "
        "V * speed_lag_s later (the analytic plants' loop, a double pole at -4 1/s: 2/4 s)",
        low=0.0,
    )
    braking_aware: bool = param(
        True, "allow for the braking distance to each previewed point (see module docstring)"
    )

    def __post_init__(self) -> None:
        source = f"controller parameters {type(self).__name__}"
        if not isinstance(self.steering, str) or not self.steering:
            raise InputError(
                source, "steering", f"must be a controller name, got {self.steering!r}"
            )
        if not isinstance(self.steering_params, Mapping):
            raise InputError(
                source, "steering_params", f"must be a table, got {self.steering_params!r}"
            )
        super().__post_init__()  # the numeric fields


class SpeedRegulatedController:
    """Any steering controller with its speed set by ``curvature_speed_limit``.

    The inner controller sees the regulated speed as its speed reference (so
    speed-scheduled gains follow it), and a ``SteerCommand``'s speed is set to
    it. The rate limiter starts from the measured forward speed at zero
    acceleration and is jerk-limited like the runner's ``SpeedReference``
    (``max_jerk_mps3``, by default its ``SPEED_REF_MAX_JERK_MPS3``): a ramp's
    corners would otherwise make the plants' speed loop overshoot the target.
    """

    Params = SpeedRegulatedParams
    name = "speed_regulated"

    def __init__(self, params: SpeedRegulatedParams | None = None) -> None:
        from concic.controllers import resolve_controller

        self.params = p = params or SpeedRegulatedParams()
        if p.steering == self.name:
            raise InputError(f"controller {self.name!r}", "params.steering", "cannot nest itself")
        try:
            self.inner = resolve_controller(p.steering, dict(p.steering_params))
        except InputError as err:
            field_name = err.field.removeprefix("params.")
            field_name = "steering" if field_name == "name" else f"steering_params.{field_name}"
            raise InputError(err.source, f"params.{field_name}", err.message) from None
        self._limiter = RateLimiter(p.max_accel_mps2, p.max_decel_mps2, p.max_jerk_mps3)
        self._last_time_s: float | None = None

    @property
    def preview_distances_m(self) -> Any:
        return getattr(self.inner, "preview_distances_m", None)

    def plan_speeds(self, low_mps: float, high_mps: float) -> None:
        """Forwarded to the inner controller, which sees at most this wrapper's speeds."""
        plan = getattr(self.inner, "plan_speeds", None)
        if plan is not None:
            cap = self.params.max_speed_mps
            plan(low_mps, high_mps if cap is None else min(high_mps, cap))

    def check_fit(self, vehicle: Vehicle, path: Path) -> None:
        """The inner controller's refusals (its own ``check_fit`` when it has one)."""
        fit_check(self.inner, vehicle, path)

    def reset(self, vehicle: Vehicle, path: Path) -> None:
        self.inner.reset(vehicle, path)
        self.path = path
        self._limiter.reset()
        self._last_time_s = None

    def target_speed_mps(self, observation: Observation) -> float:
        p = self.params
        v_max = observation.speed_ref_mps if p.max_speed_mps is None else p.max_speed_mps
        v_min = min(p.min_speed_mps, v_max)
        reaction_m = abs(observation.state.forward_speed_mps) * p.speed_lag_s
        preview_m = p.preview_m
        if p.braking_aware:
            # a curve beyond the preview cannot be braked for: look at least as far as the
            # S-curve from v_max down to v_min takes (6.1 m for 1.5 -> 0.2 m/s at 0.1 m/s^3)
            stop_m = s_curve_braking_distance_m(
                np.array(v_max), np.array(v_min), p.max_decel_mps2, p.max_jerk_mps3
            )
            preview_m = max(preview_m, float(stop_m) + reaction_m)
        return curvature_speed_limit(
            self.path,
            observation.errors.s_m,
            preview_m=preview_m,
            max_speed_mps=v_max,
            max_lateral_accel_mps2=p.max_lateral_accel_mps2,
            min_speed_mps=v_min,
            max_decel_mps2=p.max_decel_mps2 if p.braking_aware else None,
            reaction_m=reaction_m,
            max_jerk_mps3=p.max_jerk_mps3,
        )

    def __call__(self, observation: Observation) -> Command:
        target = self.target_speed_mps(observation)
        if self._last_time_s is None:
            self._limiter.reset(abs(observation.state.forward_speed_mps))
            dt = 0.0
        else:
            dt = max(observation.time_s - self._last_time_s, 0.0)
        self._last_time_s = observation.time_s
        speed = self._limiter(target, dt)
        cmd = self.inner(replace(observation, speed_ref_mps=speed))
        if isinstance(cmd, SteerCommand) and cmd.drive_torque_nm is None:
            cmd = replace(cmd, speed_mps=speed)
        return cmd
