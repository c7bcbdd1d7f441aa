"""Vehicle parameter sets: the one source of truth for models and simulation.

Field names carry their units and are a public interface: users write them in
TOML vehicle files (``../shared/spec/vehicles.md``, "Vehicle files"). Cornering
stiffness is per axle (per steer-drive unit on CONCIC III), as in the thesis's
bicycle models (4.37)-(4.38).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import Any

from concic.core.errors import InputError, ParameterError
from concic.core.units import GRAVITY_MPS2


class Layout(StrEnum):
    """Wheel layouts the project models."""

    DOUBLE_STEER = "double_steer"  # CONCIC III: fore and aft steer-drive units, side casters
    TRICYCLE = "tricycle"  # steered fore unit, fixed aft axle (thesis 7.2)
    DIFFDRIVE = "diffdrive"  # two driven side wheels, fore and aft casters (thesis 7.4)
    CAR = "car"  # four wheels, front steer (thesis 5.4)


class Axle(StrEnum):
    FRONT = "front"
    REAR = "rear"


@dataclass(frozen=True)
class WheelSpec:
    """One ground contact in the body frame (origin at the CG, U forward, W left)."""

    name: str
    x_m: float
    y_m: float
    radius_m: float
    cornering_stiffness_n_per_rad: float
    steered: Axle | None  # which steering input turns this wheel, if any
    driven: bool
    caster: bool  # passive swivel with trail


@dataclass(frozen=True)
class Vehicle:
    """Parameters of one vehicle; SI units, names as in vehicles.md.

    For the ``diffdrive`` layout the fore and aft wheels are the passive casters
    (at ``x = +cg_to_front_m`` and ``x = -cg_to_rear_m``), the drive wheels sit
    at ``x = 0, y = +/-half_track_m``, and ``cornering_stiffness_front_n_per_rad``
    and ``cornering_stiffness_rear_n_per_rad`` are the left and right drive
    wheels' stiffness. For ``tricycle`` and ``car``, ``half_track_m`` is the
    half track of the fixed (rear) axle and of both axles respectively.
    """

    name: str
    layout: Layout
    mass_kg: float
    sprung_mass_kg: float
    yaw_inertia_kgm2: float
    roll_inertia_kgm2: float
    cg_to_front_m: float
    cg_to_rear_m: float
    roll_arm_m: float
    cg_height_m: float
    half_track_m: float
    cornering_stiffness_front_n_per_rad: float
    cornering_stiffness_rear_n_per_rad: float
    roll_stiffness_nm_per_rad: float
    roll_damping_nms_per_rad: float
    wheel_radius_m: float
    wheel_inertia_kgm2: float
    rolling_resistance: float
    steer_lag_s: float
    max_steer_rad: float
    # Layout geometry and limits (optional in files; defaults are CONCIC III's).
    caster_x_m: float = 0.0
    caster_wheel_radius_m: float = 0.05
    caster_trail_m: float = 0.03
    caster_cornering_stiffness_n_per_rad: float = 200.0
    tyre_friction_coefficient: float = 0.8
    body_length_m: float = 1.0
    body_width_m: float = 0.65
    body_height_m: float = 0.5
    nominal_speed_mps: float = 1.0
    max_speed_mps: float = 2.0
    assumed: bool = False
    note: str = ""

    def __post_init__(self) -> None:
        check_vehicle(self, source=f"vehicle {self.name!r}")

    # --- derived quantities -------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        return self.cg_to_front_m + self.cg_to_rear_m

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_MPS2

    @property
    def unsprung_mass_kg(self) -> float:
        return self.mass_kg - self.sprung_mass_kg

    @property
    def roll_number(self) -> float:
        """N_roll = M_s^2 h^2 / (I_x M)  (thesis 5.17)."""
        return self.sprung_mass_kg**2 * self.roll_arm_m**2 / (self.roll_inertia_kgm2 * self.mass_kg)

    @property
    def understeer_moment_n_per_rad(self) -> float:
        """b C_r - a C_f: positive for understeer, the sign of the stability factor."""
        return (
            self.cg_to_rear_m * self.cornering_stiffness_rear_n_per_rad
            - self.cg_to_front_m * self.cornering_stiffness_front_n_per_rad
        )

    @property
    def stability_factor_s2_per_m2(self) -> float:
        """A_s = M (b C_r - a C_f) / (L^2 C_f C_r); steady yaw gain (V/L)/(1 + A_s V^2)."""
        c_f = self.cornering_stiffness_front_n_per_rad
        c_r = self.cornering_stiffness_rear_n_per_rad
        return self.mass_kg * self.understeer_moment_n_per_rad / (self.wheelbase_m**2 * c_f * c_r)

    @property
    def steer_class(self) -> str:
        scale = (
            self.cg_to_rear_m * self.cornering_stiffness_rear_n_per_rad
            + self.cg_to_front_m * self.cornering_stiffness_front_n_per_rad
        )
        if abs(self.understeer_moment_n_per_rad) <= 1e-9 * scale:
            return "neutral"
        return "understeer" if self.understeer_moment_n_per_rad > 0 else "oversteer"

    @property
    def characteristic_speed_mps(self) -> float | None:
        """sqrt(1/A_s) for an understeering vehicle: yaw gain is half the kinematic one there."""
        if self.steer_class != "understeer":
            return None
        return math.sqrt(1.0 / self.stability_factor_s2_per_m2)

    @property
    def critical_speed_mps(self) -> float | None:
        """sqrt(-1/A_s) for an oversteering vehicle: above it the 2-DOF model is unstable."""
        if self.steer_class != "oversteer":
            return None
        return math.sqrt(-1.0 / self.stability_factor_s2_per_m2)

    @property
    def steered_axles(self) -> tuple[Axle, ...]:
        if self.layout is Layout.DOUBLE_STEER:
            return (Axle.FRONT, Axle.REAR)
        if self.layout is Layout.DIFFDRIVE:
            return ()
        return (Axle.FRONT,)

    @property
    def min_turning_radius_m(self) -> float:
        """Smallest kinematic turning radius of the CG's path at full steer."""
        if self.layout is Layout.DIFFDRIVE:
            return 0.0
        tan_max = math.tan(self.max_steer_rad)
        if self.layout is Layout.DOUBLE_STEER:
            # Counter-phase at full lock: the instantaneous centre sits at
            # x = (a - b)/2, y = L/(2 tan delta) in the body frame.
            offset_m = 0.5 * (self.cg_to_front_m - self.cg_to_rear_m)
            return math.hypot(self.wheelbase_m / (2.0 * tan_max), offset_m)
        b = self.cg_to_rear_m
        rear_axle_radius = self.wheelbase_m / tan_max
        return math.hypot(rear_axle_radius, b)

    def wheels(self) -> tuple[WheelSpec, ...]:
        """The ground contacts of this layout, in the body frame."""
        a, b, d = self.cg_to_front_m, self.cg_to_rear_m, self.half_track_m
        c_f = self.cornering_stiffness_front_n_per_rad
        c_r = self.cornering_stiffness_rear_n_per_rad
        r = self.wheel_radius_m
        caster = {
            "radius_m": self.caster_wheel_radius_m,
            "cornering_stiffness_n_per_rad": self.caster_cornering_stiffness_n_per_rad,
            "steered": None,
            "driven": False,
            "caster": True,
        }
        match self.layout:
            case Layout.DOUBLE_STEER:
                return (
                    WheelSpec("front", a, 0.0, r, c_f, Axle.FRONT, True, False),
                    WheelSpec("rear", -b, 0.0, r, c_r, Axle.REAR, True, False),
                    WheelSpec("caster_left", self.caster_x_m, d, **caster),
                    WheelSpec("caster_right", self.caster_x_m, -d, **caster),
                )
            case Layout.TRICYCLE:
                return (
                    WheelSpec("front", a, 0.0, r, c_f, Axle.FRONT, False, False),
                    WheelSpec("rear_left", -b, d, r, c_r / 2, None, True, False),
                    WheelSpec("rear_right", -b, -d, r, c_r / 2, None, True, False),
                )
            case Layout.DIFFDRIVE:
                return (
                    WheelSpec("drive_left", 0.0, d, r, c_f, None, True, False),
                    WheelSpec("drive_right", 0.0, -d, r, c_r, None, True, False),
                    WheelSpec("caster_front", a, 0.0, **caster),
                    WheelSpec("caster_rear", -b, 0.0, **caster),
                )
            case Layout.CAR:
                return (
                    WheelSpec("front_left", a, d, r, c_f / 2, Axle.FRONT, False, False),
                    WheelSpec("front_right", a, -d, r, c_f / 2, Axle.FRONT, False, False),
                    WheelSpec("rear_left", -b, d, r, c_r / 2, None, True, False),
                    WheelSpec("rear_right", -b, -d, r, c_r / 2, None, True, False),
                )
        raise AssertionError(self.layout)

    def replace(self, **changes: Any) -> Vehicle:
        return dataclasses.replace(self, **changes)

    def to_dict(self, derived: bool = False) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["layout"] = str(self.layout)
        if derived:
            out["derived"] = {
                "wheelbase_m": self.wheelbase_m,
                "roll_number": self.roll_number,
                "stability_factor_s2_per_m2": self.stability_factor_s2_per_m2,
                "steer_class": self.steer_class,
                "characteristic_speed_mps": self.characteristic_speed_mps,
                "critical_speed_mps": self.critical_speed_mps,
                "min_turning_radius_m": self.min_turning_radius_m,
                "steered_axles": [str(a) for a in self.steered_axles],
            }
        return out


# --- validation ----------------------------------------------------------------

_Range = tuple[float | None, float | None, bool, bool]  # low, high, low inclusive, high inclusive

_POSITIVE: _Range = (0.0, None, False, False)
_NON_NEGATIVE: _Range = (0.0, None, True, False)

_RANGES: dict[str, _Range] = {
    "mass_kg": _POSITIVE,
    "sprung_mass_kg": _POSITIVE,
    "yaw_inertia_kgm2": _POSITIVE,
    "roll_inertia_kgm2": _POSITIVE,
    "cg_to_front_m": _POSITIVE,
    "cg_to_rear_m": _POSITIVE,
    "roll_arm_m": _NON_NEGATIVE,
    "cg_height_m": _POSITIVE,
    "half_track_m": _POSITIVE,
    "cornering_stiffness_front_n_per_rad": _POSITIVE,
    "cornering_stiffness_rear_n_per_rad": _POSITIVE,
    "roll_stiffness_nm_per_rad": _POSITIVE,
    "roll_damping_nms_per_rad": _NON_NEGATIVE,
    "wheel_radius_m": _POSITIVE,
    "wheel_inertia_kgm2": _POSITIVE,
    "rolling_resistance": (0.0, 1.0, True, False),
    "steer_lag_s": _NON_NEGATIVE,
    "max_steer_rad": (0.0, math.pi / 2, False, False),
    "caster_x_m": (None, None, True, True),
    "caster_wheel_radius_m": _POSITIVE,
    "caster_trail_m": _NON_NEGATIVE,
    "caster_cornering_stiffness_n_per_rad": _POSITIVE,
    "tyre_friction_coefficient": _POSITIVE,
    "body_length_m": _POSITIVE,
    "body_width_m": _POSITIVE,
    "body_height_m": _POSITIVE,
    "nominal_speed_mps": _POSITIVE,
    "max_speed_mps": _POSITIVE,
}

_STRING_FIELDS = {"name", "note"}
_BOOL_FIELDS = {"assumed"}


def _describe(rng: _Range) -> str:
    low, high, low_inc, high_inc = rng
    parts = []
    if low is not None:
        parts.append(f"{'>=' if low_inc else '>'} {low:g}")
    if high is not None:
        parts.append(f"{'<=' if high_inc else '<'} {high:g}")
    return "a finite number " + " and ".join(parts) if parts else "a finite number"


def _in_range(value: float, rng: _Range) -> bool:
    low, high, low_inc, high_inc = rng
    if not math.isfinite(value):
        return False
    if low is not None and (value < low or (value == low and not low_inc)):
        return False
    return not (high is not None and (value > high or (value == high and not high_inc)))


def check_vehicle(vehicle: Vehicle, source: str) -> None:
    """Refuse physically impossible parameter sets with an InputError naming the field."""
    for name, rng in _RANGES.items():
        value = getattr(vehicle, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(source, name, f"must be a number, got {type(value).__name__}")
        if not _in_range(float(value), rng):
            raise InputError(source, name, f"must be {_describe(rng)}, got {value!r}")
    if not isinstance(vehicle.layout, Layout):
        raise InputError(source, "layout", f"must be one of {', '.join(Layout)}")
    if vehicle.sprung_mass_kg > vehicle.mass_kg:
        raise InputError(
            source,
            "sprung_mass_kg",
            f"must be > 0 and <= mass_kg ({vehicle.mass_kg:g}), got {vehicle.sprung_mass_kg!r}",
        )
    gravity_moment = vehicle.sprung_mass_kg * GRAVITY_MPS2 * vehicle.roll_arm_m
    if vehicle.roll_stiffness_nm_per_rad <= gravity_moment:
        raise InputError(
            source,
            "roll_stiffness_nm_per_rad",
            f"must exceed M_s*g*h = {gravity_moment:.6g} N m/rad or the body rolls over, "
            f"got {vehicle.roll_stiffness_nm_per_rad!r}",
        )
    if vehicle.max_speed_mps < vehicle.nominal_speed_mps:
        raise InputError(
            source,
            "max_speed_mps",
            f"must be >= nominal_speed_mps ({vehicle.nominal_speed_mps:g}), "
            f"got {vehicle.max_speed_mps!r}",
        )


# --- presets -------------------------------------------------------------------

_CONCIC3 = dict(
    name="concic3",
    layout=Layout.DOUBLE_STEER,
    mass_kg=150.0,
    sprung_mass_kg=120.0,
    yaw_inertia_kgm2=18.0,
    roll_inertia_kgm2=9.22,
    cg_to_front_m=0.38,
    cg_to_rear_m=0.42,
    roll_arm_m=0.12,
    cg_height_m=0.30,
    half_track_m=0.30,
    cornering_stiffness_front_n_per_rad=3500.0,
    cornering_stiffness_rear_n_per_rad=3500.0,
    roll_stiffness_nm_per_rad=3400.0,
    roll_damping_nms_per_rad=70.0,
    wheel_radius_m=0.075,
    wheel_inertia_kgm2=0.0056,
    rolling_resistance=0.015,
    steer_lag_s=0.1,
    max_steer_rad=0.785,
    caster_x_m=0.0,
    caster_wheel_radius_m=0.05,
    caster_trail_m=0.03,
    body_length_m=1.0,
    body_width_m=0.65,
    body_height_m=0.5,
    nominal_speed_mps=1.0,
    max_speed_mps=2.0,
    assumed=True,
    note="CONCIC III; ASSUMED parameter set (the thesis's tables are lost), "
    "matched to every number the surviving text gives",
)

_CAR = dict(
    layout=Layout.CAR,
    mass_kg=1500.0,
    sprung_mass_kg=1350.0,
    yaw_inertia_kgm2=2500.0,
    roll_inertia_kgm2=450.0,
    cg_to_front_m=1.1,
    cg_to_rear_m=1.6,
    roll_arm_m=0.45,
    cg_height_m=0.55,
    half_track_m=0.75,
    roll_stiffness_nm_per_rad=60000.0,
    roll_damping_nms_per_rad=4000.0,
    wheel_radius_m=0.3,
    wheel_inertia_kgm2=1.2,
    rolling_resistance=0.015,
    steer_lag_s=0.1,
    max_steer_rad=0.6,
    body_length_m=4.5,
    body_width_m=1.8,
    body_height_m=1.4,
    nominal_speed_mps=20.0,
    max_speed_mps=40.0,
)


def _presets() -> dict[str, Vehicle]:
    concic3 = Vehicle(**_CONCIC3)
    return {
        "concic3": concic3,
        "tricycle": concic3.replace(
            name="tricycle",
            layout=Layout.TRICYCLE,
            half_track_m=0.25,
            cornering_stiffness_rear_n_per_rad=7000.0,
            note="CONCIC III in tricycle form (thesis 7.2): steered fore unit, two fixed "
            "driven aft wheels; ASSUMED parameter set",
        ),
        "diffdrive": concic3.replace(
            name="diffdrive",
            layout=Layout.DIFFDRIVE,
            cg_to_front_m=0.40,
            cg_to_rear_m=0.40,
            half_track_m=0.30,
            note="CONCIC II layout (thesis 7.4): driven side wheels, fore and aft casters; "
            "ASSUMED parameter set",
        ),
        "car_us": Vehicle(
            name="car_us",
            cornering_stiffness_front_n_per_rad=110_000.0,
            cornering_stiffness_rear_n_per_rad=120_000.0,
            note="understeering passenger car (thesis 5.4), textbook-style set",
            **_CAR,
        ),
        "car_os": Vehicle(
            name="car_os",
            cornering_stiffness_front_n_per_rad=145_000.0,
            cornering_stiffness_rear_n_per_rad=85_000.0,
            note="oversteering passenger car (thesis 5.4), textbook-style set",
            **_CAR,
        ),
    }


PRESETS: Mapping[str, Vehicle] = dict(_presets())
"""The reference vehicles of vehicles.md (read-only by convention; Vehicle is frozen)."""


# --- files ---------------------------------------------------------------------

_FIELD_TYPES = {f.name: f for f in fields(Vehicle)}


def _coerce(source: str, name: str, value: Any) -> Any:
    if name == "layout":
        if not isinstance(value, str) or value not in set(Layout):
            raise InputError(source, name, f"must be one of {', '.join(Layout)}, got {value!r}")
        return Layout(value)
    if name in _STRING_FIELDS:
        if not isinstance(value, str):
            raise InputError(source, name, f"must be a string, got {type(value).__name__}")
        return value
    if name in _BOOL_FIELDS:
        if not isinstance(value, bool):
            raise InputError(source, name, f"must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        got = f"{type(value).__name__} {value!r}"
        raise InputError(source, name, f"must be {_describe(_RANGES[name])}, got {got}")
    return float(value)


def vehicle_from_mapping(data: Mapping[str, Any], source: str) -> Vehicle:
    """Build a Vehicle from file-style data: every field, or ``base`` plus overrides."""
    data = dict(data)
    unknown = sorted(set(data) - set(_FIELD_TYPES) - {"base"})
    if unknown:
        raise InputError(
            source, unknown[0], "unknown field; allowed: base, " + ", ".join(_FIELD_TYPES)
        )
    values: dict[str, Any] = {}
    if "base" in data:
        base = data.pop("base")
        if not isinstance(base, str) or base not in PRESETS:
            raise InputError(source, "base", f"must be one of {', '.join(PRESETS)}, got {base!r}")
        values = {f: getattr(PRESETS[base], f) for f in _FIELD_TYPES}
        values["assumed"] = False
        values["note"] = f"based on {base}"
    for name, value in data.items():
        values[name] = _coerce(source, name, value)
    required = [f.name for f in fields(Vehicle) if f.default is dataclasses.MISSING]
    missing = [name for name in required if name not in values]
    if missing:
        raise InputError(source, missing[0], "missing field (give every field, or base = <preset>)")
    for name, fdef in _FIELD_TYPES.items():
        if name not in values and fdef.default is not dataclasses.MISSING:
            values[name] = fdef.default
    try:
        return Vehicle(**values)
    except InputError as err:  # re-label with the file name
        raise InputError(source, err.field, err.message) from None


def load_vehicle_file(path: str | Path) -> Vehicle:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(str(path), "file", "no such file") from None
    except OSError as err:  # a directory, no permission, ...: still one line, no traceback
        raise InputError(str(path), "file", f"cannot be read ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise InputError(str(path), "toml", f"not UTF-8 text ({err.reason})") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), "toml", f"not valid TOML ({err})") from None
    return vehicle_from_mapping(data, source=str(path))


def resolve_vehicle(spec: str, overrides: Mapping[str, Any] | None = None) -> Vehicle:
    """A preset name or a vehicle file path, with optional field overrides."""
    if spec in PRESETS:
        vehicle = PRESETS[spec]
        source = f"preset {spec}"
    elif spec.endswith(".toml") or Path(spec).exists():
        vehicle = load_vehicle_file(spec)
        source = spec
    else:
        presets = ", ".join(PRESETS)
        message = f"unknown preset or file {spec!r}; presets: {presets}"
        raise ParameterError("vehicle", message)
    if overrides:
        values = {f: getattr(vehicle, f) for f in _FIELD_TYPES}
        unknown = sorted(set(overrides) - set(_FIELD_TYPES))
        if unknown:
            allowed = ", ".join(_FIELD_TYPES)
            raise InputError(source, unknown[0], "unknown field; allowed: " + allowed)
        for name, value in overrides.items():
            values[name] = _coerce(source, name, value)
        try:
            vehicle = Vehicle(**values)
        except InputError as err:
            raise InputError(source, err.field, err.message) from None
    return vehicle
