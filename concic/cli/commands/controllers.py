"""``concic controllers [NAME]``: the registered controllers and their parameters."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import add_json_option, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "controllers",
        help="list the controllers, or one controller's parameters",
        description="Without NAME: every registered controller and what it is. With NAME: "
        "its parameters (unit, default, allowed range, meaning), as [controller.params] "
        "takes them.",
    )
    p.add_argument("name", nargs="?", metavar="NAME", help="a registry name or module:Class")
    add_json_option(p, "print JSON instead of text")
    p.set_defaults(handler=_controllers)


def _controllers(args: argparse.Namespace) -> int:
    from concic.controllers import REGISTRY
    from concic.run.reference import controller_summary, describe_controller

    if args.name is None:
        rows = {name: controller_summary(name) for name in REGISTRY}
        if args.json:
            print_json(rows)
        else:
            width = max(map(len, rows))
            for name, summary in rows.items():
                print(f"{name:<{width}}  {summary}")
        return 0
    info = describe_controller(args.name)
    if args.json:
        print_json(info)
        return 0
    print(f"{args.name}: {info['summary']}")
    if not info["params"]:
        print("  no parameters")
    for pname, p in info["params"].items():
        unit = f" [{p['unit']}]" if p["unit"] else ""
        print(f"  {pname}{unit} = {p['default']!r}  ({p['allowed']})")
        if p["meaning"]:
            print(f"      {p['meaning']}")
    return 0
