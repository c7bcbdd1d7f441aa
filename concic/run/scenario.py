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
    [path]         shape = "line" ...     # concic.paths.make_path; shapes: docs/scenarios.md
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
from dataclasses import dataclass, fields
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError
from concic.core.schema import (
    MAX_NAME_BYTES,
    REQUIRED,
    FieldSpec,
    dumps_toml,
    field_specs,
    model_for,
    plain,
    read_toml,
    refusal,
    show,
    spec,
    validate,
)
from concic.core.units import GRAVITY_MPS2
from concic.run.shipped import resolve_scenario
from concic.vehicles import Layout, Vehicle, resolve_vehicle


def _spec(
    default: Any = REQUIRED,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
    choices: Sequence[str] = (),
    doc: str = "",
    kind: str | None = None,
) -> Any:
    """A scenario field declared once (``concic.core.schema.spec``): default, range, meaning."""
    factory = None
    if isinstance(default, list | dict):
        # a default table is as read-only as one read from the file
        frozen = copy.deepcopy(default)
        factory = lambda: _freeze(copy.deepcopy(frozen))  # noqa: E731
    return spec(
        default,
        doc,
        kind=kind,
        low=low,
        high=high,
        low_inclusive=low_inclusive,
        high_inclusive=high_inclusive,
        choices=choices,
        default_factory=factory,
    )


MAX_PROFILE_POINTS = 10_000
"""Most points in a speed profile (each is interpolated every control step)."""

MAX_PHYSICS_STEPS = 20_000_000
"""Most physics steps in a run: ~20 us each on MuJoCo makes this about 7 minutes."""

MAX_CONTROL_STEPS = 2_000_000
"""Most control steps in a run: each keeps a row of ~30 numbers in memory (about 0.5 GB)."""

SPEED_LIMIT_MPS = 60.0
"""Fastest speed a scenario may ask for (216 km/h; the vehicle's own limit applies too)."""


# --- sections ------------------------------------------------------------------------


@dataclass(frozen=True)
class SpeedSpec:
    """Speed reference: constant, a piecewise-linear profile, or curvature-regulated.

    ``profile``: ``points = [[t_or_s, speed_mps], ...]`` interpolated linearly
    over time (``along = "time"``) or arc length (``along = "distance"``).
    ``curvature``: v = min(max_speed, sqrt(a_lat / |kappa|)) on the largest
    curvature within ``preview_m`` ahead, rate-limited by the acceleration bounds.
    """

    mode: str = _spec(
        "constant", choices=("constant", "profile", "curvature"), doc="kind of speed reference"
    )
    speed_mps: float = _spec(
        1.0, low=0.0, high=SPEED_LIMIT_MPS, low_inclusive=False, doc="constant speed"
    )
    along: str = _spec(
        "time", choices=("time", "distance"), doc="profile: points over time or over distance"
    )
    points: tuple[tuple[float, float], ...] = _spec(
        (), doc="profile: [[time_s or distance_m, speed_mps], ...], strictly increasing"
    )
    max_speed_mps: float = _spec(
        2.0, low=0.0, high=SPEED_LIMIT_MPS, low_inclusive=False, doc="curvature: top speed"
    )
    min_speed_mps: float = _spec(
        0.2, low=0.0, high=SPEED_LIMIT_MPS, low_inclusive=False, doc="curvature: floor speed"
    )
    max_lateral_accel_mps2: float = _spec(
        1.0, low=0.0, high=20.0, low_inclusive=False, doc="curvature: V^2 kappa bound"
    )
    max_accel_mps2: float = _spec(
        1.0, low=0.0, high=20.0, low_inclusive=False, doc="curvature: acceleration bound"
    )
    max_decel_mps2: float = _spec(
        2.0, low=0.0, high=20.0, low_inclusive=False, doc="curvature: deceleration bound"
    )
    preview_m: float = _spec(
        2.0, low=0.0, high=200.0, doc="curvature: how far ahead the curvature is read"
    )


@dataclass(frozen=True)
class InitialSpec:
    """Initial errors against the path's start (s = 0) and the initial speed.

    ``heading_error_deg`` (-180 to 180) may be given instead of ``heading_error_rad``.
    """

    offset_m: float = _spec(0.0, low=-10.0, high=10.0, doc="e_d(0), positive left of the path")
    heading_error_rad: float = _spec(
        0.0, low=-math.pi, high=math.pi, doc="e_theta(0) (or heading_error_deg)"
    )
    speed_mps: float | None = _spec(
        None, low=0.0, high=SPEED_LIMIT_MPS, doc="initial speed; default: the speed reference"
    )


@dataclass(frozen=True)
class ControllerSpec:
    """A registry name or ``module:Class``, with the controller's own parameters."""

    name: str = _spec(
        kind="string", doc="registry name (concic controllers) or module:Class of your own"
    )
    params: Mapping[str, Any] = _spec({}, doc="the controller's parameters (concic controllers)")


@dataclass(frozen=True)
class ForcePulse:
    """A body-frame lateral force at the CG (positive to the left), on for a while."""

    start_s: float = _spec(low=0.0, high=3600.0, doc="when the force starts")
    duration_s: float = _spec(low=0.0, high=3600.0, low_inclusive=False, doc="how long it acts")
    force_n: float = _spec(low=-1e6, high=1e6, doc="lateral force, > 0 to the left")


@dataclass(frozen=True)
class DisturbanceSpec:
    """External forces, a steering misalignment and imperfect measurement of the errors.

    ``side_wind_n`` is a steady body-frame lateral force acting
    ``side_wind_arm_m`` ahead of the CG (hence also a yaw moment). Noise is
    Gaussian, drawn from the scenario's seed; the delay is a whole number of
    control steps.
    """

    pulses: tuple[ForcePulse, ...] = _spec(
        (), doc="[[disturbances.pulses]] tables: start_s, duration_s, force_n"
    )
    side_wind_n: float = _spec(0.0, low=-1e6, high=1e6, doc="steady lateral force, > 0 left")
    side_wind_arm_m: float = _spec(
        0.0, low=-100.0, high=100.0, doc="where the side wind acts, ahead of the CG"
    )
    steer_offset_rad: float = _spec(
        0.0, low=-0.5, high=0.5, doc="steering misalignment added to every command"
    )
    offset_noise_std_m: float = _spec(0.0, low=0.0, high=10.0, doc="noise on the measured e_d")
    heading_noise_std_rad: float = _spec(
        0.0, low=0.0, high=1.0, doc="noise on the measured e_theta"
    )
    offset_bias_m: float = _spec(0.0, low=-10.0, high=10.0, doc="bias on the measured e_d")
    heading_bias_rad: float = _spec(0.0, low=-1.0, high=1.0, doc="bias on the measured e_theta")
    measurement_delay_s: float = _spec(
        0.0, low=0.0, high=5.0, doc="delay of the measurements, a whole number of control steps"
    )


@dataclass(frozen=True)
class SimulationSpec:
    """Time steps, duration and when to stop."""

    duration_s: float = _spec(low=0.0, high=3600.0, low_inclusive=False, doc="simulated time")
    physics_dt_s: float = _spec(
        0.001, low=1e-5, high=0.05, doc="plant step (MuJoCo takes at most 0.01)"
    )
    control_dt_s: float = _spec(
        0.01, low=1e-5, high=1.0, doc="controller period, a whole multiple of physics_dt_s"
    )
    stop_at_path_end: bool = _spec(True, doc="stop when the vehicle reaches an open path's end")
    max_offset_m: float = _spec(
        1.0, low=0.0, high=1000.0, low_inclusive=False, doc="|e_d| beyond which the run left_path"
    )
    record_3d_hz: float = _spec(50.0, low=1.0, high=1000.0, doc="rate of the 3D poses recorded")

    @property
    def steps_per_control(self) -> int:
        return round(self.control_dt_s / self.physics_dt_s)


@dataclass(frozen=True)
class VehicleSpec:
    """A preset name or a vehicle file, with field overrides."""

    preset: str | None = _spec(None, kind="string", doc="preset name (concic vehicles)")
    file: str | None = _spec(None, kind="string", doc="vehicle file, relative to the scenario")
    overrides: Mapping[str, Any] = _spec(
        {}, doc="vehicle fields changed (the vehicle is then named '<name> (modified)')"
    )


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


_plain = plain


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


def _table(source: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(source, key, f"must be a table, got {type(value).__name__} {show(value)}")
    return dict(value)


@cache
def section_fields(cls: type) -> dict[str, FieldSpec]:
    """Name -> declaration of a section dataclass's fields."""
    return field_specs(cls)


@cache
def section_model(cls: type) -> Any:
    """The strict pydantic model of one section's table."""
    return model_for(cls.__name__, section_fields(cls), doc=cls.__doc__)


def _build(cls: type, data: Any, source: str, prefix: str, **special: Any) -> Any:
    """Build a section dataclass from a TOML table, checking every field."""
    data = _table(source, prefix, data)
    specs = section_fields(cls)
    given = {k: v for k, v in data.items() if k not in special}
    model_specs = {k: fs for k, fs in specs.items() if k not in special}
    model = section_model(cls) if not special else _special_model(cls, tuple(special))
    checked = validate(model, given, source, f"{prefix}.", specs=model_specs)
    values: dict[str, Any] = {}
    for name, fs in specs.items():
        if name in special:
            values[name] = special[name]
        elif name in checked:
            values[name] = _freeze(checked[name]) if fs.kind == "table" else checked[name]
    return cls(**values)


@cache
def _special_model(cls: type, special: tuple[str, ...]) -> Any:
    return model_for(
        cls.__name__, {k: fs for k, fs in section_fields(cls).items() if k not in special}
    )


def _check_value(source: str, key: str, fs: FieldSpec, value: Any) -> Any:
    """One value against one declaration (list items such as profile points)."""
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not (ok and fs.contains(float(value))):
        raise InputError(source, key, refusal(fs, value))
    return float(value)


class _FrozenDict(dict):
    """A read-only dict: scenario parameters must not change after validation."""

    def _refuse(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("scenario parameters are read-only")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse  # type: ignore[assignment]

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted((k, repr(v)) for k, v in self.items())))

    def __deepcopy__(self, memo: dict) -> _FrozenDict:
        return self

    def __reduce__(self) -> tuple:
        # pickle (Dask sends scenarios to workers) would refill the dict through __setitem__
        return (_FrozenDict, (dict(self),))


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return _FrozenDict({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


# --- sections with structure -----------------------------------------------------------


def _top_fields() -> dict[str, FieldSpec]:
    from concic.plants import PLANT_KINDS

    def table(doc: str, required: bool = False) -> FieldSpec:
        return FieldSpec("table", REQUIRED if required else None, optional=not required, doc=doc)

    return {
        "name": FieldSpec(
            "string",
            None,
            optional=True,
            max_bytes=MAX_NAME_BYTES,
            name_like=True,
            doc="run name, the run folder's name; default: the file's name",
        ),
        "description": FieldSpec("string", "", max_bytes=65536, doc="free text"),
        "plant": FieldSpec("choice", "mujoco", choices=PLANT_KINDS, doc="the simulated vehicle"),
        "plant_options": table("keyword options of the plant (e.g. speed_loop_bandwidth_radps)"),
        "seed": FieldSpec("integer", 0, 0, 2**63 - 1, doc="seed of the noise generator"),
        "output_dir": FieldSpec(
            "string", "runs", max_bytes=4096, doc="folder the run folders go in"
        ),
        "vehicle": table("[vehicle]: preset or file, and overrides", required=True),
        "path": table("[path]: shape and its fields (docs/scenarios.md, Paths)", required=True),
        "speed": table("[speed]: the speed reference"),
        "initial": table("[initial]: initial errors and speed"),
        "controller": table("[controller]: name and params", required=True),
        "disturbances": table("[disturbances]: forces, misalignment, measurement errors"),
        "simulation": table("[simulation]: time steps, duration, stop rules", required=True),
    }


TOP_FIELDS = _top_fields()
"""The scenario file's top-level fields (sections are tables, declared by their dataclasses)."""

_TOP_FIELDS = tuple(TOP_FIELDS)


@cache
def _top_model() -> Any:
    return model_for("ScenarioTop", TOP_FIELDS)


_POINT_X = FieldSpec("number", REQUIRED, 0.0, 1e6, doc="time_s or distance_m of a point")
_POINT_V = FieldSpec("number", REQUIRED, 0.0, SPEED_LIMIT_MPS, doc="speed_mps of a point")
_HEADING_DEG = FieldSpec("number", REQUIRED, -180.0, 180.0, doc="e_theta(0) in degrees")


def _parse_speed(source: str, data: Any) -> SpeedSpec:
    data = _table(source, "speed", data)
    points_raw = data.get("points", [])
    points: list[tuple[float, float]] = []
    if not isinstance(points_raw, list):
        raise InputError(source, "speed.points", "must be a list of [time_or_distance, speed_mps]")
    if len(points_raw) > MAX_PROFILE_POINTS:
        raise InputError(
            source,
            "speed.points",
            f"has {len(points_raw)} points; allowed: at most {MAX_PROFILE_POINTS}",
        )
    for i, pt in enumerate(points_raw):
        key = f"speed.points[{i}]"
        if not isinstance(pt, list) or len(pt) != 2:
            raise InputError(
                source, key, f"must be a pair [time_or_distance, speed_mps], got {show(pt)}"
            )
        x = _check_value(source, key, _POINT_X, pt[0])
        v = _check_value(source, key, _POINT_V, pt[1])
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


def _parse_initial(source: str, data: Any) -> InitialSpec:
    data = _table(source, "initial", data)
    if "heading_error_deg" in data:
        if "heading_error_rad" in data:
            raise InputError(
                source, "initial.heading_error_deg", "give heading_error_deg or _rad, not both"
            )
        deg = _check_value(
            source, "initial.heading_error_deg", _HEADING_DEG, data.pop("heading_error_deg")
        )
        data["heading_error_rad"] = math.radians(deg)
    return _build(InitialSpec, data, source, "initial")


def _parse_disturbances(source: str, data: Any) -> DisturbanceSpec:
    data = _table(source, "disturbances", data)
    pulses_raw = data.get("pulses", [])
    if not isinstance(pulses_raw, list):
        raise InputError(source, "disturbances.pulses", "must be an array of tables [[...]]")
    if len(pulses_raw) > MAX_PROFILE_POINTS:
        raise InputError(
            source,
            "disturbances.pulses",
            f"has {len(pulses_raw)} pulses; allowed: at most {MAX_PROFILE_POINTS}",
        )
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
        # the file's own value is the file's to answer for; an override, the scenario's
        if spec.file is not None and err.source == spec.file and err.field not in spec.overrides:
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
        resolve_controller(spec.name, dict(spec.params), scenario_folder(source))
    except InputError as err:
        field_name = err.field if err.field.startswith("controller") else f"controller.{err.field}"
        raise InputError(source, field_name, err.message) from None


def scenario_folder(source: str) -> Path | None:
    """The folder of a scenario file (where a ``module:Class`` controller may sit)."""
    folder = Path(source).parent
    return folder if Path(source).is_file() else None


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
    mid-run failure into a refusal before anything is written. One that offers
    ``check_fit`` (the LQR family) is asked that instead: the same refusals without
    designing a gain schedule the run designs again for its own speeds.
    """
    from concic.controllers import resolve_controller
    from concic.controllers.base import fit_check
    from concic.core.threads import single_blas_thread

    try:
        folder = scenario_folder(source)
        controller = resolve_controller(spec.name, dict(spec.params), folder)
        with single_blas_thread():  # a controller without check_fit designs in its reset
            fit_check(controller, vehicle, path)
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
        # a vehicle is a preset or a file: setting one replaces the other
        if parents == ["vehicle"] and leaf in _VEHICLE_SOURCES:
            node.pop(_VEHICLE_SOURCES[leaf], None)
    return data


_VEHICLE_SOURCES = {"preset": "file", "file": "preset"}


def scenario_from_mapping(
    data: Mapping[str, Any], source: str, base_dir: Path | None = None, *, check_refs: bool = True
) -> Scenario:
    """Validate file-form data into a Scenario (every refusal is an InputError)."""
    data = dict(data)
    base_dir = base_dir or Path.cwd()
    unknown = sorted((k for k in data if k not in TOP_FIELDS), key=str)
    if unknown:
        raise InputError(
            source, str(unknown[0]), "unknown field; allowed: " + ", ".join(_TOP_FIELDS)
        )
    for key in ("vehicle", "path", "controller", "simulation"):
        if key not in data:
            raise InputError(source, key, "missing required table")
    top = validate(_top_model(), data, source, specs=TOP_FIELDS)
    name = top.get("name") or Path(source).stem
    if name in (".", ".."):
        raise InputError(source, "name", f"must be {TOP_FIELDS['name'].allowed()}, got {name!r}")
    description = top.get("description", "")
    plant = top.get("plant", "mujoco")
    plant_options = _freeze(top.get("plant_options") or {})
    seed = top.get("seed", 0)
    output_dir = top.get("output_dir", "runs")
    if not output_dir or "\x00" in output_dir:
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
    physics_steps = simulation.duration_s / simulation.physics_dt_s
    if physics_steps > MAX_PHYSICS_STEPS:
        raise InputError(
            source,
            "simulation.duration_s",
            f"makes {physics_steps:.3g} physics steps of {simulation.physics_dt_s:g} s; allowed: "
            f"<= {MAX_PHYSICS_STEPS:.3g} steps (a longer physics_dt_s or a shorter run)",
        )
    control_steps = simulation.duration_s / simulation.control_dt_s
    if control_steps > MAX_CONTROL_STEPS:
        raise InputError(
            source,
            "simulation.duration_s",
            f"makes {control_steps:.3g} control steps of {simulation.control_dt_s:g} s; allowed: "
            f"<= {MAX_CONTROL_STEPS:.3g} steps (a longer control_dt_s or a shorter run)",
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
    bound = simulation.max_offset_m
    if bound is not None and abs(initial.offset_m) > bound:
        raise InputError(
            source,
            "initial.offset_m",
            f"must be within simulation.max_offset_m (|offset| <= {bound:g} m): the run would "
            f"leave the path at t = 0, got {initial.offset_m:g}",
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
    """The scenario file's TOML (regular files only, UTF-8; refusals in one line)."""
    return read_toml(path, "scenario file")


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
