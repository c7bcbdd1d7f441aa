"""``concic sensitivity``: which vehicle parameters the motion is sensitive to (thesis ch. 6).

Two modes. ``--vehicle``: trajectory sensitivities of the sixth-order model to a steering
step (6.9)-(6.16), as in the thesis. ``--scenario``: beyond the thesis, the change of a
closed-loop run's tracking metrics when the plant's parameters are perturbed under the
scenario's unchanged controller.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from concic.commands.characterize import parse_float
from concic.errors import InputError

_OPEN_LOOP_ONLY = ("speed", "horizon", "step_deg", "steer_mode")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="rank vehicle parameters by their effect on the motion (chapter 6) or on tracking",
        description="Trajectory sensitivity of the sixth-order model to each vehicle parameter "
        "(--vehicle), or the change of a scenario's tracking metrics when each plant parameter "
        "is perturbed under the same controller (--scenario).",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--vehicle", metavar="NAME|FILE", help="preset or TOML file")
    src.add_argument("--scenario", metavar="SCENARIO", help="scenario TOML file (closed loop)")
    p.add_argument(
        "--speed", metavar="V", help="forward speed in m/s, > 0 (default: the vehicle's nominal)"
    )
    p.add_argument(
        "--perturb",
        metavar="FRACTION",
        default="0.2",
        help="relative parameter change, > 0 and <= 1 (default 0.2, the thesis's +20 %%)",
    )
    p.add_argument("--horizon", metavar="S", help="simulated time in s (default 2)")
    p.add_argument("--step-deg", metavar="DEG", help="steering step in degrees (default 10)")
    p.add_argument(
        "--steer-mode",
        metavar="MODE",
        help="front | rear | both | counter (default: counter on double-steer vehicles, "
        "else front)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override, as for concic run (with --scenario; repeatable)",
    )
    p.add_argument(
        "--parameters",
        metavar="P1,P2,...",
        help="with --scenario: only these plant parameters (default all: M, M_s, I_x, I_z, "
        "C_f, C_r, K_phi, D_phi, a, b, h, tau), e.g. a,b,tau for a slow MuJoCo scenario",
    )
    p.add_argument("--out", metavar="DIR", help="write CSV tables and PNG figures to DIR")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    if args.scenario is not None:
        return _run_scenario(args)
    if args.overrides:
        raise InputError("--set", "set", "only applies with --scenario")
    if args.parameters is not None:
        raise InputError("--parameters", "parameters", "only applies with --scenario")
    from concic import sensitivity
    from concic.vehicles import resolve_vehicle

    vehicle = resolve_vehicle(args.vehicle)
    speed = (
        None if args.speed is None else parse_float(args.speed, "--speed", "speed", "m/s", low=0.0)
    )
    study = sensitivity.run_study(
        vehicle,
        speed_mps=speed,
        perturb=parse_float(args.perturb, "--perturb", "perturb", "(a fraction)", low=0.0),
        horizon_s=parse_float(
            "2" if args.horizon is None else args.horizon, "--horizon", "horizon", "s", low=0.0
        ),
        step_deg=parse_float(
            "10" if args.step_deg is None else args.step_deg,
            "--step-deg",
            "step_deg",
            "deg",
            low=0.0,
        ),
        steer_mode=args.steer_mode,
    )
    written = []
    if args.out:
        out_dir = Path(args.out)
        written = sensitivity.write_csv(study, out_dir) + sensitivity.write_figures(study, out_dir)
    if args.json:
        data = study.to_dict()
        data["written"] = [str(p) for p in written]
        print(json.dumps(data, indent=2))
    else:
        print(sensitivity.format_report(study))
        if written:
            print(f"\nwrote {len(written)} files to {args.out}/")
    return 0


def _run_scenario(args: argparse.Namespace) -> int:
    from concic import sensitivity

    for name in _OPEN_LOOP_ONLY:
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise InputError(flag, name, "only applies with --vehicle (the scenario sets it)")
    study = sensitivity.run_closed_loop_study(
        args.scenario,
        perturb=parse_float(args.perturb, "--perturb", "perturb", "(a fraction)", low=0.0),
        overrides=tuple(args.overrides),
        parameters=None if args.parameters is None else _parameter_list(args.parameters),
    )
    written = []
    if args.out:
        out_dir = Path(args.out)
        written = sensitivity.write_closed_loop_csv(
            study, out_dir
        ) + sensitivity.write_closed_loop_figure(study, out_dir)
    if args.json:
        data = study.to_dict()
        data["written"] = [str(p) for p in written]
        print(json.dumps(data, indent=2))
    else:
        print(sensitivity.format_closed_loop_report(study))
        if written:
            print(f"\nwrote {len(written)} files to {args.out}/")
    return 0


def _parameter_list(text: str) -> tuple[str, ...]:
    from concic.sensitivity import CLOSED_LOOP_PARAMETERS

    names = tuple(n.strip() for n in text.split(","))
    allowed = ", ".join(CLOSED_LOOP_PARAMETERS)
    for name in names:
        if name not in CLOSED_LOOP_PARAMETERS:
            raise InputError(
                "--parameters", "parameters", f"unknown parameter {name!r}; allowed: {allowed}"
            )
    if len(set(names)) != len(names):
        raise InputError("--parameters", "parameters", f"lists a parameter twice: {text!r}")
    return names
