"""``concic run SCENARIO``: one scenario to a recording, a summary and figures.

Exit status: 0 when the run completed or left the path (both are results),
2 for a refused scenario (nothing is written), 3 when the simulation diverged
or finished implausibly (a wheel lifted off, grip or tip-over exceeded), 4 for an
error (an exception in a controller or plant, or a run folder that cannot be
written; the traceback is in the run folder), 130 when interrupted (Ctrl-C, or
SIGTERM / SIGHUP: the summary names the signal); all but 2 still leave a
readable recording and a summary saying when and why.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from concic.cli.commands.common import (
    add_json_option,
    add_out_option,
    add_overrides_option,
    print_json,
)

EXIT_FOR_STATUS = {
    "completed": 0,
    "left_path": 0,
    "implausible": 3,
    "diverged": 3,
    "error": 4,
    "timeout": 5,
    "interrupted": 130,
}


def add_run_options(p: argparse.ArgumentParser, *, out_default: str | None) -> None:
    """The options ``run`` and ``demo`` share."""
    add_out_option(
        p,
        "output root: writes DIR/<scenario>/<timestamp>/ (default: the scenario's "
        "output_dir, runs/)",
        default=out_default,
    )
    add_json_option(p, "print the summary as JSON on stdout")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="run a scenario file: rerun recording, summary.json, figures",
        description="Run a scenario and write DIR/<scenario>/<timestamp>/ with run.rrd, "
        "summary.json, the figures and the resolved scenario.toml.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (scenarios/*.toml)")
    p.add_argument("--plant", metavar="P", help="override the plant (mujoco, nonlinear3, ...)")
    p.add_argument(
        "--controller", metavar="C", help="override the controller (registry name or module:Class)"
    )
    add_overrides_option(p, "override a field, e.g. --set controller.params.g=1.5 (repeatable)")
    add_run_options(p, out_default=None)
    p.add_argument(
        "--live", action="store_true", help="stream to a rerun viewer while running (spawned)"
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="stream to a running viewer instead, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    p.set_defaults(handler=_run)


def live_url(args: argparse.Namespace) -> str | None:
    """Where ``--live`` / ``--connect`` stream: a viewer spawned here, or the one given."""
    connect = getattr(args, "connect", None)
    if connect:
        if not connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise_flag(
                "--connect", "URL", f"must be a rerun+http://HOST:PORT/proxy URL, got {connect!r}"
            )
        return connect
    if not getattr(args, "live", False):
        return None
    from concic.io.replay import has_display

    if not has_display():
        raise_flag(
            "--live",
            "display",
            "no display to open a viewer on (DISPLAY / WAYLAND_DISPLAY unset); start one "
            "elsewhere (rerun --serve-web) and give --connect URL",
        )
    import rerun as rr

    from concic.cli.commands.replay import free_port

    port = free_port()
    rr.spawn(port=port, connect=False)  # the viewer outlives the run, to look at it after
    return f"rerun+http://127.0.0.1:{port}/proxy"


def raise_flag(flag: str, field: str, message: str) -> None:
    from concic.core.errors import InputError

    raise InputError(flag, field, message)


def _run(args: argparse.Namespace) -> int:
    from concic.run.scenario import load_scenario

    scenario = load_scenario(
        args.scenario, args.overrides, plant=args.plant, controller=args.controller
    )
    return execute(scenario, args)


def execute(scenario: Any, args: argparse.Namespace, note: str | None = None) -> int:
    """Run a validated scenario with the shared options; print the summary; exit status."""
    from concic.run.runner import run_scenario

    out = args.out if args.out is not None else scenario.output_dir
    check_out_root(out)
    result = run_scenario(
        scenario,
        out_dir=out,
        figures=not args.no_figures,
        progress=sys.stderr.isatty(),
        live_url=live_url(args),
    )
    summary = dict(result.summary)
    summary["run_dir"] = str(result.run_dir)
    if note:
        summary["note"] = note
    if args.json:
        print_json(summary)
    else:
        print(format_summary(summary))
        if note:
            print(f"note: {note}")
        if "traceback" in summary:
            print(f"traceback: {summary['traceback']}", file=sys.stderr)
        print(f"wrote {result.run_dir}/")
        print(f"replay: concic replay {result.run_dir}")
    return EXIT_FOR_STATUS[result.status]


def check_out_root(out: str) -> None:
    """Refuse an output root that cannot hold run folders, before anything runs or is
    written (else the run dies in mkdir with a traceback)."""
    import os
    from pathlib import Path

    from concic.core.errors import InputError

    probe = Path(out).absolute()
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent  # the nearest existing ancestor is where mkdir would start
    if not probe.is_dir():
        raise InputError("--out", "DIR", f"{probe} is a file, not a folder; give a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError("--out", "DIR", f"cannot create run folders in {probe} (not writable)")


def _fmt(
    value: Any, unit: str = "", scale: float = 1.0, digits: int = 3, none: str = "never"
) -> str:
    if value is None:
        return none
    x = value * scale
    # ``digits`` significant digits, without an exponent for what fits in six plain digits
    # ("1e+03 mm" for a metre)
    if 1.0 <= abs(x) < 1e6:
        return f"{round(x, max(0, digits - 1 - math.floor(math.log10(abs(x))))):g}{unit}"
    return f"{x:.{digits}g}{unit}"


def _progress(completion: float) -> str:
    # only a closed path goes past 1: say laps rather than "110 % of the path"
    if completion > 1.0:
        return f"{completion:.2f} laps of the closed path"
    return f"{100 * completion:.1f} % of the path"


def _effort(s: dict[str, Any]) -> str:
    wheels = s.get("integral_wheel_speed_diff_sq_rad2ps")
    if wheels is not None:  # a differential drive steers by its wheel-speed difference
        return f"int steer^2 n/a, int (w_R - w_L)^2 {_fmt(wheels, ' rad^2/s')}"
    return f"int steer^2 {_fmt(s['integral_steer_sq_rad2s'], ' rad^2 s', none='n/a')}"


def format_summary(s: dict[str, Any]) -> str:
    """The summary as a few human lines (a failed run's tracking metrics are n/a)."""
    deg = 57.29577951308232
    return "\n".join(
        [
            f"{s['scenario']}: {s['controller']} on {s['plant']} ({s['vehicle']}): "
            f"{s['status']}, {s['reason']}",
            f"  offset      rms {_fmt(s['rms_offset_m'], ' mm', 1e3, none='n/a')}, "
            f"max {_fmt(s['max_abs_offset_m'], ' mm', 1e3, none='n/a')}, "
            f"settling to 2 cm {_fmt(s['settling_time_2cm_s'], ' s')}, "
            # overshoot is undefined (None) for a run that starts on the path
            f"overshoot {_fmt(s['overshoot_m'], ' mm', 1e3, none='n/a (started on the path)')}",
            f"  heading     rms {_fmt(s['rms_heading_error_rad'], ' deg', deg, none='n/a')}, "
            f"max {_fmt(s['max_abs_heading_error_rad'], ' deg', deg, none='n/a')}",
            f"  effort      {_effort(s)}, "
            f"max lateral accel {_fmt(s['max_abs_lateral_accel_mps2'], ' m/s^2', none='n/a')}",
            f"  progress    {_progress(s['path_completion'])} in "
            f"{s['end_time_s']:.2f} s simulated, {s['wall_time_s']:.2f} s wall "
            f"(real-time factor {_fmt(s['real_time_factor'], digits=3, none='n/a')})",
            f"  loop        {_loop(s)}",
        ]
    )


def _loop(s: dict) -> str:
    """How the control steps ran (an older summary does not say)."""
    if "compiled_steps" not in s:
        return "n/a"
    if s["compiled_steps"]:
        return "control steps compiled (ClosedLoop.advance)"
    return f"control steps in Python: {s['python_steps_reason']}"
