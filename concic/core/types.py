"""Typed commands, states and observations shared by plants, controllers and the runner.

A controller sees only these types, so it cannot tell which plant it drives
(analytical model or MuJoCo). Sign conventions: ``../shared/spec/equations.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

T = TypeVar("T")


def positional_constructor(cls: type[T]) -> Callable[..., T]:
    """A function building the frozen dataclass ``cls`` from all its fields, in order.

    The instance is the one ``cls(*values)`` gives (equal, hashable, frozen), built
    without the frozen ``__init__``'s ``object.__setattr__`` per field, which costs
    1.9 us for a ``VehicleState``; this takes 0.55 us. The closed loop builds a state,
    errors, an observation and a step result every control step. Every field must be
    given: no defaults, no checks (``__post_init__`` is not run), so it is for values
    code produced, not for user input.
    """
    names = [f.name for f in fields(cls)]
    args = ", ".join(names)
    if hasattr(cls, "__slots__"):
        # each slot's descriptor stores past the frozen __setattr__
        setters = {f"_set_{n}": getattr(cls, n).__set__ for n in names}
        body = "".join(f"    _set_{n}(o, {n})\n" for n in names)
    else:
        setters = {}
        body = "    d = o.__dict__\n" + "".join(f"    d[{n!r}] = {n}\n" for n in names)
    source = f"def make({args}):\n    o = _new(_cls)\n{body}    return o\n"
    scope: dict[str, Any] = {"_new": object.__new__, "_cls": cls, **setters}
    exec(source, scope)  # generated from the dataclass's own field names
    make = scope["make"]
    make.__qualname__ = make.__name__ = f"make_{cls.__name__}"
    make.__doc__ = f"``{cls.__name__}(*values)`` with every field given (positional_constructor)."
    return make


@dataclass(frozen=True)
class Pose2D:
    """World-frame pose of the CG: X, Y and yaw psi (counter-clockwise from X)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class SteerCommand:
    """Command for steered layouts (double_steer, tricycle, car).

    Angles are positive counter-clockwise about Z for both axles. Give either
    ``speed_mps`` (the plant's speed loop holds it) or ``drive_torque_nm`` (one
    torque per driven wheel, in ``Vehicle.wheels()`` order).
    """

    front_steer_rad: float = 0.0
    rear_steer_rad: float = 0.0
    speed_mps: float | None = None
    drive_torque_nm: tuple[float, ...] | None = None


@dataclass(frozen=True)
class WheelSpeedCommand:
    """Command for the differential-drive layout: wheel spin rates (thesis 7.4)."""

    left_wheel_radps: float
    right_wheel_radps: float


Command = SteerCommand | WheelSpeedCommand


@dataclass(frozen=True)
class VehicleState:
    """What a plant reports: pose, body velocities, roll, steering and per-wheel tyre data.

    Per-wheel tuples follow ``wheel_names`` (``Vehicle.wheels()`` order). Plants
    that do not resolve wheels (linear, kinematic) report bicycle-equivalent
    values per axle or zeros, and say so in their docstring.
    """

    time_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    forward_speed_mps: float  # V_u
    lateral_speed_mps: float  # V_w
    yaw_rate_radps: float  # Omega
    roll_rad: float = 0.0
    roll_rate_radps: float = 0.0
    front_steer_rad: float = 0.0
    rear_steer_rad: float = 0.0
    wheel_names: tuple[str, ...] = ()
    wheel_speed_radps: tuple[float, ...] = ()
    wheel_load_n: tuple[float, ...] = ()
    slip_angle_rad: tuple[float, ...] = ()
    lateral_force_n: tuple[float, ...] = ()
    lateral_accel_mps2: float = 0.0

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_m, self.y_m, self.yaw_rad)

    @property
    def speed_mps(self) -> float:
        return float(np.hypot(self.forward_speed_mps, self.lateral_speed_mps))


make_vehicle_state = positional_constructor(VehicleState)


# Channels a plant writes per physics step into the runner's buffer (Plant.step(out=...)).
# Named once here; per-wheel channels follow after these, see signal_names().
BODY_SIGNALS: tuple[str, ...] = (
    "x_m",
    "y_m",
    "yaw_rad",
    "forward_speed_mps",
    "lateral_speed_mps",
    "yaw_rate_radps",
    "roll_rad",
    "roll_rate_radps",
    "front_steer_rad",
    "rear_steer_rad",
    "lateral_accel_mps2",
)
WHEEL_SIGNALS: tuple[str, ...] = (
    "wheel_speed_radps",
    "wheel_load_n",
    "slip_angle_rad",
    "lateral_force_n",
)


def signal_names(wheel_names: tuple[str, ...]) -> tuple[str, ...]:
    """Column names of a plant's per-step signal buffer, e.g. ``wheel_load_n/front``."""
    per_wheel = tuple(f"{sig}/{w}" for sig in WHEEL_SIGNALS for w in wheel_names)
    return BODY_SIGNALS + per_wheel


def state_to_row(state: VehicleState) -> np.ndarray:
    """Flatten a state into the ``signal_names`` layout."""
    body = [getattr(state, name) for name in BODY_SIGNALS]
    wheels = [v for sig in WHEEL_SIGNALS for v in getattr(state, sig)]
    return np.asarray(body + wheels, dtype=float)


@runtime_checkable
class Plant(Protocol):
    """What the runner drives: an analytical model or the MuJoCo vehicle.

    The runner owns time: it calls ``step`` with a whole number of physics
    steps per control step. A diverging simulation raises
    ``concic.core.errors.SimulationError`` naming the time and the reason.
    """

    @property
    def physics_dt_s(self) -> float: ...

    @property
    def wheel_names(self) -> tuple[str, ...]: ...

    def reset(self, pose: Pose2D, speed_mps: float) -> VehicleState: ...

    def step(
        self, command: Command, n_steps: int = 1, out: np.ndarray | None = None
    ) -> VehicleState:
        """Hold ``command`` for ``n_steps`` physics steps.

        If ``out`` is given (shape ``(n_steps, len(signal_names(wheel_names)))``),
        row k receives the signals after physics step k.
        """
        ...

    def set_disturbance(self, lateral_force_n: float = 0.0, yaw_moment_nm: float = 0.0) -> None:
        """External body-frame lateral force at the CG and yaw moment, held until changed."""
        ...


@dataclass(frozen=True)
class PathErrors:
    """The reference point against the nearest path point (equations.md, chapter 7)."""

    s_m: float  # arc length of the nearest point
    offset_m: float  # e_d, positive when the vehicle is left of the path
    heading_error_rad: float  # e_theta = wrap(psi - psi_p)
    curvature_per_m: float  # kappa at s, positive turning left
    path_heading_rad: float = 0.0


@dataclass(frozen=True)
class PreviewPoint:
    """The path ahead at s + distance_m."""

    distance_m: float
    x_m: float
    y_m: float
    heading_rad: float
    curvature_per_m: float


@dataclass(frozen=True)
class Observation:
    """What a controller receives each control step (measured, possibly noisy or delayed)."""

    time_s: float
    state: VehicleState
    errors: PathErrors
    # a tuple, or a lazily evaluated sequence standing for one (concic.paths.base.LazyPreview)
    preview: Sequence[PreviewPoint] = field(default=())
    speed_ref_mps: float = 1.0
    path_length_m: float = float("inf")


make_path_errors = positional_constructor(PathErrors)
make_preview_point = positional_constructor(PreviewPoint)
make_observation = positional_constructor(Observation)
make_steer_command = positional_constructor(SteerCommand)
