"""``concic demo``: the README's main job, the headline CONCIC III scenario end to end.

Runs ``scenarios/concic3_demo.toml`` on MuJoCo, writes the recording and the
figures under ``runs/`` and tells the user how to replay. When this install
has no MuJoCo plant the demo runs on the best analytical plant available and
says so, rather than failing.
"""

from __future__ import annotations

import argparse

from concic.cli.commands.run import add_run_options
from concic.core.resources import scenarios_dir

DEMO_SCENARIO = "concic3_demo.toml"
# MuJoCo first; then the 3-DOF model the thesis simulated (real-time factor ~10), before
# the four-wheel model (as rich, but stiff spin states make it run about real time)
PLANT_PREFERENCE = ("mujoco", "nonlinear3", "nonlinear4w", "nonlinear2", "kinematic")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the headline CONCIC III scenario (MuJoCo) and print how to replay it",
        description="The headline CONCIC III scenario with its rerun recording and figures.",
    )
    add_run_options(p, out_default="runs")
    p.set_defaults(handler=_run)


def best_plant(wanted: str) -> str:
    """``wanted`` if it is available here, else the first available in PLANT_PREFERENCE."""
    from concic.run.runner import plant_available

    if plant_available(wanted):
        return wanted
    for kind in PLANT_PREFERENCE:
        if plant_available(kind):
            return kind
    raise AssertionError("no plant available")


def _run(args: argparse.Namespace) -> int:
    from concic.cli.commands.run import execute
    from concic.core.errors import InputError
    from concic.run.scenario import load_scenario, read_scenario_file

    path = scenarios_dir() / DEMO_SCENARIO
    if not path.is_file():
        raise InputError(str(path), "file", "the demo scenario is missing from this checkout")
    wanted = read_scenario_file(path).get("plant", "mujoco")
    plant = best_plant(wanted)
    note = None
    if plant != wanted:
        note = (
            f"the {wanted} plant is not available in this install; "
            f"ran on {plant}, the best analytical plant available"
        )
    scenario = load_scenario(path, plant=plant)
    return execute(scenario, args, note=note)
