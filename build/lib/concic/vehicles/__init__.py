"""Vehicle parameters: the frozen ``Vehicle``, the reference presets and vehicle files."""

from concic.vehicles.vehicle import (
    PRESETS,
    Axle,
    Layout,
    Vehicle,
    WheelSpec,
    load_vehicle_file,
    resolve_vehicle,
    vehicle_from_mapping,
)

__all__ = [
    "PRESETS",
    "Axle",
    "Layout",
    "Vehicle",
    "WheelSpec",
    "load_vehicle_file",
    "resolve_vehicle",
    "vehicle_from_mapping",
]
