"""Scenario files: what to simulate, validated before anything runs or is written.

A scenario is a TOML file (``scenarios/*.toml``). Every field is checked here:
an unknown field or value, a missing required field, a wrong type, a number
out of range, a control step that is not a whole number of physics steps, an
unknown controller or a path tighter than the vehicle can turn is refused with
one ``InputError`` naming the file, the field and what is allowed. The result
is a frozen ``Scenario``; ``Scenario.to_toml()`` writes the resolved file a run
can be repeated from.

Layout of a file (tables and their fields are the dataclasses below)::

    name = "fig7_7_nonlinear"
    plant = "nonlinear2"                 # default "mujoco"
    seed = 0
    [vehicle]      preset = "concic3"     # or file = "my_agv.toml"; [vehicle.overrides]
    [path]         shape = "straight" ... # passed to concic.paths.make_path
    [speed]        mode = "constant" | "profile" | "curvature"
    [initial]      offset_m, heading_error_deg (or _rad), speed_mps
    [controller]   name = "nonlinear" (or "module:Class"); [controller.params]
    [disturbances] side_wind_n, steer_offset_rad, measurement_delay_s, noise and
                   bias on the measured errors, [[disturbances.pulses]]
    [simulation]   physics_dt_s, control_dt_s, duration_s, stop_at_path_end, max_offset_m
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError
from concic.core.units import GRAVITY_MPS2
from concic.run.shipped import resolve_scenario
from concic.vehicles import Layout, Vehicle, resolve_vehicle

_REQUIRED = object()


def _spec(
    default: Any = _REQUIRED,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
    choices: Sequence[str] = (),
    doc: str = "",
) -> Any:
    """A scenario field with its allowed range, kept in the dataclass metadata."""
    meta = {
        "low": low,
        "high": high,
        "low_inclusive": low_inclusive,
        "high_inclusive": high_inclusive,
        "choices": tuple(choices),
        "doc": doc,
        "required": default is _REQUIRED,
    }
    if default is _REQUIRED:
        return field(metadata=meta)
    if isinstance(default, list | dict):
        # a default table is as read-only as one read from the file
        return field(default_factory=lambda: _freeze(copy.deepcopy(default)), metadata=meta)
    return field(default=default, metadata=meta)


# --- sections ------------------------------------------------------------------------


@dataclass(frozen=True)
class SpeedSpec:
    """Speed reference: constant, a piecewise-linear profile, or curvature-regulated.

    ``profile``: ``points = [[t_or_s, speed_mps], ...]`` interpolated linearly
    over time (``along = "time"``) or arc length (``along = "distance"``).
    ``curvature``: v = min(max_speed, sqrt(a_lat / |kappa|)) on the largest
    curvature within ``preview_m`` ahead, rate-limited by the acceleration bounds.
    """

    mode: str = _spec("constant", choices=("constant", "profile", "curvature"))
    speed_mps: float = _spec(1.0, low=0.0, high=60.0, low_inclusive=False)
    along: str = _spec("time", choices=("time", "distance"))
    points: tuple[tuple[float, float], ...] = _spec(())
    max_speed_mps: float = _spec(2.0, low=0.0, high=60.0, low_inclusive=False)
    min_speed_mps: float = _spec(0.2, low=0.0, high=60.0, low_inclusive=False)
    max_lateral_accel_mps2: float = _spec(1.0, low=0.0, high=20.0, low_inclusive=False)
    max_accel_mps2: float = _spec(1.0, low=0.0, high=20.0, low_inclusive=False)
    max_decel_mps2: float = _spec(2.0, low=0.0, high=20.0, low_inclusive=False)
    preview_m: float = _spec(2.0, low=0.0, high=200.0)


@dataclass(frozen=True)
class InitialSpec:
    """Initial errors against the path's start (s = 0) and the initial speed."""

    offset_m: float = _spec(0.0, low=-10.0, high=10.0, doc="e_d(0), positive left of the path")
    heading_error_rad: float = _spec(0.0, low=-math.pi, high=math.pi)
    speed_mps: float | None = _spec(None, low=0.0, high=60.0, doc="default: the speed reference")


@dataclass(frozen=True)
class ControllerSpec:
    """A registry name or ``module:Class``, with the controller's own parameters."""

    name: str = _spec()
    params: Mapping[str, Any] = _spec({})


@dataclass(frozen=True)
class ForcePulse:
    """A body-frame lateral force at the CG (positive to the left), on for a while."""

    start_s: float = _spec(low=0.0)
    duration_s: float = _spec(low=0.0, low_inclusive=False)
    force_n: float = _spec(low=-1e6, high=1e6)


@dataclass(frozen=True)
class DisturbanceSpec:
    """External forces, a steering misalignment and imperfect measurement of the errors.

    ``side_wind_n`` is a steady body-frame lateral force acting
    ``side_wind_arm_m`` ahead of the CG (hence also a yaw moment). Noise is
    Gaussian, drawn from the scenario's seed; the delay is a whole number of
    control steps.
    """

    pulses: tuple[ForcePulse, ...] = _spec(())
    side_wind_n: float = _spec(0.0, low=-1e6, high=1e6)
    side_wind_arm_m: float = _spec(0.0, low=-100.0, high=100.0)
    steer_offset_rad: float = _spec(0.0, low=-0.5, high=0.5)
    offset_noise_std_m: float = _spec(0.0, low=0.0, high=10.0)
    heading_noise_std_rad: float = _spec(0.0, low=0.0, high=1.0)
    offset_bias_m: float = _spec(0.0, low=-10.0, high=10.0)
    heading_bias_rad: float = _spec(0.0, low=-1.0, high=1.0)
    measurement_delay_s: float = _spec(0.0, low=0.0, high=5.0)


@dataclass(frozen=True)
class SimulationSpec:
    """Time steps, duration and when to stop."""

    duration_s: float = _spec(low=0.0, high=3600.0, low_inclusive=False)
    physics_dt_s: float = _spec(0.001, low=1e-5, high=0.05)
    control_dt_s: float = _spec(0.01, low=1e-5, high=1.0)
    stop_at_path_end: bool = _spec(True)
    max_offset_m: float = _spec(1.0, low=0.0, high=1000.0, low_inclusive=False)
    record_3d_hz: float = _spec(50.0, low=1.0, high=1000.0)

    @property
    def steps_per_control(self) -> int:
        return round(self.control_dt_s / self.physics_dt_s)


@dataclass(frozen=True)
class VehicleSpec:
    """A preset name or a vehicle file, with field overrides."""

    preset: str | None = _spec(None)
    file: str | None = _spec(None)
    overrides: Mapping[str, Any] = _spec({})


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``vehicle`` is the resolved parameter set."""

    name: str
    source: str
    vehicle_spec: VehicleSpec
    vehicle: Vehicle
    plant: str
    plant_options: Mapping[str, Any]
    path: Mapping[str, Any]
    speed: SpeedSpec
    initial: InitialSpec
    controller: ControllerSpec
    disturbances: DisturbanceSpec
    simulation: SimulationSpec
    seed: int = 0
    output_dir: str = "runs"
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The scenario in file form; ``scenario_from_mapping`` of it gives it back."""
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "plant": self.plant,
            "seed": self.seed,
            "output_dir": self.output_dir,
        }
        if self.plant_options:
            out["plant_options"] = dict(self.plant_options)
        vehicle: dict[str, Any] = {}
        if self.vehicle_spec.preset is not None:
            vehicle["preset"] = self.vehicle_spec.preset
        if self.vehicle_spec.file is not None:
            vehicle["file"] = self.vehicle_spec.file
        if self.vehicle_spec.overrides:
            vehicle["overrides"] = dict(self.vehicle_spec.overrides)
        out["vehicle"] = vehicle
        out["path"] = _plain(self.path)
        out["speed"] = _section_dict(self.speed)
        out["initial"] = _section_dict(self.initial)
        out["controller"] = {"name": self.controller.name, "params": _plain(self.controller.params)}
        out["disturbances"] = _section_dict(self.disturbances)
        out["simulation"] = _section_dict(self.simulation)
        return out

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())


# --- parsing helpers -----------------------------------------------------------------


def _plain(value: Any) -> Any:
    """Mappings and tuples back to dicts and lists, for TOML and JSON."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _section_dict(section: Any) -> dict[str, Any]:
    out = {}
    for f in fields(section):
        value = getattr(section, f.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            value = _section_dict(value)
        elif isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
            value = [_section_dict(v) for v in value]
        out[f.name] = _plain(value)
    return out


def _describe_range(meta: Mapping[str, Any]) -> str:
    parts = []
    if meta["low"] is not None:
        parts.append(f"{'>=' if meta['low_inclusive'] else '>'} {meta['low']:g}")
    if meta["high"] is not None:
        parts.append(f"{'<=' if meta['high_inclusive'] else '<'} {meta['high']:g}")
    return "a number " + " and ".join(parts) if parts else "a number"


def _check_number(source: str, key: str, value: Any, meta: Mapping[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(
            source, key, f"must be {_describe_range(meta)}, got {type(value).__name__} {value!r}"
        )
    value = float(value)
    low, high = meta["low"], meta["high"]
    ok = math.isfinite(value)
    if ok and low is not None:
        ok = value >= low if meta["low_inclusive"] else value > low
    if ok and high is not None:
        ok = value <= high if meta["high_inclusive"] else value < high
    if not ok:
        raise InputError(source, key, f"must be {_describe_range(meta)}, got {value!r}")
    return value


def _table(source: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(source, key, f"must be a table, got {type(value).__name__} {value!r}")
    return dict(value)


def _build(cls: type, data: Any, source: str, prefix: str, **special: Any) -> Any:
    """Build a section dataclass from a TOML table, checking every field."""
    data = _table(source, prefix, data)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known) - set(special))
    if unknown:
        raise InputError(
            source, f"{prefix}.{unknown[0]}", "unknown field; allowed: " + ", ".join(known)
        )
    values: dict[str, Any] = {}
    for name, f in known.items():
        key = f"{prefix}.{name}"
        meta = f.metadata
        if name in special:
            values[name] = special[name]
            continue
        if name not in data:
            if meta.get("required"):
                raise InputError(source, key, "missing required field")
            continue
        value = data[name]
        default = f.default if f.default is not dataclasses.MISSING else None
        if meta.get("choices"):
            if value not in meta["choices"]:
                raise InputError(
                    source, key, f"must be one of {', '.join(meta['choices'])}, got {value!r}"
                )
            values[name] = value
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise InputError(source, key, f"must be true or false, got {value!r}")
            values[name] = value
        elif f.type in ("str", "str | None"):
            if not isinstance(value, str):
                raise InputError(source, key, f"must be a string, got {value!r}")
            values[name] = value
        elif f.type.startswith("Mapping"):
            values[name] = _freeze(_table(source, key, value))
        elif f.type in ("float", "float | None"):
            values[name] = _check_number(source, key, value, meta)
        else:
            raise AssertionError(f"no parser for {cls.__name__}.{name}: {f.type}")
    return cls(**values)


class _FrozenDict(dict):
    """A read-only dict: scenario parameters must not change after validation."""

    def _refuse(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("scenario parameters are read-only")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse  # type: ignore[assignment]

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted((k, repr(v)) for k, v in self.items())))

    def __deepcopy__(self, memo: dict) -> _FrozenDict:
        return self


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return _FrozenDict({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


# --- sections with structure -----------------------------------------------------------

_TOP_FIELDS = (
    "name",
    "description",
    "plant",
    "plant_options",
    "seed",
    "output_dir",
    "vehicle",
    "path",
    "speed",
    "initial",
    "controller",
    "disturbances",
    "simulation",
)


def _parse_speed(source: str, data: Any) -> SpeedSpec:
    data = _table(source, "speed", data)
    points_raw = data.get("points", [])
    points: list[tuple[float, float]] = []
    if not isinstance(points_raw, list):
        raise InputError(source, "speed.points", "must be a list of [time_or_distance, speed_mps]")
    for i, pt in enumerate(points_raw):
        key = f"speed.points[{i}]"
        if not isinstance(pt, list) or len(pt) != 2:
            raise InputError(
                source, key, f"must be a pair [time_or_distance, speed_mps], got {pt!r}"
            )
        x = _check_number(source, key, pt[0], {**_ANY_NON_NEGATIVE})
        v = _check_number(source, key, pt[1], {**_SPEED_RANGE})
        if points and x <= points[-1][0]:
            raise InputError(source, key, "must come strictly after the previous point")
        points.append((x, v))
    spec = _build(SpeedSpec, data, source, "speed", points=tuple(points))
    if spec.mode == "profile" and len(points) < 1:
        raise InputError(source, "speed.points", 'mode = "profile" needs at least one point')
    if spec.mode == "curvature" and spec.min_speed_mps > spec.max_speed_mps:
        raise InputError(
            source, "speed.min_speed_mps", f"must be <= max_speed_mps ({spec.max_speed_mps:g})"
        )
    return spec


_ANY_NON_NEGATIVE = {"low": 0.0, "high": None, "low_inclusive": True, "high_inclusive": True}
_SPEED_RANGE = {"low": 0.0, "high": 60.0, "low_inclusive": True, "high_inclusive": True}


def _parse_initial(source: str, data: Any) -> InitialSpec:
    data = _table(source, "initial", data)
    if "heading_error_deg" in data:
        if "heading_error_rad" in data:
            raise InputError(
                source, "initial.heading_error_deg", "give heading_error_deg or _rad, not both"
            )
        deg = _check_number(
            source,
            "initial.heading_error_deg",
            data.pop("heading_error_deg"),
            {"low": -180.0, "high": 180.0, "low_inclusive": True, "high_inclusive": True},
        )
        data["heading_error_rad"] = math.radians(deg)
    return _build(InitialSpec, data, source, "initial")


def _parse_disturbances(source: str, data: Any) -> DisturbanceSpec:
    data = _table(source, "disturbances", data)
    pulses_raw = data.get("pulses", [])
    if not isinstance(pulses_raw, list):
        raise InputError(source, "disturbances.pulses", "must be an array of tables [[...]]")
    pulses = tuple(
        _build(ForcePulse, p, source, f"disturbances.pulses[{i}]") for i, p in enumerate(pulses_raw)
    )
    return _build(DisturbanceSpec, data, source, "disturbances", pulses=pulses)


def _parse_vehicle(source: str, data: Any, base_dir: Path) -> tuple[VehicleSpec, Vehicle]:
    spec = _build(VehicleSpec, data, source, "vehicle")
    if (spec.preset is None) == (spec.file is None):
        raise InputError(
            source, "vehicle", 'give exactly one of preset = "<name>" or file = "<path>"'
        )
    if spec.preset is not None:
        from concic.vehicles import PRESETS

        if spec.preset not in PRESETS:
            raise InputError(
                source,
                "vehicle.preset",
                f"must be one of {', '.join(PRESETS)}, got {spec.preset!r}",
            )
        ref = spec.preset
    else:
        path = Path(spec.file)
        if not path.is_absolute():
            path = (base_dir / path).resolve()
        if not path.is_file():
            raise InputError(source, "vehicle.file", f"no such vehicle file {str(path)!r}")
        spec = dataclasses.replace(spec, file=str(path))
        ref = str(path)
    try:
        vehicle = resolve_vehicle(ref, dict(spec.overrides))
    except InputError as err:
        field_name = (
            err.field if err.field.startswith("vehicle") else f"vehicle.overrides.{err.field}"
        )
        if spec.file is not None and err.source == spec.file:
            raise
        raise InputError(source, field_name, err.message) from None
    return spec, vehicle


def _parse_controller(source: str, data: Any) -> ControllerSpec:
    spec = _build(ControllerSpec, data, source, "controller")
    check_controller(spec, source)
    return spec


def check_controller(spec: ControllerSpec, source: str) -> None:
    """Refuse an unknown controller name or bad parameters before anything runs."""
    from concic.controllers import resolve_controller  # the registry, issue 4

    try:
        resolve_controller(spec.name, dict(spec.params))
    except InputError as err:
        field_name = err.field if err.field.startswith("controller") else f"controller.{err.field}"
        raise InputError(source, field_name, err.message) from None


def build_path(path_spec: Mapping[str, Any], source: str) -> Any:
    """The ``concic.paths.Path`` of a scenario's ``[path]`` table (errors name ``path.*``)."""
    from concic.paths import make_path

    try:
        return make_path(dict(path_spec), source)
    except InputError as err:
        field_name = err.field if err.field.startswith("path") else f"path.{err.field}"
        raise InputError(err.source, field_name, err.message) from None


def _check_controller_fits(source: str, spec: ControllerSpec, vehicle: Vehicle, path: Any) -> None:
    """Refuse a controller that cannot drive this vehicle (e.g. a steering law on diffdrive).

    Controllers check their vehicle in ``reset``; calling it here turns a
    mid-run failure into a refusal before anything is written.
    """
    from concic.controllers import resolve_controller

    try:
        resolve_controller(spec.name, dict(spec.params)).reset(vehicle, path)
    except InputError as err:
        raise InputError(
            source, "controller.name", f"{spec.name!r} cannot drive this vehicle: {err.message}"
        ) from None


def _check_path(
    source: str, path_spec: Mapping[str, Any], vehicle: Vehicle, speed: SpeedSpec | None = None
) -> Any:
    """Build the path (the shape refuses bad parameters) and check the vehicle can follow it:
    no tighter than its minimum turning radius, and (with ``speed``) no faster than its tyres
    can hold on the tightest curve (``_check_grip``)."""
    path = build_path(path_spec, source)
    # curvature is linear between the path's nodes, so its extreme sits on a node
    kappa_max = float(np.max(np.abs(path.curvature_per_m))) if len(path.curvature_per_m) else 0.0
    r_min = vehicle.min_turning_radius_m
    if r_min > 0.0 and kappa_max * r_min > 1.0 + 1e-9:
        raise InputError(
            source,
            "path",
            f"tightest radius {1.0 / kappa_max:.3g} m is below the minimum turning radius "
            f"of {vehicle.name} ({r_min:.3g} m); allowed: radii >= {r_min:.3g} m",
        )
    if speed is not None:
        _check_grip(source, speed, vehicle, kappa_max)
    return path


def _check_grip(source: str, speed: SpeedSpec, vehicle: Vehicle, kappa_max: float) -> None:
    """Refuse a speed whose steady lateral acceleration V^2 kappa on the tightest curve
    exceeds the friction limit mu g. The plants' linear tyres never saturate, so such a
    run would "complete" with a large offset where a real vehicle skids: refuse it.

    Constant speed: V^2 kappa_max <= mu g. Curvature-regulated speed: its own bound
    ``max_lateral_accel_mps2`` <= mu g, and the floor ``min_speed_mps`` must also satisfy
    the constant-speed rule (the regulator never goes below it). A profile is left to the
    user (its speed may be low exactly where the path is tight).
    """
    mu_g = vehicle.tyre_friction_coefficient * GRAVITY_MPS2
    where = f"tyre_friction_coefficient {vehicle.tyre_friction_coefficient:g} of {vehicle.name}"
    if speed.mode == "curvature":
        if speed.max_lateral_accel_mps2 > mu_g * (1 + 1e-9):
            raise InputError(
                source,
                "speed.max_lateral_accel_mps2",
                f"{speed.max_lateral_accel_mps2:g} m/s^2 exceeds mu g = {mu_g:.3g} m/s^2 "
                f"({where}); allowed: <= {mu_g:.3g}",
            )
        checked = ("speed.min_speed_mps", speed.min_speed_mps)
    elif speed.mode == "constant":
        checked = ("speed.speed_mps", speed.speed_mps)
    else:
        return
    field_name, v = checked
    if kappa_max > 0.0 and v * v * kappa_max > mu_g * (1 + 1e-9):
        v_allowed = math.sqrt(mu_g / kappa_max)
        raise InputError(
            source,
            field_name,
            f"{v:g} m/s needs V^2 kappa = {v * v * kappa_max:.3g} m/s^2 on the tightest curve "
            f"(radius {1.0 / kappa_max:.3g} m), above mu g = {mu_g:.3g} m/s^2 ({where}); "
            f"allowed: <= {v_allowed:.3g} m/s",
        )


# --- entry points --------------------------------------------------------------------


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``--set key=value`` overrides; dotted keys reach into tables.

    The value is read as a TOML value (numbers, booleans, strings, arrays);
    anything that is not valid TOML is taken as a bare string.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise InputError("--set", item, "must be key=value, e.g. --set speed.speed_mps=1.5")
        key, raw = (part.strip() for part in item.split("=", 1))
        if not key or any(not p for p in key.split(".")):
            raise InputError("--set", item, "key must be dotted names, e.g. controller.params.g")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        *parents, leaf = key.split(".")
        node = data
        for i, part in enumerate(parents):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise InputError("--set", key, f"{'.'.join(parents[: i + 1])} is not a table")
            node = child
        node[leaf] = value
    return data


def scenario_from_mapping(
    data: Mapping[str, Any], source: str, base_dir: Path | None = None, *, check_refs: bool = True
) -> Scenario:
    """Validate file-form data into a Scenario (every refusal is an InputError)."""
    data = dict(data)
    base_dir = base_dir or Path.cwd()
    unknown = sorted(set(data) - set(_TOP_FIELDS))
    if unknown:
        raise InputError(source, unknown[0], "unknown field; allowed: " + ", ".join(_TOP_FIELDS))
    for key in ("vehicle", "path", "controller", "simulation"):
        if key not in data:
            raise InputError(source, key, "missing required table")

    name = data.get("name", Path(source).stem)
    if (
        not isinstance(name, str)
        or not name
        or any(c in name for c in "/\\")
        or name in (".", "..")
    ):
        raise InputError(
            source, "name", f"must be a non-empty string without slashes, got {name!r}"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(source, "description", "must be a string")
    from concic.plants import PLANT_KINDS

    plant = data.get("plant", "mujoco")
    if plant not in PLANT_KINDS:
        raise InputError(source, "plant", f"must be one of {', '.join(PLANT_KINDS)}, got {plant!r}")
    plant_options = _freeze(_table(source, "plant_options", data.get("plant_options", {})))
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(source, "seed", f"must be an integer >= 0, got {seed!r}")
    output_dir = data.get("output_dir", "runs")
    if not isinstance(output_dir, str) or not output_dir:
        raise InputError(source, "output_dir", f"must be a folder name, got {output_dir!r}")

    vehicle_spec, vehicle = _parse_vehicle(source, data["vehicle"], base_dir)
    path_table = _table(source, "path", data["path"])
    if path_table.get("shape") == "waypoints" and isinstance(path_table.get("file"), str):
        # the resolved scenario must find the CSV from anywhere
        file = Path(path_table["file"])
        path_table["file"] = str(file if file.is_absolute() else (base_dir / file).resolve())
    path_spec = _freeze(path_table)
    speed = _parse_speed(source, data.get("speed", {}))
    initial = _parse_initial(source, data.get("initial", {}))
    controller = _build(ControllerSpec, data["controller"], source, "controller")
    disturbances = _parse_disturbances(source, data.get("disturbances", {}))
    simulation = _build(SimulationSpec, data["simulation"], source, "simulation")

    ratio = simulation.control_dt_s / simulation.physics_dt_s
    if abs(ratio - round(ratio)) > 1e-6 * ratio or round(ratio) < 1:
        raise InputError(
            source,
            "simulation.control_dt_s",
            f"must be a whole multiple (>= 1) of physics_dt_s = {simulation.physics_dt_s:g} s, "
            f"got {simulation.control_dt_s:g} s",
        )
    delay_steps = disturbances.measurement_delay_s / simulation.control_dt_s
    if abs(delay_steps - round(delay_steps)) > 1e-6 * max(1.0, delay_steps):
        raise InputError(
            source,
            "disturbances.measurement_delay_s",
            f"must be a whole multiple of control_dt_s = {simulation.control_dt_s:g} s, "
            f"got {disturbances.measurement_delay_s:g} s",
        )
    if vehicle.layout is Layout.DIFFDRIVE and disturbances.steer_offset_rad != 0.0:
        raise InputError(
            source,
            "disturbances.steer_offset_rad",
            "must be 0 for a diffdrive vehicle (no steering)",
        )
    if speed.mode == "constant" and speed.speed_mps > vehicle.max_speed_mps:
        raise InputError(
            source,
            "speed.speed_mps",
            f"must be <= the vehicle's max_speed_mps ({vehicle.max_speed_mps:g}), "
            f"got {speed.speed_mps:g}",
        )

    if check_refs:
        check_controller(controller, source)
        path = _check_path(source, path_spec, vehicle, speed)
        _check_controller_fits(source, controller, vehicle, path)

    return Scenario(
        name=name,
        source=source,
        vehicle_spec=vehicle_spec,
        vehicle=vehicle,
        plant=plant,
        plant_options=plant_options,
        path=path_spec,
        speed=speed,
        initial=initial,
        controller=controller,
        disturbances=disturbances,
        simulation=simulation,
        seed=seed,
        output_dir=output_dir,
        description=description,
    )


def read_scenario_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(str(path), "file", "no such scenario file") from None
    except IsADirectoryError:
        raise InputError(str(path), "file", "is a folder, not a scenario file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), "toml", f"not valid TOML ({err})") from None


def load_scenario(
    path: str | Path,
    overrides: Sequence[str] = (),
    *,
    plant: str | None = None,
    controller: str | None = None,
) -> Scenario:
    """Read, override (``--set``, ``--plant``, ``--controller``) and validate a scenario file
    (an existing path, else the name of a shipped scenario: ``circle``, ``g_sweep/g0.6``)."""
    path = resolve_scenario(path)
    data = read_scenario_file(path)
    if plant is not None:
        data["plant"] = plant
    if controller is not None:
        # a different controller starts from its own defaults
        data["controller"] = {"name": controller}
    data = apply_overrides(data, overrides)
    return scenario_from_mapping(data, str(path), base_dir=path.parent.resolve())


# --- a small TOML writer (the resolved scenario) ---------------------------------------


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return (
            "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    if key and all(c.isalnum() or c in "_-" for c in key):
        return key
    return _toml_value(key)


def dumps_toml(data: Mapping[str, Any], _prefix: str = "") -> str:
    """Write nested dicts as TOML: scalars first, then sub-tables and arrays of tables."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list]] = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            tables.append((key, value))
        elif (
            isinstance(value, list | tuple) and value and all(isinstance(v, Mapping) for v in value)
        ):
            arrays.append((key, list(value)))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, table in tables:
        name = f"{_prefix}{_toml_key(key)}"
        out += f"\n[{name}]\n" + dumps_toml(table, name + ".")
    for key, items in arrays:
        name = f"{_prefix}{_toml_key(key)}"
        for item in items:
            out += f"\n[[{name}]]\n" + dumps_toml(item, name + ".")
    return out
