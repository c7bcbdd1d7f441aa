"""dm-control (PyMJCF) is needed only to re-compose the MJCF files: it is the ``compose``
extra, absent where it cannot install (labmaze has no Python 3.13 wheel). Every other module,
and a MuJoCo run, must work without it: checked in a fresh interpreter, since this test
process may have imported it already (tests/test_compose.py)."""

from __future__ import annotations

import subprocess
import sys

CHECK = """
import importlib, pkgutil, sys
import concic, concic.controllers
# concic.controllers is walked on its own: an editable install maps it from controllers/
modules = sorted(
    m.name
    for package in (concic, concic.controllers)
    for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")
    if m.name != "concic.plants.mujoco.compose" and not m.name.endswith("__main__")
)
assert "concic.plants.mujoco.plant" in modules and "concic.controllers.lqr" in modules, modules
for name in modules:
    importlib.import_module(name)
from concic.core.types import SteerCommand
from concic.plants import make_plant
from concic.vehicles import PRESETS
plant = make_plant("mujoco", PRESETS["concic3"], 0.001)
plant.step(SteerCommand(0.05, speed_mps=1.0), 50)
print(sorted(m for m in sys.modules if m.split(".")[0] in ("dm_control", "labmaze")))
"""


def test_no_module_but_compose_imports_dm_control() -> None:
    done = subprocess.run(
        [sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
