"""The controller protocol and the small helpers every controller shares.

A controller is any object with ``reset(vehicle, path)`` (called once before a
run; the controller may precompute gains there) and ``__call__(observation)
-> Command``. One whose reset designs something costly may also offer
``check_fit(vehicle, path)``: reset's refusals (an InputError for a vehicle or
path it cannot drive) without the design; a scenario's load asks that instead
of a whole reset (``fit_check``), so the run designs once. Controllers see
only ``concic.core.types`` objects, never a plant, and never subclass a
vehicle or plant. Parameters are frozen dataclasses whose
fields are declared with ``param`` (default, meaning and allowed range), so
the registry can build them from a scenario's table and refuse bad values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from functools import cache
from typing import Any, Protocol, runtime_checkable

import numpy as np

from concic.core.errors import InputError
from concic.core.schema import FieldSpec, field_specs, model_for, spec, validate
from concic.core.types import Command, Observation, SteerCommand
from concic.dynamics.linear import linear2
from concic.paths.base import Path
from concic.vehicles import Layout, Vehicle

MIN_SPEED_MPS = 0.05
"""Below this forward speed, speed-dependent terms use this value (no division by ~0)."""


@runtime_checkable
class Controller(Protocol):
    def reset(self, vehicle: Vehicle, path: Path) -> None: ...

    def __call__(self, observation: Observation) -> Command: ...


def param(
    default: Any,
    doc: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    choices: tuple[Any, ...] | None = None,
):
    """A parameter field: its default, what it means (with units) and its allowed range.

    The declaration is the schema's (``concic.core.schema.spec``): the same rule set and
    wording as scenario and vehicle files, the JSON Schema and ``concic controllers``.
    """
    return spec(
        default, doc, low=low, high=high, low_inclusive=low_inclusive, choices=choices or ()
    )


@cache
def params_fields(cls: type) -> dict[str, FieldSpec]:
    """Name -> declaration of a Params class's declared fields."""
    return field_specs(cls)


@cache
def _params_model(cls: type) -> Any:
    return model_for(cls.__name__, params_fields(cls))


@dataclass(frozen=True)
class Params:
    """Base of controller parameter dataclasses: validates every field on construction."""

    def __post_init__(self) -> None:
        source = f"controller parameters {type(self).__name__}"
        specs = params_fields(type(self))
        if specs:
            values = {name: getattr(self, name) for name in specs}
            validate(_params_model(type(self)), values, source, specs=specs)

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None, source: str):
        """Build from a scenario table, naming ``source`` in any refusal."""
        data = dict(data or {})
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names), key=str)
        if unknown:
            raise InputError(source, unknown[0], f"unknown parameter; allowed: {', '.join(names)}")
        try:
            return cls(**data)
        except InputError as err:
            raise InputError(source, err.field, err.message) from None

    @classmethod
    def describe(cls) -> dict[str, str]:
        """Parameter name -> 'meaning (default ..., allowed ...)' for help texts."""
        out = {}
        specs = params_fields(cls)
        for f in fields(cls):
            default = f.default if f.default is not MISSING else "required"
            fs = specs.get(f.name)
            allowed = fs.allowed() if fs else "see the controller's documentation"
            doc = fs.doc if fs else ""
            out[f.name] = f"{doc} (default {default!r}; {allowed})"
        return out


def clip_steer(angle_rad: float, vehicle: Vehicle) -> float:
    lim = vehicle.max_steer_rad
    return max(-lim, min(lim, angle_rad))


def guarded_speed(speed_mps: float, floor_mps: float = MIN_SPEED_MPS) -> float:
    """|V| floored, for gains and divisions that scale with speed."""
    return max(abs(speed_mps), floor_mps)


def steer_command(
    observation: Observation, vehicle: Vehicle, front_rad: float, rear_rad: float = 0.0
) -> SteerCommand:
    """A steering command within the steer limits at the observation's reference speed."""
    return SteerCommand(
        front_steer_rad=clip_steer(front_rad, vehicle),
        rear_steer_rad=clip_steer(rear_rad, vehicle),
        speed_mps=observation.speed_ref_mps,
    )


def require_layout(vehicle: Vehicle, name: str, allowed: tuple[Layout, ...]) -> None:
    if vehicle.layout not in allowed:
        raise InputError(
            f"controller {name}",
            "vehicle",
            f"needs a {' or '.join(map(str, allowed))} vehicle, "
            f"got {vehicle.name!r} ({vehicle.layout})",
        )


STEERED_LAYOUTS = (Layout.DOUBLE_STEER, Layout.TRICYCLE, Layout.CAR)


def fit_check(controller: Any, vehicle: Vehicle, path: Path) -> None:
    """Refuse (InputError) a vehicle or path the controller cannot drive, before a run:
    its ``check_fit`` when it has one, else its whole ``reset``."""
    check = getattr(controller, "check_fit", None)
    (controller.reset if check is None else check)(vehicle, path)


def response_time_s(vehicle: Vehicle, speed_mps: float) -> float:
    """How fast the vehicle answers a steering command at ``speed_mps`` (s).

    The steering lag plus the slowest time constant of the linear 2-DOF model (5.19)-(5.22):
    a geometric law (proportional, (7.14)-(7.15), pure pursuit) that ignores these dynamics can
    close its loop at most at about 1 / T before they cost it its damping. For an oversteering
    vehicle past its critical speed the 2-DOF model is unstable and T is infinite.
    """
    ((a11, a12), (a21, a22)), _ = linear2(vehicle, max(abs(speed_mps), 1e-3))
    # the 2 x 2 eigenvalues in closed form: pure pursuit asks for this every control step
    half_trace, det = 0.5 * (a11 + a22), a11 * a22 - a12 * a21
    disc = half_trace * half_trace - det
    slowest = half_trace if disc < 0.0 else half_trace + math.sqrt(disc)  # real part nearest 0
    lateral_s = math.inf if slowest >= 0.0 else -1.0 / slowest
    return vehicle.steer_lag_s + lateral_s


GUARD_DAMPING = 0.35
"""Damping ratio the gain guard keeps (capped by the law's own kinematic damping)."""


def loop_damping(vehicle: Vehicle, speed_mps: float, gains: np.ndarray, kinematic: bool):
    """Least damping ratio of the steering laws delta = -gain . [e_d, V_w, Omega, e_theta]
    around the vehicle on a straight, linearised at ``speed_mps``; ``gains`` (4,) or (k, 4).

    ``kinematic``: the no-slip bicycle without steering lag (V_w = b Omega, Omega = V delta / L),
    the model a geometric law is designed on; otherwise the linear 2-DOF model (5.19)-(5.22)
    with the first-order steering lag and the error kinematics e_d' = V_w + V e_theta,
    e_theta' = Omega (7.19)-(7.25).
    """
    v, speed = vehicle, float(speed_mps)
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    k_d, k_v, k_r, k_t = g.T
    if kinematic:
        wb, b = v.wheelbase_m, v.cg_to_rear_m
        # delta appears on both sides through V_w and Omega: solve the algebraic loop
        c = speed / (wb * (1.0 + (k_v * b + k_r) * speed / wb))
        a_mat = np.zeros((len(g), 2, 2))
        a_mat[:, 0, 0], a_mat[:, 0, 1] = -b * c * k_d, speed - b * c * k_t
        a_mat[:, 1, 0], a_mat[:, 1, 1] = -c * k_d, -c * k_t
    else:
        a2, b2 = linear2(v, speed)
        tau = max(v.steer_lag_s, 1e-3)
        a_mat = np.zeros((len(g), 5, 5))
        a_mat[:, 0, 1], a_mat[:, 0, 3], a_mat[:, 3, 2] = 1.0, speed, 1.0
        a_mat[:, 1:3, 1:3], a_mat[:, 1:3, 4] = a2, b2[:, 0]
        a_mat[:, 4, :4], a_mat[:, 4, 4] = -g / tau, -1.0 / tau
    eig = np.linalg.eigvals(a_mat)
    size = np.abs(eig)
    ratio = np.where(size > 1e-9, -eig.real / np.maximum(size, 1e-300), 1.0)
    zeta = ratio.min(axis=1)
    return zeta if np.ndim(gains) > 1 else float(zeta[0])


def guard_scales(
    vehicle: Vehicle, speeds_mps: np.ndarray, gain_at: Callable[[float, float, float], np.ndarray]
) -> np.ndarray:
    """Gain-guard factors (sigma_offset, sigma_heading) in (0, 1] per design speed.

    A law with fixed gains is a loop whose bandwidth grows with speed: gains that suit an AGV
    at 1 m/s make a car at 20 m/s weave off the road, since the tyres' and the steering's lag
    the law ignores then take its damping. Where the linearised dynamic loop keeps at least
    0.8 of the damping the law has on the kinematic bicycle (capped at GUARD_DAMPING), the
    factors are 1 and the law is exactly as given (CONCIC III and the tricycle at their
    speeds, the thesis's gains and g sweep included); elsewhere the offset and heading gains
    are scaled down, on a grid, to the pair that restores that damping with the largest
    gains (or, if none does, the best damped). ``gain_at(V, sigma_d, sigma_t)`` is the law's
    linearised gain on [e_d, V_w, Omega, e_theta].
    """
    s_d, s_t = np.meshgrid(np.geomspace(1e-3, 1.0, 28), np.geomspace(1e-2, 1.0, 16))
    s_d, s_t = s_d.ravel(), s_t.ravel()
    out = np.ones((len(speeds_mps), 2))
    for i, speed in enumerate(speeds_mps):
        target = min(GUARD_DAMPING, loop_damping(vehicle, speed, gain_at(speed, 1, 1), True))
        if loop_damping(vehicle, speed, gain_at(speed, 1.0, 1.0), False) >= 0.8 * target:
            continue
        gains = np.array([gain_at(speed, d, h) for d, h in zip(s_d, s_t, strict=True)])
        zeta = np.minimum(loop_damping(vehicle, speed, gains, False), target)
        # reaching the damping first, then the largest gains (the fastest loop)
        best = np.lexsort((s_d * s_t, zeta))[-1]
        out[i] = s_d[best], s_t[best]
    return out


def guard_enabled(params: Any, gain_names: tuple[str, ...]) -> bool:
    """``params.gain_guard``, or when None: whether every named gain is at its default."""
    if params.gain_guard is not None:
        return bool(params.gain_guard)
    defaults = {f.name: f.default for f in fields(params)}
    return all(getattr(params, name) == defaults[name] for name in gain_names)


def guard_speeds(vehicle: Vehicle, top_speed_mps: float | None) -> np.ndarray:
    """Design speeds of the gain guard: 12 from 0.1 m/s to the run's (or vehicle's) top."""
    top = vehicle.max_speed_mps if top_speed_mps is None else top_speed_mps
    return np.linspace(0.1, max(top, 0.2), 12)


def interpolate_scales(speeds_mps: np.ndarray, scales: np.ndarray, speed_mps: float):
    """The guard factors at ``speed_mps``, linear between design speeds, clamped at the ends."""
    s = abs(speed_mps)
    return (
        float(np.interp(s, speeds_mps, scales[:, 0])),
        float(np.interp(s, speeds_mps, scales[:, 1])),
    )
