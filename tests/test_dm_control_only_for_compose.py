"""A fresh interpreter, in an empty folder, imports every concic module but the composer and
drives the MuJoCo plant into a warning:

* dm-control (PyMJCF) is needed only to re-compose the MJCF files: it is the ``compose`` extra,
  absent where it cannot install (labmaze has no Python 3.13 wheel), so nothing else may
  import it.
* A MuJoCo warning is reported once, as the SimulationError, and goes nowhere else: not into
  MUJOCO_LOG.TXT in the working folder nor onto stdout (MuJoCo's default handler does both;
  stdout would corrupt ``concic run --json``).

A fresh interpreter because this test process may have imported dm-control already
(tests/test_compose.py), and dm-control installs a process-wide warning handler of its own.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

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
from concic.core.errors import SimulationError
from concic.core.types import Pose2D, SteerCommand
from concic.plants import make_plant
from concic.vehicles import PRESETS
plant = make_plant("mujoco", PRESETS["concic3"], 0.001)
plant.reset(Pose2D(), 1.0)
plant.step(SteerCommand(0.05, speed_mps=1.0), 50)
plant.set_disturbance(1e30, 0.0)
try:
    plant.step(SteerCommand(speed_mps=1.0), 100)
except SimulationError as err:
    assert "mjWARN_BADQACC" in str(err), err
else:
    raise AssertionError("no SimulationError")
print(sorted(m for m in sys.modules if m.split(".")[0] in ("dm_control", "labmaze")))
"""


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    folder = tmp_path_factory.mktemp("fresh")
    done = subprocess.run(
        [sys.executable, "-c", CHECK],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        # niced: this CPU burst (imports, numba) must not starve a timing-sensitive test on the
        # other xdist worker (test_cli_run's Ctrl-C test signals 1 s after its run starts)
        preexec_fn=lambda: os.nice(10),
    )
    assert done.returncode == 0, done.stderr
    return done, folder


def test_no_module_but_compose_imports_dm_control(fresh) -> None:
    done, _ = fresh
    assert done.stdout.strip() == "[]"


def test_a_mujoco_warning_leaves_no_log_and_nothing_on_stdout(fresh) -> None:
    done, folder = fresh
    assert list(folder.iterdir()) == []
    assert done.stdout.strip() == "[]"  # the module list and nothing else
    assert "MuJoCo: " in done.stderr and "QACC" in done.stderr  # through logging, on stderr
