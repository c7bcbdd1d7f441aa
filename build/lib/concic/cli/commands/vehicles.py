"""``concic vehicles`` and ``concic vehicle show``: the reference parameter sets."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import add_json_option, print_json
from concic.vehicles import PRESETS, Vehicle, resolve_vehicle


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("vehicles", help="list the preset vehicles and their parameters")
    add_json_option(p, "print JSON instead of a table")
    p.set_defaults(handler=_list)

    v = subparsers.add_parser("vehicle", help="inspect one vehicle")
    vsub = v.add_subparsers(dest="vehicle_command", required=True, metavar="ACTION")
    show = vsub.add_parser("show", help="show a preset or a vehicle file with derived numbers")
    show.add_argument("vehicle", metavar="NAME|FILE")
    add_json_option(show)
    show.set_defaults(handler=_show)


def _summary_line(v: Vehicle) -> str:
    speed = (
        f"char. speed {v.characteristic_speed_mps:.2f} m/s"
        if v.characteristic_speed_mps
        else f"crit. speed {v.critical_speed_mps:.2f} m/s"
        if v.critical_speed_mps
        else "no critical speed"
    )
    tag = " (ASSUMED)" if v.assumed else ""
    return (
        f"{v.name:<10} {v.layout:<13} M={v.mass_kg:g} kg  L={v.wheelbase_m:.2f} m  "
        f"N_roll={v.roll_number:.3f}  {v.steer_class}, {speed}{tag}"
    )


def _list(args: argparse.Namespace) -> int:
    if args.json:
        print_json({name: v.to_dict(derived=True) for name, v in PRESETS.items()})
    else:
        for v in PRESETS.values():
            print(_summary_line(v))
    return 0


def _show(args: argparse.Namespace) -> int:
    v = resolve_vehicle(args.vehicle)
    data = v.to_dict(derived=True)
    if args.json:
        print_json(data)
        return 0
    print(_summary_line(v))
    if v.note:
        print(f"  {v.note}")
    for key, value in data.items():
        if key == "derived":
            for dkey, dvalue in value.items():
                print(f"  {dkey:<40} {dvalue}")
        elif key not in ("name", "note"):
            print(f"  {key:<40} {value}")
    return 0
