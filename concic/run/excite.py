"""Open-loop excitation for identification: a steering signal, the plant driven with it, a
run folder of what it did.

Signals (``SIGNALS``), each after a straight lead-in (the log then starts in
steady straight driving, the initial state identification assumes):

* ``chirp``: a logarithmic sine sweep from ``f_min_hz`` to ``f_max_hz``
  across the lateral/yaw (and roll) modes;
* ``prbs``: a pseudo-random binary sequence, +/- amplitude held for a random
  whole number of clock periods (``seeded``, explicit numpy Generator);
* ``steps``: steps up, down and back to zero, each held long enough to settle.

On a double-steer vehicle the rear axle gets its own signal, uncorrelated with the
front's (the chirp sweeps down while the front sweeps up; an independent PRBS; steps
a quarter period later), so the front and rear cornering stiffnesses can be told
apart. Single-steer layouts steer the front only.

Refusals: an amplitude beyond the steer limit, or one whose steady lateral
acceleration (linear 2-DOF (5.19)-(5.22), worst combination of the two axles)
would exceed ``GRIP_FRACTION`` of the grip bound mu g, where the tyres are no
longer in their linear range; a speed beyond the vehicle's maximum.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import ParameterError
from concic.core.types import BODY_SIGNALS, Plant, Pose2D, SteerCommand, signal_names
from concic.core.units import GRAVITY_MPS2
from concic.dynamics.linear import linear2
from concic.vehicles import Layout, Vehicle

SIGNALS = ("chirp", "prbs", "steps")
GRIP_FRACTION = 0.5
LEAD_IN_S = 1.0


@dataclass(frozen=True)
class Excitation:
    """An open-loop steering signal at constant speed; angles in radians."""

    signal: str
    amplitude_rad: float
    speed_mps: float
    duration_s: float
    dual: bool  # the rear axle steered by its own signal
    sample_dt_s: float = 0.01
    f_min_hz: float = 0.1
    f_max_hz: float = 4.0  # past CONCIC III's roll mode (~3 Hz: sqrt((K_phi - M_s g h)/I_x))
    prbs_clock_s: float = 0.25
    step_hold_s: float = 2.5
    seed: int = 0

    def times(self) -> np.ndarray:
        n = round((LEAD_IN_S + self.duration_s) / self.sample_dt_s)
        return self.sample_dt_s * np.arange(n + 1)

    def commands(self, t: np.ndarray) -> np.ndarray:
        """Steering commands [delta_f, delta_r] at times ``t``: shape (len(t), 2)."""
        tau = np.asarray(t, dtype=float) - LEAD_IN_S
        on = (tau >= 0) & (tau <= self.duration_s)
        rng = np.random.default_rng(self.seed)
        front = self._shape(tau, rng, rear=False)
        rear = self._shape(tau, rng, rear=True) if self.dual else np.zeros_like(tau)
        return self.amplitude_rad * np.column_stack([front, rear]) * on[:, None]

    def _shape(self, tau: np.ndarray, rng: np.random.Generator, rear: bool) -> np.ndarray:
        if self.signal == "chirp":
            f0, f1 = (self.f_max_hz, self.f_min_hz) if rear else (self.f_min_hz, self.f_max_hz)
            rate = math.log(f1 / f0) / self.duration_s
            s = np.clip(tau, 0.0, self.duration_s)
            phase = 2 * math.pi * f0 * (np.exp(rate * s) - 1.0) / rate
            # a raised-cosine fade over 0.5 s at each end: no steering jump at start or end
            fade = np.clip(np.minimum(s, self.duration_s - s) / 0.5, 0.0, 1.0)
            return np.sin(phase) * 0.5 * (1 - np.cos(math.pi * fade))
        if self.signal == "prbs":
            n_clock = math.ceil(self.duration_s / self.prbs_clock_s) + 1
            levels = np.empty(n_clock)
            level, k = 1.0 if rng.random() < 0.5 else -1.0, 0
            while k < n_clock:
                hold = int(rng.integers(1, 5))
                levels[k : k + hold] = level
                level, k = -level, k + hold
            index = np.clip(np.floor(tau / self.prbs_clock_s).astype(int), 0, n_clock - 1)
            return levels[index]
        # steps: +1, 0, -1, 0, ... each held step_hold_s; the rear a quarter cycle later
        phase = np.floor((tau / self.step_hold_s) - (1.0 if rear else 0.0)).astype(int) % 4
        return np.select([phase == 0, phase == 2], [1.0, -1.0], 0.0) * (tau >= 0)


def steady_lateral_accel_mps2(v: Vehicle, speed_mps: float, front_rad: float, rear_rad: float):
    """Steady a_y = V Omega of the linear 2-DOF model (5.19)-(5.22) for held steer angles."""
    a_mat, b_mat = linear2(v, speed_mps)
    x = -np.linalg.solve(a_mat, b_mat @ np.array([front_rad, rear_rad]))
    return float(speed_mps * x[1])


def make_excitation(
    v: Vehicle,
    signal: str = "chirp",
    speed_mps: float | None = None,
    amplitude_deg: float = 2.0,
    duration_s: float = 20.0,
    seed: int = 0,
    sample_dt_s: float = 0.01,
) -> Excitation:
    """A checked excitation for ``v``: within the steer limit and the grip bound."""
    if signal not in SIGNALS:
        raise ParameterError("signal", f"must be one of {', '.join(SIGNALS)}, got {signal!r}")
    if v.layout is Layout.DIFFDRIVE:
        raise ParameterError(
            "vehicle", f"{v.name} steers by its wheel speeds; excitation needs steered axles"
        )
    speed = v.nominal_speed_mps if speed_mps is None else speed_mps
    if not (math.isfinite(speed) and 0.0 < speed <= v.max_speed_mps):
        raise ParameterError(
            "speed", f"must be > 0 and <= max_speed_mps {v.max_speed_mps:g} m/s, got {speed!r}"
        )
    if not (math.isfinite(duration_s) and 2.0 <= duration_s <= 600.0):
        raise ParameterError("duration", f"must be >= 2 and <= 600 s, got {duration_s!r}")
    max_deg = math.degrees(v.max_steer_rad)
    if not (math.isfinite(amplitude_deg) and 0.0 < amplitude_deg <= max_deg):
        raise ParameterError(
            "amplitude_deg",
            f"must be > 0 and <= the steer limit {max_deg:.4g} deg of {v.name}, got "
            f"{amplitude_deg!r}",
        )
    amp = math.radians(amplitude_deg)
    dual = v.layout is Layout.DOUBLE_STEER
    combos = [(amp, amp), (amp, -amp), (amp, 0.0), (0.0, amp)] if dual else [(amp, 0.0)]
    a_y = max(abs(steady_lateral_accel_mps2(v, speed, f, r)) for f, r in combos)
    bound = GRIP_FRACTION * v.tyre_friction_coefficient * GRAVITY_MPS2
    if a_y > bound:
        largest = amplitude_deg * bound / a_y
        raise ParameterError(
            "amplitude_deg",
            f"{amplitude_deg:g} deg at {speed:g} m/s gives a steady lateral acceleration of "
            f"{a_y:.3g} m/s^2, beyond {GRIP_FRACTION:g} mu g = {bound:.3g} m/s^2 (linear tyre "
            f"range); at most {largest:.3g} deg",
        )
    return Excitation(signal, amp, speed, duration_s, dual, sample_dt_s=sample_dt_s, seed=seed)


@dataclass(frozen=True)
class ExcitationRun:
    """What the plant did: one row of body signals per sample (row 0: the reset state)."""

    vehicle: Vehicle
    plant: str
    excitation: Excitation
    time_s: np.ndarray
    signals: np.ndarray  # (n, len(BODY_SIGNALS))
    commands: np.ndarray  # (n, 2): the command held over the interval ending at each sample
    wall_time_s: float

    def signal(self, name: str) -> np.ndarray:
        return self.signals[:, BODY_SIGNALS.index(name)]


def drive(plant: Plant, v: Vehicle, ex: Excitation, plant_kind: str) -> ExcitationRun:
    """Drive ``plant`` open loop with ``ex`` (no controller), one sample per command interval."""
    start = time.perf_counter()
    dt = plant.physics_dt_s
    n_sub = round(ex.sample_dt_s / dt)
    if n_sub < 1 or abs(n_sub * dt - ex.sample_dt_s) > 1e-9 * ex.sample_dt_s:
        raise ParameterError(
            "sample_dt_s", f"must be a whole multiple of the physics step {dt:g} s"
        )
    t = ex.times()
    cmds = ex.commands(t[:-1])
    rows = np.empty((len(t), len(BODY_SIGNALS)))
    state = plant.reset(Pose2D(), ex.speed_mps)
    rows[0] = [float(getattr(state, s)) for s in BODY_SIGNALS]
    out = np.empty((n_sub, len(signal_names(plant.wheel_names))))
    for k, (d_f, d_r) in enumerate(cmds):
        plant.step(SteerCommand(float(d_f), float(d_r), speed_mps=ex.speed_mps), n_sub, out=out)
        rows[k + 1] = out[-1, : len(BODY_SIGNALS)]
    held = np.vstack([np.zeros((1, 2)), cmds])
    return ExcitationRun(v, plant_kind, ex, t, rows, held, time.perf_counter() - start)


def run_excitation(
    v: Vehicle, ex: Excitation, plant_kind: str = "mujoco", physics_dt_s: float = 0.001
) -> ExcitationRun:
    from concic.plants import make_plant

    return drive(make_plant(plant_kind, v, physics_dt_s), v, ex, plant_kind)


# --- files ------------------------------------------------------------------------------


def write_signal_csv(ex: Excitation, path: str | Path) -> Path:
    """The steering signal for a real vehicle: time_s, steer_front_cmd_rad, steer_rear_cmd_rad,
    speed_mps (constant)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = ex.times()
    cmds = ex.commands(t)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "steer_front_cmd_rad", "steer_rear_cmd_rad", "speed_mps"])
        for k in range(len(t)):
            row = (t[k], cmds[k, 0], cmds[k, 1], ex.speed_mps)
            w.writerow([repr(float(c)) for c in row])
    return path


def write_run(run: ExcitationRun, run_dir: str | Path) -> list[Path]:
    """A run folder as ``concic run`` writes one: run.rrd, summary.json, figures, and the log
    as CSV (``log.csv``, the documented columns of ``concic.io.logs``)."""
    from concic.io.figures import save_figure, time_figure
    from concic.io.provenance import git_revision
    from concic.io.recording import RunRecorder, VehicleGeometry
    from concic.run.series import signal_series

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    v, ex = run.vehicle, run.excitation
    written = []
    revision = git_revision()
    recorder = RunRecorder(
        run_dir / "run.rrd",
        recording_name=f"excite {v.name} {ex.signal}",
        geometry=VehicleGeometry.from_vehicle(v),
    )
    try:
        series = signal_series(run.time_s, run.signals, BODY_SIGNALS)
        series["steering/command/front_rad"] = (run.time_s, run.commands[:, 0])
        series["steering/command/rear_rad"] = (run.time_s, run.commands[:, 1])
        recorder.send_series(series)
        recorder.send_frames(run.time_s, run.signals, BODY_SIGNALS)
        recorder.log_text("meta/vehicle", json.dumps(v.to_dict(derived=True), indent=2))
        recorder.log_text("meta/excitation", json.dumps(asdict(ex), indent=2))
    finally:
        recorder.close()
    written.append(run_dir / "run.rrd")
    log = excitation_log(run, str(run_dir / "log.csv"))
    written.append(log.to_csv(run_dir / "log.csv"))
    figures = {
        "steering.png": (("front_steer_rad", "rear_steer_rad"), "steer angle (rad)"),
        "yaw_rate.png": (("yaw_rate_radps",), "yaw rate (rad/s)"),
        "lateral_accel.png": (("lateral_accel_mps2",), "lateral acceleration (m/s^2)"),
        "roll.png": (("roll_rad",), "roll (rad)"),
        "speed.png": (("forward_speed_mps",), "forward speed (m/s)"),
    }
    for name, (signals, label) in figures.items():
        fig, ax = time_figure(f"{v.name} on {run.plant}: {ex.signal} excitation", label)
        for s in signals:
            ax.plot(run.time_s, run.signal(s), label=s)
        ax.legend(loc="best")
        written.append(save_figure(fig, run_dir / name))
    a_y = run.signal("lateral_accel_mps2")
    summary: dict[str, Any] = {
        "kind": "excitation",
        "status": "completed",
        "vehicle": v.name,
        "plant": run.plant,
        "excitation": {**asdict(ex), "amplitude_deg": math.degrees(ex.amplitude_rad)},
        "samples": len(run.time_s),
        "sample_dt_s": ex.sample_dt_s,
        "max_abs_lateral_accel_mps2": float(np.max(np.abs(a_y))),
        "max_abs_yaw_rate_radps": float(np.max(np.abs(run.signal("yaw_rate_radps")))),
        "max_abs_roll_rad": float(np.max(np.abs(run.signal("roll_rad")))),
        "wall_time_s": run.wall_time_s,
        "git_revision": revision,
        "vehicle_parameters": v.to_dict(derived=True),
        "recording": str(run_dir / "run.rrd"),
        "log_csv": str(run_dir / "log.csv"),
        "figures": [str(p) for p in written if p.suffix == ".png"],
    }
    path = run_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    written.append(path)
    return written


def excitation_log(run: ExcitationRun, source: str) -> Any:
    """The run as a ``VehicleLog`` (what a logger on the vehicle would have written)."""
    from concic.io.logs import VehicleLog

    cols = {
        "steer_front_rad": run.signal("front_steer_rad"),
        "steer_rear_rad": run.signal("rear_steer_rad"),
        "speed_mps": run.signal("forward_speed_mps"),
        "yaw_rate_radps": run.signal("yaw_rate_radps"),
        "lateral_accel_mps2": run.signal("lateral_accel_mps2"),
        "roll_rad": run.signal("roll_rad"),
        "x_m": run.signal("x_m"),
        "y_m": run.signal("y_m"),
        "yaw_rad": run.signal("yaw_rad"),
    }
    return VehicleLog(source, run.time_s.copy(), {k: v.copy() for k, v in cols.items()})
