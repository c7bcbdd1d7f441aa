"""``concic scenarios``: the scenarios shipped with concic, by the name ``concic run`` takes."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import add_json_option, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "scenarios",
        help="list the shipped scenarios (run one by name: concic run circle)",
        description="The scenarios shipped with concic: name (as concic run, batch, "
        "sensitivity --scenario take it), vehicle, plant, controller and description.",
    )
    add_json_option(p, "print JSON (with the full description and the file) instead of a table")
    p.set_defaults(handler=_list)


def _list(args: argparse.Namespace) -> int:
    from concic.run.catalog import list_shipped

    entries = list_shipped()
    if args.json:
        print_json([e.to_dict() for e in entries])
        return 0
    width = max(len(e.name) for e in entries)
    print(f"{'NAME':<{width}}  {'VEHICLE':<10} {'PLANT':<11} CONTROLLER")
    for e in entries:
        print(f"{e.name:<{width}}  {e.vehicle:<10} {e.plant:<11} {e.controller}")
        print(f"{'':<{width}}  {e.summary}")
    print("run one: concic run NAME   (a file path works too, and wins over a name)")
    return 0
