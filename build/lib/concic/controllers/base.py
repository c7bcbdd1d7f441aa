"""The controller protocol and the small helpers every controller shares.

A controller is any object with ``reset(vehicle, path)`` (called once before a
run; the controller may precompute gains there) and ``__call__(observation)
-> Command``. Controllers see only ``concic.core.types`` objects, never a plant,
and never subclass a vehicle or plant. Parameters are frozen dataclasses whose
fields are declared with ``param`` (default, meaning and allowed range), so
the registry can build them from a scenario's table and refuse bad values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, Protocol, runtime_checkable

from concic.core.errors import InputError
from concic.core.types import Command, Observation, SteerCommand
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
    """A parameter field: its default, what it means (with units) and its allowed range."""
    meta = {
        "doc": doc,
        "low": low,
        "high": high,
        "low_inclusive": low_inclusive,
        "choices": choices,
    }
    return field(default=default, metadata=meta)


def _allowed(meta: Mapping[str, Any]) -> str:
    if "doc" not in meta:
        return "see the controller's documentation"
    if meta["choices"]:
        return "one of " + ", ".join(map(str, meta["choices"]))
    parts = []
    if meta["low"] is not None:
        parts.append(f"{'>=' if meta['low_inclusive'] else '>'} {meta['low']:g}")
    if meta["high"] is not None:
        parts.append(f"<= {meta['high']:g}")
    return "a finite number" + (" " + " and ".join(parts) if parts else "")


@dataclass(frozen=True)
class Params:
    """Base of controller parameter dataclasses: validates every field on construction."""

    def __post_init__(self) -> None:
        source = f"controller parameters {type(self).__name__}"
        for f in fields(self):
            meta = f.metadata
            if "doc" not in meta:
                continue
            value = getattr(self, f.name)
            if meta["choices"]:
                if value not in meta["choices"]:
                    raise InputError(source, f.name, f"must be {_allowed(meta)}, got {value!r}")
                continue
            if isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise InputError(source, f.name, f"must be true or false, got {value!r}")
                continue
            if value is None and f.default is None:
                continue
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
            if ok and meta["low"] is not None:
                ok = value >= meta["low"] if meta["low_inclusive"] else value > meta["low"]
            if ok and meta["high"] is not None:
                ok = value <= meta["high"]
            if not ok:
                raise InputError(source, f.name, f"must be {_allowed(meta)}, got {value!r}")

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None, source: str):
        """Build from a scenario table, naming ``source`` in any refusal."""
        data = dict(data or {})
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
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
        for f in fields(cls):
            default = f.default if f.default is not MISSING else "required"
            out[f.name] = (
                f"{f.metadata.get('doc', '')} (default {default!r}; {_allowed(f.metadata)})"
            )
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
