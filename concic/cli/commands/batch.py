"""``concic batch SCENARIO... [--workers N]``: several runs in parallel, one comparison table.

Every scenario is validated before any run starts, so a refusal writes
nothing. The runs go through the sweeps' Dask executor (``concic.run.executor``):
each on a worker process of an embedded cluster (or ``--scheduler``), with its
own run folder, recording and summary, exactly as ``concic run``. ``--time-limit``
stops a run that takes longer (status ``timeout``) without holding up the others.
Ctrl-C stops every run; each still leaves its recording and a summary marked
``interrupted``, and no worker's traceback is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from concic.cli.commands.common import (
    add_executor_options,
    add_json_option,
    add_out_option,
    add_overrides_option,
    executor_settings,
    print_json,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "batch",
        help="run several scenarios in parallel and print one comparison table",
        description="Run scenarios in parallel processes; print their metrics side by side.",
    )
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario files")
    p.add_argument("--jobs", metavar="N", help="the same as --workers (kept for old scripts)")
    add_executor_options(p)
    p.add_argument("--plant", metavar="P", help="override every scenario's plant")
    p.add_argument(
        "--controllers",
        metavar="C1,C2,...",
        help="run every scenario once per controller (each from its own defaults)",
    )
    add_overrides_option(p, "override a field in every scenario (repeatable)")
    add_out_option(p, "output root (default: each scenario's output_dir)")
    add_json_option(p, "print the summaries as a JSON list")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(handler=_run)


def run_one(
    path: str,
    controller: str | None,
    overrides: list[str],
    plant: str | None,
    out: str | None,
    figures: bool,
):
    """Worker: one run in its own process; returns its summary."""
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario

    scenario = load_scenario(path, overrides, plant=plant, controller=controller)
    result = run_scenario(scenario, out_dir=out or scenario.output_dir, figures=figures)
    summary = dict(result.summary)
    summary["run_dir"] = str(result.run_dir)
    summary["controller_params"] = flat_params(scenario.controller.params)
    return summary


def flat_params(params: Any, prefix: str = "") -> dict[str, Any]:
    """A controller's parameter table with nested tables as dotted keys."""
    out: dict[str, Any] = {}
    for key, value in dict(params).items():
        if isinstance(value, dict):
            out.update(flat_params(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def run_batch(
    paths: list[str],
    *,
    jobs: int | None = None,
    overrides: list[str] = (),  # type: ignore[assignment]
    plant: str | None = None,
    out: str | None = None,
    figures: bool = True,
    controllers: list[str] | None = None,
    scheduler: str | None = None,
    time_limit_s: float | None = None,
) -> list[dict[str, Any]]:
    """Validate every run, then run them on ``jobs`` Dask workers (or the cluster at
    ``scheduler``); summaries in input order.

    With ``controllers``, every scenario runs once per controller (scenario-major order).
    A run that raises, outlives ``time_limit_s`` or loses its worker for good is a summary
    with status ``error`` or ``timeout``; Ctrl-C raises KeyboardInterrupt only when no run
    left a summary.
    """
    from concic.core.errors import InputError
    from concic.run.executor import Executor, Task
    from concic.run.scenario import load_scenario

    runs = [(p, c) for p in paths for c in (controllers or [None])]
    # refuse before anything runs; a run that leaves no summary of its own is still named
    # by its controller and plant in the table
    loaded = [load_scenario(p, overrides, plant=plant, controller=c) for p, c in runs]
    if jobs is not None and jobs < 1:
        raise InputError("--jobs", "N", f"must be an integer >= 1, got {jobs}")
    workers = None if scheduler is not None else min(jobs or os.cpu_count() or 1, len(runs))
    tasks = [
        Task(f"batch-{i}", run_one, (p, c, list(overrides), plant, out, figures))
        for i, (p, c) in enumerate(runs)
    ]
    summaries: dict[str, dict[str, Any]] = {}

    def keep(outcome: Any) -> bool:
        i = int(outcome.key.split("-")[1])
        if isinstance(outcome.value, dict):  # ok, or interrupted with its summary
            summaries[outcome.key] = outcome.value
        else:
            summaries[outcome.key] = {
                "scenario": runs[i][0],
                "controller": loaded[i].controller.name,
                "plant": loaded[i].plant,
                "status": outcome.status,
                "reason": str(outcome.value),
            }
        return summaries[outcome.key].get("status") not in ("completed", "left_path")

    interrupted = False
    with Executor(workers, scheduler, time_limit_s, progress=True, label="runs") as executor:
        where = scheduler or f"{executor.workers} local workers"
        print(f"concic batch: {len(tasks)} runs on {where}; dashboard {executor.dashboard_link}",
              file=sys.stderr)  # fmt: skip
        try:
            executor.run(tasks, keep)
        except KeyboardInterrupt:
            interrupted = True
    if interrupted and not summaries:
        raise KeyboardInterrupt
    results = []
    for task, (path, _) in zip(tasks, runs, strict=True):
        results.append(
            summaries.get(
                task.key,
                {"scenario": path, "status": "interrupted", "reason": "not started: interrupted"},
            )
        )
    return results


COLUMNS = (
    ("scenario", "scenario", "{}"),
    ("controller", "controller", "{}"),
    ("plant", "plant", "{}"),
    ("status", "status", "{}"),
    ("rms_offset_m", "rms e_d mm", "{:.1f}", 1e3),
    ("max_abs_offset_m", "max e_d mm", "{:.1f}", 1e3),
    ("rms_heading_error_rad", "rms e_th deg", "{:.2f}", 57.29577951308232),
    ("settling_time_2cm_s", "settle s", "{:.2f}"),
    ("overshoot_m", "overshoot mm", "{:.1f}", 1e3),
    ("integral_steer_sq_rad2s", "int d^2", "{:.3g}"),
    ("integral_wheel_speed_diff_sq_rad2ps", "int dw^2", "{:.3g}"),
    ("max_abs_lateral_accel_mps2", "max a_y", "{:.2f}"),
    ("path_completion", "done %", "{:.0f}", 100.0),
    ("real_time_factor", "RTF", "{:.1f}"),
)


# columns shown even when every run's value is missing (n/a): the steered runs' metrics
COLUMNS_ALWAYS = frozenset(c[0] for c in COLUMNS) - {"integral_wheel_speed_diff_sq_rad2ps"}


def _param_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value).replace(" ", "")


def differing_params(summaries: list[dict[str, Any]]) -> list[str]:
    """Per run, the controller parameters that are not the same in every run ("g=0.3").

    A parameter one run sets and another leaves at its default differs too.
    """
    tables = [s.get("controller_params") or {} for s in summaries]
    keys = sorted({k for t in tables for k in t})
    missing = object()
    differ = [k for k in keys if len({repr(t.get(k, missing)) for t in tables}) > 1]
    if not differ:
        return [""] * len(tables)
    cells = [" ".join(f"{k}={_param_text(t[k])}" for k in differ if k in t) for t in tables]
    return [cell or "(defaults)" for cell in cells]


def format_table(summaries: list[dict[str, Any]]) -> str:
    """One row per run, metrics side by side, aligned columns.

    The controller parameters that differ between runs (a g sweep of one law) get a
    ``params`` column after the controller's name; columns no run has a value for (the
    wheel-speed effort of steered runs only) are left out.
    """
    params = differing_params(summaries)
    columns = list(COLUMNS)
    if any(params):
        columns.insert(2, ("_params", "params", "{}"))
    columns = [
        c
        for c in columns
        if c[0] == "_params"
        or c[0] in COLUMNS_ALWAYS
        or any(s.get(c[0]) is not None for s in summaries)
    ]
    rows = [[c[1] for c in columns]]
    for s, param_cell in zip(summaries, params, strict=True):
        row = []
        for key, _, fmt, *scale in columns:
            if key == "_params":
                row.append(param_cell)
                continue
            value = s.get(key)
            if value is None:
                row.append("-" if key in s or s.get("status") == "failed" else "")
            elif isinstance(value, int | float) and not isinstance(value, bool):
                row.append(fmt.format(value * (scale[0] if scale else 1.0)))
            else:
                row.append(str(value))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(columns))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


# a differential drive's recording: the held wheel-speed commands and the wheels' speeds
WHEEL_COMMAND_KEYS = ("steering/wheel_command/left_radps", "steering/wheel_command/right_radps")
WHEEL_SPEED_KEYS = ("tyres/wheel_speed_radps/drive_left", "tyres/wheel_speed_radps/drive_right")


def wheel_speed_figure(runs: list[tuple[str, dict[str, tuple[Any, Any]]]]) -> Any | None:
    """Drive-wheel speeds against time, overlaid: a differential drive steers by them, so
    this is its version of the steering-angle overlay (which reads 0 for it). One line
    style per run, one colour per side; the commands thin and stepped, as they are held.

    ``runs``: (label, series read back from the recording); runs without wheel-speed
    commands (steered vehicles) are left out. None when no run is a differential drive.
    """
    from concic.io.figures import LINE_STYLES, time_figure

    drives = [(label, s) for label, s in runs if all(k in s for k in WHEEL_COMMAND_KEYS)]
    if not drives:
        return None
    fig, ax = time_figure("Drive wheel speeds", "wheel speed (rad/s)")
    for i, (label, series) in enumerate(drives):
        style = LINE_STYLES[i % len(LINE_STYLES)]
        for side, colour, speed_key, cmd_key in zip(
            ("left", "right"), ("C0", "C1"), WHEEL_SPEED_KEYS, WHEEL_COMMAND_KEYS, strict=True
        ):
            if speed_key in series:
                t, w = series[speed_key]
                ax.plot(t, w, style, color=colour, label=f"{label} {side}")
            t, w = series[cmd_key]
            (cmd,) = ax.step(t, w, style, where="post", color=colour, lw=0.7, alpha=0.6)
            cmd.set_gid(f"{label} {side} command")  # kept out of the legend: one entry below
    ax.plot([], [], "-", color="0.4", lw=0.7, alpha=0.6, label="thin: commands")
    ax.legend(loc="best", fontsize="x-small")
    return fig


def write_wheel_speed_comparison(summaries: list[dict[str, Any]], out_dir: Path) -> Path | None:
    """``wheel_speeds.png`` beside the batch's other overlays when a run is a differential
    drive (read back from each run's ``run.rrd``, as ``write_comparison`` does)."""
    from concic.io.figures import save_figure
    from concic.io.recording import read_series

    runs = []
    for s in summaries:
        rrd = Path(s.get("run_dir", "")) / "run.rrd"
        if s.get("run_dir") and rrd.is_file():
            runs.append((f"{s['scenario']} ({s['controller']})", read_series(rrd)))
    fig = wheel_speed_figure(runs)
    if fig is None:
        return None
    out_dir.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, out_dir / "wheel_speeds.png")


def _controller_list(text: str | None) -> list[str] | None:
    if text is None:
        return None
    from concic.core.errors import InputError

    names = [c.strip() for c in text.split(",")]
    if not all(names):
        raise InputError("--controllers", "C1,C2,...", f"empty name in {text!r}")
    return names


def _run(args: argparse.Namespace) -> int:
    settings = executor_settings(args)
    if args.jobs is not None:
        if args.workers is not None:
            from concic.core.errors import InputError

            raise InputError("--jobs", "N", "give --workers or --jobs, not both")
        args.workers = args.jobs
        settings = executor_settings(args)
    summaries = run_batch(
        args.scenarios,
        jobs=settings["workers"],
        scheduler=settings["scheduler"],
        time_limit_s=settings["time_limit_s"],
        overrides=args.overrides,
        plant=args.plant,
        out=args.out,
        figures=not args.no_figures,
        controllers=_controller_list(args.controllers),
    )
    comparison = []
    if not args.no_figures and len(summaries) > 1:
        import time

        from concic.io.figures import write_comparison

        root = Path(args.out or "runs")
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        comparison = write_comparison(summaries, root / "batch" / stamp)
        wheels = write_wheel_speed_comparison(summaries, root / "batch" / stamp)
        comparison += [wheels] if wheels is not None else []
    if args.json:
        print_json(summaries)
    else:
        print(format_table(summaries))
        if comparison:
            print(f"  comparison figures: {comparison[0].parent}/")
        for s in summaries:
            if "run_dir" in s:
                print(f"  {s['scenario']} ({s['controller']}): {s['run_dir']}")
            if s.get("status") not in ("completed", "left_path"):
                print(f"  {s['scenario']}: {s.get('status')}: {s.get('reason')}", file=sys.stderr)
    bad = [s for s in summaries if s.get("status") not in ("completed", "left_path")]
    if any(s.get("status") == "interrupted" or "interrupted" in s.get("reason", "") for s in bad):
        return 130
    return 3 if bad else 0
