"""``concic compare``: the sim vehicle against the analytical models on one manoeuvre."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from concic.cli.commands.common import (
    add_json_option,
    add_out_option,
    add_speed_option,
    add_vehicle_option,
    optional_float,
    output_dir,
    parse_speed,
    print_json,
)

MANOEUVRES = ("step", "sine", "double_lane_change")
STEER_MODES = ("front", "rear", "both", "counter")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "compare",
        help="drive the sim vehicle and the analytical models with one open-loop manoeuvre",
        description="Open-loop step, sine or double-lane-change steering on the sim plant "
        "(MuJoCo by default) and the analytical models (nonlinear4w, nonlinear3, nonlinear2, "
        "linear3, linear2) with identical commands; writes overlaid figures, CSV and a JSON "
        "of errors per model against the sim, with a verdict which model is adequate.",
    )
    add_vehicle_option(p)
    p.add_argument("--manoeuvre", required=True, metavar="|".join(MANOEUVRES))
    add_speed_option(p, "forward speed in m/s (default: nominal)")
    p.add_argument(
        "--steer",
        default="front",
        metavar="|".join(STEER_MODES),
        help="steered axles: front, rear, both (in phase), counter (counter phase)",
    )
    p.add_argument(
        "--amplitude",
        metavar="DEG",
        help="steer amplitude in degrees (default 2; lane change: from the lane offset)",
    )
    p.add_argument("--frequency", metavar="HZ", help="sine / lane-change frequency in Hz")
    p.add_argument("--duration", metavar="S", help="manoeuvre length in s (default: settled)")
    p.add_argument("--sim", default="mujoco", metavar="KIND", help="sim plant kind (mujoco)")
    p.add_argument("--models", metavar="A,B,..", help="models to compare (default: all available)")
    p.add_argument(
        "--tolerance",
        metavar="FRACTION",
        help="transient RMS error over the sim's peak that a model may have (default 0.10)",
    )
    add_out_option(p, "output directory (default runs/compare/...)")
    add_json_option(p, "print the comparison as JSON")
    p.set_defaults(handler=_run)


def _choice(value: str, allowed: tuple[str, ...], flag: str, field: str) -> str:
    from concic.core.errors import InputError

    if value not in allowed:
        raise InputError(flag, field, f"must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _run(args: argparse.Namespace) -> int:
    from concic.analysis import compare as cmp
    from concic.vehicles import resolve_vehicle

    manoeuvre_kind = _choice(args.manoeuvre, MANOEUVRES, "--manoeuvre", "manoeuvre")
    steer = _choice(args.steer, STEER_MODES, "--steer", "steer")
    vehicle = resolve_vehicle(args.vehicle)
    speed = parse_speed(args.speed)
    amplitude = optional_float(args.amplitude, "--amplitude", "amplitude", "deg")
    if amplitude is not None:
        amplitude = math.radians(amplitude)
    frequency = optional_float(args.frequency, "--frequency", "frequency", "Hz", 0.0)
    duration = optional_float(args.duration, "--duration", "duration", "s", 0.0)
    bound = optional_float(args.tolerance, "--tolerance", "tolerance", "(fraction)", 0.0)
    tolerance = cmp.Tolerance() if bound is None else cmp.Tolerance(rms_over_peak=bound)
    models = cmp.parse_models(args.models)
    manoeuvre = cmp.make_manoeuvre(
        vehicle, manoeuvre_kind, speed, steer, amplitude, frequency, duration
    )
    result = cmp.compare(vehicle, manoeuvre, args.sim, models, tolerance=tolerance)
    out_dir = output_dir(
        args.out, Path("runs") / "compare" / f"{vehicle.name}_{manoeuvre_kind}_{steer}"
    )
    written = cmp.write_csv(out_dir, result) + cmp.write_figures(out_dir, result)
    if args.json:
        print_json(result.to_dict())
    else:
        print(cmp.format_report(result))
        print(f"  wrote {len(written)} files to {out_dir}/", file=sys.stdout)
    return 0
