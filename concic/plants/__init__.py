"""Plant factory: every plant kind behind the one ``concic.core.types.Plant`` protocol.

Analytical plants live in ``concic.plants.analytic.plant``; the MuJoCo plant in
``concic.plants.mujoco.plant``. Imports are lazy so that choosing an analytical plant
never loads MuJoCo.
"""

from __future__ import annotations

import importlib
import inspect
import typing
from typing import Any

from concic.core.errors import InputError
from concic.core.types import Plant
from concic.vehicles import Vehicle

# kind -> (module, factory function name); each factory is f(vehicle, physics_dt_s, **options)
PLANT_KINDS: dict[str, tuple[str, str]] = {
    "mujoco": ("concic.plants.mujoco.plant", "make_mujoco_plant"),
    "nonlinear4w": ("concic.plants.analytic.plant", "make_nonlinear4w_plant"),
    "nonlinear3": ("concic.plants.analytic.plant", "make_nonlinear3_plant"),
    "nonlinear2": ("concic.plants.analytic.plant", "make_nonlinear2_plant"),
    "linear3": ("concic.plants.analytic.plant", "make_linear3_plant"),
    "linear2": ("concic.plants.analytic.plant", "make_linear2_plant"),
    "kinematic": ("concic.plants.analytic.plant", "make_kinematic_plant"),
}


# options a kind's factory sets itself (nonlinear3 and nonlinear2 are one class, roll on/off)
FIXED_BY_KIND: dict[str, tuple[str, ...]] = {"nonlinear3": ("roll",), "nonlinear2": ("roll",)}


def make_plant(kind: str, vehicle: Vehicle, physics_dt_s: float = 0.001, **options: Any) -> Plant:
    """Build a plant of the named kind for ``vehicle``; an option the plant does not take is
    refused by name (``InputError`` on the field ``options.<name>``) with the ones it takes."""
    if kind not in PLANT_KINDS:
        raise InputError("plant", "kind", f"must be one of {', '.join(PLANT_KINDS)}, got {kind!r}")
    module_name, factory = PLANT_KINDS[kind]
    make = getattr(importlib.import_module(module_name), factory)
    allowed = plant_options(kind)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise InputError(
            "plant",
            f"options.{unknown[0]}",
            f"{kind!r} takes no option {unknown[0]!r}; it takes: {', '.join(allowed)}",
        )
    return make(vehicle, physics_dt_s, **options)


def plant_options(kind: str) -> tuple[str, ...]:
    """The options the plant kind takes (``plant_option_defaults``' names)."""
    return tuple(plant_option_defaults(kind))


def plant_option_defaults(kind: str) -> dict[str, Any]:
    """Option -> default of the plant kind: the keyword-only arguments with a default of every
    ``__init__`` the factory's return type is built from (less those the kind fixes)."""
    module_name, factory = PLANT_KINDS[kind]
    make = getattr(importlib.import_module(module_name), factory)
    built = typing.get_type_hints(make)["return"]
    fixed = FIXED_BY_KIND.get(kind, ())
    found: dict[str, Any] = {}
    for cls in built.__mro__:
        init = cls.__dict__.get("__init__")
        if init is None:
            continue
        for p in inspect.signature(init).parameters.values():
            takes = p.kind is p.KEYWORD_ONLY and p.default is not p.empty
            if takes and p.name not in found and p.name not in fixed:
                found[p.name] = p.default
    return found
