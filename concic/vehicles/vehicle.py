"""Vehicle parameter sets: the one source of truth for models and simulation.

Field names carry their units and are a public interface: users write them in
TOML vehicle files (``../shared/spec/vehicles.md``, "Vehicle files"). Cornering
stiffness is per axle (per steer-drive unit on CONCIC III), as in the thesis's
bicycle models (4.37)-(4.38).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import Any

from concic.core.errors import InputError, ParameterError
from concic.core.schema import (
    MAX_NAME_BYTES,
    REQUIRED,
    FieldSpec,
    field_specs,
    model_for,
    read_toml,
    spec,
    validate,
)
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


_MASS = dict(low=0.0, high=1e6, low_inclusive=False)
_INERTIA = dict(low=0.0, high=1e8, low_inclusive=False)
_LENGTH = dict(low=1e-3, high=100.0)
_ARM = dict(low=0.0, high=100.0)
_WHEEL = dict(low=0.01, high=10.0)  # 1 cm: the smallest caster wheel
_STIFFNESS = dict(low=0.0, high=1e10, low_inclusive=False)  # rigid-tyre limit studies need 1e8+
_SPEED = dict(low=0.0, high=100.0, low_inclusive=False)
_NAME = dict(max_bytes=MAX_NAME_BYTES, name_like=True)
_LAYOUTS = tuple(str(layout) for layout in Layout)
TYRE_MODELS = ("linear", "fiala", "pacejka")
"""Lateral tyre laws (concic.dynamics.tyres); the index is the compiled kernel's code."""


@dataclass(frozen=True)
class Vehicle:
    """Parameters of one vehicle; SI units, names as in vehicles.md.

    For the ``diffdrive`` layout the fore and aft wheels are the passive casters
    (at ``x = +cg_to_front_m`` and ``x = -cg_to_rear_m``), the drive wheels sit
    at ``x = 0, y = +/-half_track_m``, and ``cornering_stiffness_front_n_per_rad``
    and ``cornering_stiffness_rear_n_per_rad`` are the left and right drive
    wheels' stiffness. For ``tricycle`` and ``car``, ``half_track_m`` is the
    half track of the fixed (rear) axle and of both axles respectively.

    Tyre model (``concic.dynamics.tyres``; the same law in the analytical models
    and the MuJoCo kernel): ``tyre_model`` is ``linear`` (default, thesis
    (4.7)-(4.8)), ``fiala`` (brush model, peak ``mu N``) or ``pacejka`` (magic
    formula). ``tyre_pacejka_shape`` (S, in [1, 2)) and
    ``tyre_pacejka_curvature`` (E, < 1) shape the magic formula;
    ``tyre_peak_load_exponent`` (p, in (0, 1], pacejka; fiala's peak is mu N)
    and ``tyre_stiffness_load_exponent`` (q, in [0, 1], fiala and pacejka) give
    the load sensitivity, peak ``mu N0 (N/N0)^p`` and cornering stiffness
    ``C (N/N0)^q`` about the wheel's static load N0 (1: proportional to load;
    smaller: less than proportional, thesis 4.1-4.2). ``tyre_longitudinal_peak_ratio`` (in (0, 3])
    is the friction ellipse's longitudinal semi-axis over the lateral peak
    (fiala and pacejka). All dimensionless; ``tyre_friction_coefficient`` is mu.

    ``front_roll_stiffness_share`` (car layout, in (0, 1), default 0.5): the
    front axle's share of the lateral load transfer, set by the tyres'
    vertical stiffness (``contact_stiffness_weights``). It leaves the static
    loads alone (two axles: statically determinate) and only matters for
    load-dependent tyres: a front-biased share makes a car understeer at the
    limit, as real cars are set up.
    """

    # Each field is declared once (concic.core.schema.spec): default, range, meaning; the
    # unit comes from the name. Bounds beyond "> 0" are physical: 1 mm is the smallest length
    # a part has (below it the tyre and roll terms divide by ~0), 100 m the largest vehicle
    # dimension, 1e6 kg the heaviest (mining trucks are 6e5 kg), 100 m/s the fastest road speed.
    name: str = spec(REQUIRED, "name shown in summaries and tables", kind="string", **_NAME)
    layout: Layout = spec(REQUIRED, "wheel layout", choices=_LAYOUTS)
    mass_kg: float = spec(REQUIRED, "total mass M", **_MASS)
    sprung_mass_kg: float = spec(REQUIRED, "sprung (rolling) mass M_s, <= mass_kg", **_MASS)
    yaw_inertia_kgm2: float = spec(REQUIRED, "yaw moment of inertia I_z about the CG", **_INERTIA)
    roll_inertia_kgm2: float = spec(REQUIRED, "roll inertia I_x about the roll axis", **_INERTIA)
    cg_to_front_m: float = spec(REQUIRED, "CG to front axle (fore unit) a", **_LENGTH)
    cg_to_rear_m: float = spec(REQUIRED, "CG to rear axle (aft unit) b", **_LENGTH)
    roll_arm_m: float = spec(REQUIRED, "sprung CG height above the roll axis h", **_ARM)
    cg_height_m: float = spec(REQUIRED, "CG height above the ground", **_LENGTH)
    half_track_m: float = spec(REQUIRED, "half track d (see layout notes)", **_LENGTH)
    cornering_stiffness_front_n_per_rad: float = spec(
        REQUIRED, "cornering stiffness C_f of the front axle (per unit)", **_STIFFNESS
    )
    cornering_stiffness_rear_n_per_rad: float = spec(
        REQUIRED, "cornering stiffness C_r of the rear axle (per unit)", **_STIFFNESS
    )
    roll_stiffness_nm_per_rad: float = spec(
        REQUIRED, "roll stiffness K_phi, > M_s g h", **_STIFFNESS
    )
    roll_damping_nms_per_rad: float = spec(REQUIRED, "roll damping C_phi", low=0.0, high=1e8)
    wheel_radius_m: float = spec(REQUIRED, "radius of the steer-drive wheels", **_WHEEL)
    wheel_inertia_kgm2: float = spec(
        REQUIRED, "spin inertia of one drive wheel", low=1e-6, high=1e4
    )
    rolling_resistance: float = spec(
        REQUIRED, "rolling-resistance coefficient", low=0.0, high=1.0, high_inclusive=False
    )
    steer_lag_s: float = spec(
        REQUIRED, "first-order steering lag time constant", low=0.0, high=10.0
    )
    max_steer_rad: float = spec(
        REQUIRED, "steer limit", low=0.0, high=math.pi / 2, low_inclusive=False,
        high_inclusive=False,
    )  # fmt: skip
    # Layout geometry and limits (optional in files; defaults are CONCIC III's).
    caster_x_m: float = spec(0.0, "x of the side casters (double_steer)", low=-100.0, high=100.0)
    caster_wheel_radius_m: float = spec(0.05, "caster wheel radius", **_WHEEL)
    caster_trail_m: float = spec(0.03, "caster trail", low=0.0, high=10.0)
    caster_cornering_stiffness_n_per_rad: float = spec(
        200.0, "cornering stiffness of one caster wheel", **_STIFFNESS
    )
    tyre_friction_coefficient: float = spec(
        0.8, "tyre-road friction coefficient mu (racing slicks reach ~2)", low=0.0, high=3.0,
        low_inclusive=False,
    )  # fmt: skip
    body_length_m: float = spec(1.0, "body length (MuJoCo geometry, figures)", **_LENGTH)
    body_width_m: float = spec(0.65, "body width", **_LENGTH)
    body_height_m: float = spec(0.5, "body height", **_LENGTH)
    nominal_speed_mps: float = spec(1.0, "typical operating speed", **_SPEED)
    max_speed_mps: float = spec(2.0, "top speed, >= nominal_speed_mps", **_SPEED)
    tyre_model: str = spec(
        "linear", "lateral tyre law (concic.dynamics.tyres; linear = thesis (4.7)-(4.8))",
        choices=TYRE_MODELS,
    )  # fmt: skip
    tyre_pacejka_shape: float = spec(
        1.3, "magic-formula shape factor S (pacejka)", low=1.0, high=2.0, high_inclusive=False
    )
    tyre_pacejka_curvature: float = spec(
        -0.5, "magic-formula curvature factor E (pacejka)", low=-10.0, high=1.0,
        high_inclusive=False,
    )  # fmt: skip
    tyre_peak_load_exponent: float = spec(
        0.9, "p: peak force mu N0 (N/N0)^p (pacejka; fiala's peak is mu N)", low=0.0, high=1.0,
        low_inclusive=False,
    )  # fmt: skip
    tyre_stiffness_load_exponent: float = spec(
        0.8, "q: cornering stiffness C (N/N0)^q about the static load N0 (fiala, pacejka)",
        low=0.0, high=1.0,
    )  # fmt: skip
    tyre_longitudinal_peak_ratio: float = spec(
        1.0, "friction ellipse: longitudinal over lateral peak (fiala, pacejka)", low=0.0,
        high=3.0, low_inclusive=False,
    )  # fmt: skip
    front_roll_stiffness_share: float = spec(
        0.5, "car: the front axle's share of the lateral load transfer", low=0.0, high=1.0,
        low_inclusive=False, high_inclusive=False,
    )  # fmt: skip
    assumed: bool = spec(False, "true when the parameter set is assumed, not measured")
    note: str = spec("", "free text", max_bytes=4096)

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

    def contact_stiffness_weights(self) -> tuple[float, ...]:
        """Relative vertical stiffness of each contact of ``wheels()`` (1: all equal)."""
        share = self.front_roll_stiffness_share
        if self.layout is not Layout.CAR or share == 0.5:
            return tuple(1.0 for _ in self.wheels())
        return tuple(
            2.0 * (share if w.steered is Axle.FRONT else 1.0 - share) for w in self.wheels()
        )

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

_RANGES: dict[str, _Range] = {}
"""Ranges of fields declared without ``spec`` (the older style: a plain dataclass field plus
an entry here). Still honoured; moving the range into ``spec(...)`` on the field adds the
meaning the generated reference shows."""


def _undeclared(name: str, annotation: Any, default: Any) -> FieldSpec:
    """The FieldSpec of a field declared without ``spec``: from _RANGES or its type."""
    if name in _RANGES:
        low, high, low_inc, high_inc = _RANGES[name]
        return FieldSpec("number", default, low, high, low_inc, high_inc)
    text = str(annotation)
    if text == "bool" or isinstance(default, bool):
        return FieldSpec("bool", default)
    if text == "str" or isinstance(default, str):
        return FieldSpec("string", default)
    return FieldSpec("number", default)


@functools.cache
def vehicle_fields() -> dict[str, FieldSpec]:
    """Every Vehicle field's declaration, in field order (the schema, docs and checks use it)."""
    fallback = {
        f.name: _undeclared(f.name, f.type, f.default)
        for f in fields(Vehicle)
        if "concic_schema" not in f.metadata
    }
    return field_specs(Vehicle, fallback)


@functools.cache
def _vehicle_model() -> Any:
    return model_for("Vehicle", vehicle_fields())


@functools.cache
def vehicle_file_fields() -> dict[str, FieldSpec]:
    """A vehicle file's fields: ``base`` (a preset) and every Vehicle field, each optional."""
    base = FieldSpec(
        "choice",
        default=None,
        choices=tuple(PRESETS),
        optional=True,
        doc="preset the file starts from; the fields given replace the preset's",
    )
    return {"base": base, **vehicle_fields()}


@functools.cache
def vehicle_file_model() -> Any:
    """The pydantic model of a vehicle file (``concic schema vehicle``)."""
    return model_for(
        "VehicleFile",
        vehicle_file_fields(),
        all_optional=True,
        doc="A concic vehicle file: every field, or base = <preset> plus the fields it changes.",
    )


@functools.cache
def _overrides_model() -> Any:
    return model_for("VehicleOverrides", vehicle_fields(), all_optional=True)


def check_vehicle(vehicle: Vehicle, source: str) -> None:
    """Refuse physically impossible parameter sets with an InputError naming the field."""
    specs = vehicle_fields()
    values = {name: getattr(vehicle, name) for name in specs}
    if isinstance(values["layout"], Layout):
        values["layout"] = str(values["layout"])
    validate(_vehicle_model(), values, source, specs=specs)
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
    about_axis = vehicle.sprung_mass_kg * vehicle.roll_arm_m**2
    if vehicle.roll_inertia_kgm2 <= about_axis:
        # I_x is about the roll axis (4.4): the sprung body's own inertia about its CG plus
        # M_s h^2, so it exceeds M_s h^2; below it the 3-DOF models go unstable on their own
        raise InputError(
            source,
            "roll_inertia_kgm2",
            f"must exceed M_s h^2 = {about_axis:.6g} kg m^2 (the inertia about the roll axis "
            f"holds the sprung mass's own), got {vehicle.roll_inertia_kgm2!r}",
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

MODIFIED_SUFFIX = " (modified)"
"""Appended to a vehicle's name when overrides change it (and do not rename it), so summaries
and tables never show a changed vehicle under its preset's name."""


def _typed(values: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(values)
    if "layout" in out and out["layout"] is not None:
        out["layout"] = Layout(out["layout"])
    return out


def vehicle_from_mapping(data: Mapping[str, Any], source: str) -> Vehicle:
    """Build a Vehicle from file-style data: every field, or ``base`` plus overrides."""
    checked = validate(vehicle_file_model(), data, source, specs=vehicle_file_fields())
    values: dict[str, Any] = {}
    base = checked.pop("base", None)
    if base is not None:
        values = {f: getattr(PRESETS[base], f) for f in _FIELD_TYPES}
        values["assumed"] = False
        values["note"] = f"based on {base}"
    values.update(_typed(checked))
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
    data = read_toml(path, "vehicle file")
    return vehicle_from_mapping(data, source=str(path))


def resolve_vehicle(spec: str, overrides: Mapping[str, Any] | None = None) -> Vehicle:
    """A preset name or a vehicle file path, with optional field overrides.

    Overrides that change the vehicle without naming it append ``MODIFIED_SUFFIX`` to its name.
    """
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
        checked = validate(_overrides_model(), overrides, source, specs=vehicle_fields())
        values = {f: getattr(vehicle, f) for f in _FIELD_TYPES}
        changed = any(values[k] != v for k, v in _typed(checked).items())
        values.update(_typed(checked))
        if changed and "name" not in checked:
            renamed = vehicle.name + MODIFIED_SUFFIX
            if len(renamed.encode()) <= MAX_NAME_BYTES and not vehicle.name.endswith(
                MODIFIED_SUFFIX
            ):
                values["name"] = renamed
        try:
            vehicle = Vehicle(**values)
        except InputError as err:
            raise InputError(source, err.field, err.message) from None
    return vehicle
