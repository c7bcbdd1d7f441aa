"""``concic excite``: drive a vehicle open loop with an identification signal; a run folder."""

from __future__ import annotations

import argparse
import sys
import time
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


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "excite",
        help="drive the vehicle open loop with a chirp, PRBS or steps; a run folder to identify",
        description="Open-loop steering excitation (no controller) within the steer limit and "
        "the grip bound, on a plant (MuJoCo by default). Writes a run folder: run.rrd, "
        "summary.json, figures and log.csv (the columns concic identify reads). "
        "--write-signal writes the steering signal as CSV for a real vehicle (or for "
        "concic run's open_loop controller).",
    )
    add_vehicle_option(p)
    add_speed_option(p)
    p.add_argument("--plant", default="mujoco", metavar="P", help="plant kind (default mujoco)")
    p.add_argument("--signal", default="chirp", metavar="chirp|prbs|steps", help="signal shape")
    p.add_argument("--amplitude-deg", metavar="A", help="steer amplitude in degrees (default 2)")
    p.add_argument("--duration", metavar="S", help="signal length in s after a 1 s lead-in (20)")
    p.add_argument("--seed", metavar="N", default="0", help="PRBS seed (default 0)")
    p.add_argument("--write-signal", metavar="FILE", help="also write the signal as CSV")
    p.add_argument("--no-run", action="store_true", help="only write the signal (--write-signal)")
    add_out_option(p, "run folder (default runs/excite/<vehicle>_<signal>/<timestamp>)")
    add_json_option(p, "print the summary as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import json

    from concic.core.errors import InputError
    from concic.plants import PLANT_KINDS
    from concic.run import excite as ex
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    amplitude = optional_float(args.amplitude_deg, "--amplitude-deg", "amplitude", "deg", 0.0)
    duration = optional_float(args.duration, "--duration", "duration", "s", 0.0)
    try:
        seed = int(args.seed)
    except ValueError:
        raise InputError("--seed", "seed", f"must be a whole number, got {args.seed!r}") from None
    if args.plant not in PLANT_KINDS:
        raise InputError("--plant", "plant", f"must be one of {', '.join(PLANT_KINDS)}")
    if args.no_run and not args.write_signal:
        raise InputError("--no-run", "no_run", "needs --write-signal FILE")
    excitation = ex.make_excitation(
        vehicle,
        args.signal,
        parse_speed(args.speed),
        2.0 if amplitude is None else amplitude,
        20.0 if duration is None else duration,
        seed=seed,
    )
    if args.write_signal:
        path = ex.write_signal_csv(excitation, args.write_signal)
        print(f"wrote the signal to {path}", file=sys.stderr)
    if args.no_run:
        return 0
    run = ex.run_excitation(vehicle, excitation, args.plant)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    run_dir = output_dir(
        args.out, Path("runs") / "excite" / f"{vehicle.name}_{excitation.signal}" / stamp
    )
    written = ex.write_run(run, run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    if args.json:
        print_json({**summary, "run_dir": str(run_dir)})
    else:
        print(
            f"{vehicle.name} on {args.plant}: {excitation.signal} excitation, "
            f"{summary['excitation']['amplitude_deg']:.3g} deg at {excitation.speed_mps:g} m/s, "
            f"peak |a_y| {summary['max_abs_lateral_accel_mps2']:.3g} m/s^2, "
            f"peak |yaw rate| {summary['max_abs_yaw_rate_radps']:.3g} rad/s"
        )
        print(f"  wrote {len(written)} files to {run_dir}/")
    return 0
