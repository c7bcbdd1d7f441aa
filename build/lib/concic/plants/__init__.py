"""Plant factory: every plant kind behind the one ``concic.core.types.Plant`` protocol.

Analytical plants live in ``concic.plants.analytic.plant``; the MuJoCo plant in
``concic.plants.mujoco.plant``. Imports are lazy so that choosing an analytical plant
never loads MuJoCo.
"""

from __future__ import annotations

import importlib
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


def make_plant(kind: str, vehicle: Vehicle, physics_dt_s: float = 0.001, **options: Any) -> Plant:
    """Build a plant of the named kind for ``vehicle``."""
    if kind not in PLANT_KINDS:
        raise InputError("plant", "kind", f"must be one of {', '.join(PLANT_KINDS)}, got {kind!r}")
    module_name, factory = PLANT_KINDS[kind]
    return getattr(importlib.import_module(module_name), factory)(vehicle, physics_dt_s, **options)
