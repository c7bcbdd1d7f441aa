"""``concic characterize``: which model a vehicle needs at a speed (thesis chapter 5)."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import (
    add_json_option,
    add_speed_option,
    add_vehicle_option,
    optional_float,
    parse_speed,
    print_json,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "characterize",
        help="roll number, velocity constant, eigenvalues, transfer functions, model choice",
        description="Chapter 5 characterisation of a vehicle at one forward speed: "
        "which model (kinematic, 2-DOF, 3-DOF) it needs, and the numbers behind that.",
    )
    add_vehicle_option(p)
    add_speed_option(p)
    p.add_argument(
        "--path-bandwidth",
        metavar="RAD_PER_S",
        help="bandwidth of your path-tracking loop in rad/s (default V/L, see docs)",
    )
    add_json_option(p, "print the full report as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.analysis.characterize import characterize, format_report
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    speed = parse_speed(args.speed)
    if speed is None:
        speed = vehicle.nominal_speed_mps
    bandwidth = optional_float(
        args.path_bandwidth, "--path-bandwidth", "path_bandwidth", "rad/s", 0.0
    )
    result = characterize(vehicle, speed, bandwidth)
    if args.json:
        print_json(result.to_dict())
    else:
        print(format_report(result))
    return 0
