"""Figures of one run, drawn like the thesis's figures 7.3-7.7 (matplotlib, Agg).

``offset.png``, ``orientation_error.png`` and ``steering.png`` (``wheel_speeds.png``
for a differential drive) against time (figure 7.7 a-c), ``speed.png``, and
``trajectory.png``: the path and the trace in the plane, with the offset along the path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def time_figure(title: str, ylabel: str):
    """A figure with one time axis, titled and labelled (not attached to pyplot)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6), dpi=110)
    ax = fig.subplots()
    ax.set_title(title)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best")


def save_figure(fig: Any, path: Path) -> Path:
    """Lay out and write ``fig`` to ``path``; returns the path."""
    fig.tight_layout()
    fig.savefig(path)
    return path


def write_figures(result: Any, run_dir: Path) -> list[Path]:
    """Write the run's figures into ``run_dir``; returns their paths."""
    return [save_figure(fig, run_dir / name) for name, fig in build_figures(result).items()]


def _along_path_m(result: Any) -> np.ndarray:
    """Arc length progressed from the start, unwrapped over the laps of a closed path."""
    s = np.asarray(result.s_m, dtype=float)
    if not result.path_closed or len(s) < 2:
        return s
    length = result.path_length_m
    ds = np.remainder(np.diff(s) + 0.5 * length, length) - 0.5 * length
    return s[0] + np.concatenate([[0.0], np.cumsum(ds)])


def build_figures(result: Any) -> dict[str, Any]:
    """The run's figures by file name (matplotlib Figures, not yet saved).

    ``offset.png``, ``orientation_error.png``; ``steering.png`` (steering
    angles) for a steered vehicle or ``wheel_speeds.png`` (commanded and
    actual drive-wheel speeds) for a differential drive, which has no steering
    angle; ``speed.png`` (reference, command and actual forward speed); and
    ``trajectory.png``: the path and trace in the plane above the offset
    against distance along the path, since at equal aspect a few centimetres
    of offset on a path metres long cannot be seen.
    """
    from concic.vehicles import Layout

    t = result.time_s
    label = f"{result.scenario.controller.name} on {result.scenario.plant}"
    out: dict[str, Any] = {}

    fig, ax = time_figure(f"Offset e_d ({result.scenario.name})", "offset e_d (m)")
    ax.plot(t, result.offset_m, label=label)
    ax.axhline(0.0, color="k", lw=0.6)
    _legend(ax)
    out["offset.png"] = fig

    fig, ax = time_figure("Orientation error e_theta", "e_theta (rad)")
    ax.plot(t, result.heading_error_rad, label=label)
    ax.axhline(0.0, color="k", lw=0.6)
    _legend(ax)
    out["orientation_error.png"] = fig

    if result.scenario.vehicle.layout is Layout.DIFFDRIVE:
        fig, ax = time_figure("Drive wheel speeds", "wheel speed (rad/s)")
        tc = result.control_time_s
        for j, side in enumerate(("left", "right")):
            name = f"wheel_speed_radps/drive_{side}"
            if name in result.signal_names:
                ax.plot(t, result.signal(name), label=f"{side} actual")
            ax.step(
                tc, result.wheel_speed_cmd_radps[:, j], "--", where="post", label=f"{side} command"
            )
        _legend(ax)
        out["wheel_speeds.png"] = fig
    else:
        fig, ax = time_figure("Steering angle", "steering angle (rad)")
        for name, style in (("front_steer_rad", "-"), ("rear_steer_rad", "--")):
            if name in result.signal_names:
                values = result.signal(name)
                if np.any(values != 0.0):
                    ax.plot(t, values, style, label=name.replace("_steer_rad", ""))
        ax.axhline(0.0, color="k", lw=0.6)
        _legend(ax)
        out["steering.png"] = fig

    fig, ax = time_figure("Forward speed", "speed (m/s)")
    ax.plot(t, result.signal("forward_speed_mps"), label="actual")
    ax.plot(t, result.speed_cmd_mps, "--", label="command")
    ax.step(result.control_time_s, result.speed_ref_mps, ":", where="post", label="reference")
    _legend(ax)
    out["speed.png"] = fig

    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 8.0), dpi=110)
    ax, ax_s = fig.subplots(2, 1, gridspec_kw={"height_ratios": (3, 1)})
    ax.plot(result.path_xy[:, 0], result.path_xy[:, 1], "--", color="tab:blue", label="path")
    ax.plot(result.signal("x_m"), result.signal("y_m"), color="tab:red", label="trace (CG)")
    ax.plot(result.signal("x_m")[:1], result.signal("y_m")[:1], "o", color="tab:red")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title(f"Path and trace ({result.status})")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    ax_s.plot(_along_path_m(result), 1e3 * result.offset_m, color="tab:red")
    ax_s.axhline(0.0, color="tab:blue", ls="--", lw=0.8)
    ax_s.set_xlabel("distance along the path s (m)")
    ax_s.set_ylabel("offset e_d (mm)")
    ax_s.set_title("Offset along the path (left of the path > 0)")
    ax_s.grid(True, alpha=0.3)
    out["trajectory.png"] = fig
    return out


LINE_STYLES = ("-", ":", "--", "-.")


def write_comparison(summaries: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """Overlay several runs, as the thesis's figure 7.7 overlays its two laws: offset,
    orientation error and steering angle against time, and the traces in the plane.

    Each run's series are read back from its ``run.rrd``; runs without one are skipped.
    """
    from matplotlib.figure import Figure

    from concic.io.recording import read_series

    runs = []
    for s in summaries:
        rrd = Path(s.get("run_dir", "")) / "run.rrd"
        if s.get("run_dir") and rrd.is_file():
            runs.append((f"{s['scenario']} ({s['controller']})", read_series(rrd)))
    if not runs:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    out = []
    panels = (
        ("offset.png", "Offset e_d", "offset e_d (m)", ("errors/offset_m",)),
        (
            "orientation_error.png",
            "Orientation error e_theta",
            "e_theta (rad)",
            ("errors/heading_error_rad",),
        ),
        ("steering.png", "Steering angle", "steering angle (rad)", ("steering/front_rad",)),
    )
    for file_name, title, ylabel, keys in panels:
        fig, ax = time_figure(title, ylabel)
        for i, (label, series) in enumerate(runs):
            for key in keys:
                if key in series:
                    t, values = series[key]
                    ax.plot(t, values, LINE_STYLES[i % len(LINE_STYLES)], label=label)
            rear = series.get("steering/rear_rad")
            if file_name == "steering.png" and rear is not None and np.any(rear[1] != 0.0):
                ax.plot(
                    rear[0],
                    rear[1],
                    LINE_STYLES[i % len(LINE_STYLES)],
                    lw=0.8,
                    label=f"{label} rear",
                )
        ax.axhline(0.0, color="k", lw=0.6)
        _legend(ax)
        out.append(save_figure(fig, out_dir / file_name))

    fig = Figure(figsize=(6.0, 6.0), dpi=110)
    ax = fig.subplots()
    for i, (label, series) in enumerate(runs):
        if "body/pose/x_m" in series:
            ax.plot(
                series["body/pose/x_m"][1],
                series["body/pose/y_m"][1],
                LINE_STYLES[i % len(LINE_STYLES)],
                label=label,
            )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title("Traces (CG)")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    out.append(save_figure(fig, out_dir / "trajectory.png"))
    return out
