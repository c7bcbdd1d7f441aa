"""``concic view SCENARIO``: the scenario in MuJoCo's viewer, concic's loop in real time.

The plant is always MuJoCo (the viewer shows its model), with the tyre forces of
concic's step loop drawn as arrows; space pauses, the right arrow steps one
control step, N / M push the vehicle left / right. Without a display it refuses
in one line, naming the variable it looked for.
"""

from __future__ import annotations

import argparse

from concic.cli.commands.common import add_overrides_option


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "view",
        help="open MuJoCo's viewer on the scenario, stepped by concic's loop in real time",
        description="MuJoCo's passive viewer on the scenario's vehicle, stepped in real time by "
        "concic's closed loop (tyre forces as arrows). Keys: space pause, right arrow step, "
        "N / M nudge left / right.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario file")
    p.add_argument("--controller", metavar="C", help="controller name (overrides the file)")
    add_overrides_option(p, "override a field, e.g. --set speed.speed_mps=0.5 (repeatable)")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.core.errors import InputError
    from concic.io.replay import has_display

    if not has_display():
        raise InputError(
            "view",
            "display",
            "no display: neither DISPLAY nor WAYLAND_DISPLAY is set, and MuJoCo's viewer "
            "needs a window (record instead: concic run, then concic replay --web)",
        )
    from concic.run.runner import make_scenario_plant
    from concic.run.scenario import load_scenario
    from concic.run.viewer import view_scenario

    scenario = load_scenario(
        args.scenario, args.overrides, plant="mujoco", controller=args.controller
    )
    result = view_scenario(scenario, make_scenario_plant(scenario))
    print(f"{scenario.name}: {result.status}, {result.reason}")
    return 0
