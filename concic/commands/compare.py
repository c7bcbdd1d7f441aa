"""``concic compare``: the sim vehicle against the analytical models on one manoeuvre."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from concic.commands.characterize import parse_float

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
    p.add_argument("--vehicle", required=True, metavar="NAME|FILE", help="preset or TOML file")
    p.add_argument("--manoeuvre", required=True, metavar="|".join(MANOEUVRES))
    p.add_argument("--speed", metavar="V", help="forward speed in m/s (default: nominal)")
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
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/compare/...)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(handler=_run)


def _choice(value: str, allowed: tuple[str, ...], flag: str, field: str) -> str:
    from concic.errors import InputError

    if value not in allowed:
        raise InputError(flag, field, f"must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _run(args: argparse.Namespace) -> int:
    from concic import compare as cmp
    from concic.vehicles import resolve_vehicle

    manoeuvre_kind = _choice(args.manoeuvre, MANOEUVRES, "--manoeuvre", "manoeuvre")
    steer = _choice(args.steer, STEER_MODES, "--steer", "steer")
    vehicle = resolve_vehicle(args.vehicle)
    speed = None if args.speed is None else parse_float(args.speed, "--speed", "speed", "m/s", 0.0)
    amplitude = None
    if args.amplitude is not None:
        amplitude = math.radians(parse_float(args.amplitude, "--amplitude", "amplitude", "deg"))
    frequency = None
    if args.frequency is not None:
        frequency = parse_float(args.frequency, "--frequency", "frequency", "Hz", 0.0)
    duration = None
    if args.duration is not None:
        duration = parse_float(args.duration, "--duration", "duration", "s", 0.0)
    tolerance = cmp.Tolerance()
    if args.tolerance is not None:
        bound = parse_float(args.tolerance, "--tolerance", "tolerance", "(fraction)", 0.0)
        tolerance = cmp.Tolerance(rms_over_peak=bound)
    models = cmp.parse_models(args.models)
    manoeuvre = cmp.make_manoeuvre(
        vehicle, manoeuvre_kind, speed, steer, amplitude, frequency, duration
    )
    result = cmp.compare(vehicle, manoeuvre, args.sim, models, tolerance=tolerance)
    out_dir = (
        Path(args.out)
        if args.out
        else Path("runs") / "compare" / f"{vehicle.name}_{manoeuvre_kind}_{steer}"
    )
    written = cmp.write_csv(out_dir, result) + cmp.write_figures(out_dir, result)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(cmp.format_report(result))
        print(f"  wrote {len(written)} files to {out_dir}/", file=sys.stdout)
    return 0
