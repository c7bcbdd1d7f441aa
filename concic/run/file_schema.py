"""The JSON Schema of scenario and vehicle files (``concic schema scenario|vehicle``).

Built from the same declarations the checks use (``concic.core.schema``): the top-level
fields, each section's dataclass, every path shape and composite segment, the vehicle
fields. Editors that read JSON Schema (taplo, VS Code's Even Better TOML) complete and
check a TOML file with it. Cross-field rules (a control step that is a whole number of
physics steps, a path the vehicle can turn on, ...) are checked by ``load_scenario`` only.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, create_model

from concic.core.schema import FieldSpec, model_for, pydantic_field
from concic.paths.spec import segment_fields, shape_fields
from concic.run.scenario import (
    TOP_FIELDS,
    ControllerSpec,
    DisturbanceSpec,
    ForcePulse,
    InitialSpec,
    SimulationSpec,
    SpeedSpec,
    VehicleSpec,
    section_fields,
)
from concic.vehicles import PRESETS
from concic.vehicles.vehicle import vehicle_fields, vehicle_file_model


def _tagged(prefix: str, tag: str, tables: dict[str, dict[str, FieldSpec]]) -> Any:
    """A union of one model per kind, told apart by the ``tag`` field (shape or type)."""
    models = []
    for kind, specs in tables.items():
        extra = {tag: (Literal[kind], Field(description=f"{tag} = {kind!r}"))}
        models.append(model_for(f"{prefix}{kind}", specs, extra_fields=extra))
    union = models[0]
    for m in models[1:]:
        union = union | m
    return Annotated[union, Field(discriminator=tag)]


def _section(cls: type, **extra: tuple[Any, Any]) -> Any:
    specs = {k: fs for k, fs in section_fields(cls).items() if k not in extra}
    return model_for(cls.__name__, specs, extra_fields=extra, doc=cls.__doc__)


def scenario_model() -> Any:
    """A pydantic model of a whole scenario file, for its JSON Schema."""
    segment = _tagged("Segment_", "type", segment_fields())
    composite = dict(shape_fields())
    path_tables = {k: v for k, v in composite.items() if k != "composite"}
    path_union = _tagged("Path_", "shape", path_tables)
    composite_specs = {k: v for k, v in composite["composite"].items() if k != "segments"}
    composite_model = model_for(
        "Path_composite",
        composite_specs,
        extra_fields={
            "shape": (Literal["composite"], ...),
            "segments": (list[segment], Field(min_length=1)),
        },
    )
    path = Annotated[path_union | composite_model, Field(discriminator="shape")]
    overrides = model_for("VehicleOverrides", vehicle_fields(), all_optional=True)
    vehicle_specs = dict(section_fields(VehicleSpec))
    vehicle_specs["preset"] = FieldSpec(
        "choice", None, choices=tuple(PRESETS), optional=True, doc=vehicle_specs["preset"].doc
    )
    vehicle = model_for(
        "VehicleSection",
        {k: v for k, v in vehicle_specs.items() if k != "overrides"},
        extra_fields={"overrides": (overrides | None, None)},
        doc=VehicleSpec.__doc__,
    )
    pulse = _section(ForcePulse)
    sections: dict[str, tuple[Any, Any]] = {
        "vehicle": (vehicle, ...),
        "path": (path, ...),
        "speed": (_section(SpeedSpec) | None, None),
        "initial": (
            _section(
                InitialSpec,
                heading_error_deg=pydantic_field(
                    "heading_error_deg",
                    FieldSpec("number", None, -180.0, 180.0, optional=True, doc="e_theta(0)"),
                ),
            )
            | None,
            None,
        ),
        "controller": (_section(ControllerSpec), ...),
        "disturbances": (_section(DisturbanceSpec, pulses=(list[pulse], [])) | None, None),
        "simulation": (_section(SimulationSpec), ...),
    }
    top = {
        name: pydantic_field(name, fs) for name, fs in TOP_FIELDS.items() if name not in sections
    }
    model = create_model(
        "ScenarioFile", __config__=ConfigDict(extra="forbid", strict=True), **top, **sections
    )
    model.__doc__ = "A concic scenario file (TOML); see docs/scenarios.md."
    return model


def json_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema of a ``scenario`` or ``vehicle`` file."""
    model = scenario_model() if kind == "scenario" else vehicle_file_model()
    schema = model.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema
