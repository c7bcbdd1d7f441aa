"""``concic characterize``: which model a vehicle needs at a speed (thesis chapter 5).

Also home of the small argument parsers the chapter 5-6 commands share: they
turn bad values into one-line ``InputError``s instead of argparse's usage dump.
"""

from __future__ import annotations

import argparse
import json
import math

from concic.errors import InputError


def parse_float(text: str, flag: str, field: str, unit: str, low: float | None = None) -> float:
    """A finite float from a flag value, > low if given."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    bound = f" > {low:g}" if low is not None else ""
    if not math.isfinite(value) or (low is not None and value <= low):
        raise InputError(flag, field, f"must be a finite number{bound} {unit}, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "characterize",
        help="roll number, velocity constant, eigenvalues, transfer functions, model choice",
        description="Chapter 5 characterisation of a vehicle at one forward speed: "
        "which model (kinematic, 2-DOF, 3-DOF) it needs, and the numbers behind that.",
    )
    p.add_argument("--vehicle", required=True, metavar="NAME|FILE", help="preset or TOML file")
    p.add_argument(
        "--speed", metavar="V", help="forward speed in m/s, > 0 (default: the vehicle's nominal)"
    )
    p.add_argument(
        "--path-bandwidth",
        metavar="RAD_PER_S",
        help="bandwidth of your path-tracking loop in rad/s (default V/L, see docs)",
    )
    p.add_argument("--json", action="store_true", help="print the full report as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from concic.characterize import characterize, format_report
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    speed = (
        vehicle.nominal_speed_mps
        if args.speed is None
        else parse_float(args.speed, "--speed", "speed", "m/s", low=0.0)
    )
    bandwidth = (
        None
        if args.path_bandwidth is None
        else parse_float(args.path_bandwidth, "--path-bandwidth", "path_bandwidth", "rad/s", 0.0)
    )
    result = characterize(vehicle, speed, bandwidth)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(format_report(result))
    return 0
