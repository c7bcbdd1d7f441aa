"""Model-vs-sim comparison: one open-loop steering manoeuvre, many models, one error table.

The "sim" side is any ``concic.core.types.Plant`` (the MuJoCo vehicle by default,
but an analytical plant works the same way, which is how the pipeline is
tested). The analytical side is the chapter-4 models:

* ``nonlinear4w``, ``nonlinear3``, ``nonlinear2``: the plants of
  ``concic.plants`` (four-wheel (4.1)-(4.21), bicycle 3-DOF (4.26)-(4.33),
  bicycle 2-DOF (4.34)-(4.36)), driven exactly like the sim;
* ``linear3``, ``linear2``: the linear models (4.41)-(4.45) with the
  first-order steering lag of (6.24)-(6.30), integrated here by exact
  zero-order-hold discretisation at constant forward speed, with the pose
  (psi, X, Y) integrated alongside. They do not go through a plant on purpose:
  an independent integration path is what lets a test catch a sim pipeline
  that misaligns commands and samples.

Every model gets the same steering *commands*, piecewise constant over the
sample interval ``sample_dt_s`` (command k holds on ``[t_k, t_(k+1))``), and
every trace is sampled at ``t_k = k * sample_dt_s`` with sample 0 the reset
state. Plants also get the manoeuvre's speed as their speed reference.

Metrics per output (``OUTPUTS``) against the sim: RMS error, peak error, RMS
over the sim's peak magnitude, correlation, and the steady-state value and its
relative error (``steady_rel_err = (model - sim) / |sim|``): for a step the
mean over the last part of the hold, for a sine the amplitude of the
least-squares fit at the input frequency over whole periods after the
transient (the steady-state gain), for the double lane change none (there is
no steady state; ``None`` in the JSON).

The verdict (``Tolerance``, issue 3's bounds) uses the same errors taken
relative to ``max(|sim value|, 0.1 x reference scale)`` (``reference_scales``):
identical to the plain relative errors except for outputs that are about zero
by symmetry, such as the yaw rate and roll of in-phase steer (the vehicle
crabs) or the lateral velocity of counter-phase steer with a close to b, whose
plain relative errors are ratios of round-off-sized numbers. The JSON keeps
both (``steady_rel_err``/``rms_over_peak`` and ``steady_err_over_scale``/
``rms_over_scale``).
"""

from __future__ import annotations

import csv
import importlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

from concic.core.errors import InputError, ParameterError
from concic.core.types import BODY_SIGNALS, Plant, SteerCommand
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import linear as lin
from concic.plants import PLANT_KINDS, make_plant
from concic.vehicles import Axle, Vehicle

MANOEUVRES = ("step", "sine", "double_lane_change", "ramp")
STEER_MODES = ("front", "rear", "both", "counter")
MODEL_KINDS = ("nonlinear4w", "nonlinear3", "nonlinear2", "linear3", "linear2")
LINEAR_KINDS = ("linear3", "linear2")
# Compared outputs, in plot order; X and Y make the path.
OUTPUTS = (
    "lateral_speed_mps",
    "yaw_rate_radps",
    "roll_rad",
    "lateral_accel_mps2",
    "x_m",
    "y_m",
)
TRACE_SIGNALS = (*OUTPUTS, "yaw_rad", "forward_speed_mps", "front_steer_rad", "rear_steer_rad")
# The JSON's flat keys (public interface, issue 3) -> (output, metric).
SUMMARY_KEYS = {
    "yaw_rate_steady_rel_err": ("yaw_rate_radps", "steady_rel_err"),
    "lateral_velocity_steady_rel_err": ("lateral_speed_mps", "steady_rel_err"),
    "roll_steady_rel_err": ("roll_rad", "steady_rel_err"),
    "yaw_rate_rms_over_peak": ("yaw_rate_radps", "rms_over_peak"),
    "lateral_velocity_rms_over_peak": ("lateral_speed_mps", "rms_over_peak"),
    "roll_rms_over_peak": ("roll_rad", "rms_over_peak"),
}
_NO_ROLL = ("nonlinear2", "linear2")
DEFAULT_STEP_AMPLITUDE_RAD = math.radians(2.0)
DEFAULT_SINE_FREQUENCY_HZ = 0.5
DEFAULT_RAMP_DURATION_S = 10.0


# --- manoeuvres ------------------------------------------------------------------


@dataclass(frozen=True)
class Manoeuvre:
    """An open-loop steering command sequence on one or both axles.

    ``shape(t)`` is the unit steering signal; ``[delta_f, delta_r] = amplitude
    * shape(t) * steer_map(mode)``, clipped to the vehicle's steer limit.
    """

    kind: str
    steer_mode: str
    amplitude_rad: float
    speed_mps: float
    start_s: float
    duration_s: float
    frequency_hz: float | None = None  # sine and double lane change
    steady_from_s: float | None = None  # start of the steady-state window (step, sine)
    max_steer_rad: float = math.pi / 2
    steer_limited: bool = False  # the requested amplitude was clipped to the limit
    lane_offset_m: float | None = None  # double lane change target (kinematic)

    def shape(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        tau = t - self.start_s
        if self.kind == "step":
            return (tau >= 0).astype(float)
        if self.kind == "ramp":
            return np.clip(tau / (self.duration_s - self.start_s), 0.0, 1.0)
        period = 1.0 / self.frequency_hz
        if self.kind == "sine":
            return np.where(tau >= 0, np.sin(2 * math.pi * tau / period), 0.0)
        return _lane_change_shape(tau, period, _yaws(self.steer_mode))

    def commands(self, t: np.ndarray) -> np.ndarray:
        """Steering commands [delta_f, delta_r] at times t, shape (len(t), 2)."""
        steer = self.amplitude_rad * self.shape(t)[:, None] * lin.steer_map(self.steer_mode).T
        return np.clip(steer, -self.max_steer_rad, self.max_steer_rad)


def _yaws(mode: str) -> bool:
    """Whether the mode turns the vehicle kinematically (in-phase steer only crabs)."""
    return mode != "both"


def _lane_change_shape(tau: np.ndarray, period: float, yaws: bool) -> np.ndarray:
    """Out, hold one period, back: full sine periods if the steer yaws, else half-sine pulses.

    A full sine period of yaw-producing steer turns the heading out and back,
    leaving a lateral offset; in-phase (crab) steer moves sideways only while
    held, so there a single-signed pulse does the lane change.
    """
    phase = tau / period
    out = np.zeros_like(tau)
    if yaws:
        first = (phase >= 0) & (phase < 1)
        second = (phase >= 2) & (phase < 3)
        out[first] = np.sin(2 * math.pi * phase[first])
        out[second] = -np.sin(2 * math.pi * (phase[second] - 2))
    else:
        first = (phase >= 0) & (phase < 1)
        second = (phase >= 2) & (phase < 3)
        out[first] = np.sin(math.pi * phase[first])
        out[second] = -np.sin(math.pi * (phase[second] - 2))
    return out


def _kinematic_lateral_offset(v: Vehicle, mode: str, speed: float, shape_fn, t_end: float) -> float:
    """Lateral offset at t_end of the linearised kinematic vehicle for a unit-amplitude shape.

    Kinematic double steer (4.46)-(4.51), small angles: Omega = V (d_f - d_r)/L,
    V_w = V (b d_f + a d_r)/L, Y' = V psi + V_w.
    """
    t = np.linspace(0.0, t_end, 4001)
    d_f, d_r = lin.steer_map(mode)[:, 0][:, None] * shape_fn(t)[None, :]
    a, b, wb = v.cg_to_front_m, v.cg_to_rear_m, v.wheelbase_m
    yaw_rate = speed * (d_f - d_r) / wb
    v_w = speed * (b * d_f + a * d_r) / wb
    psi = _cumtrapz(yaw_rate, t)
    return float(_cumtrapz(speed * psi + v_w, t)[-1])


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


def check_steer_mode(v: Vehicle, mode: str) -> None:
    if mode not in STEER_MODES:
        raise ParameterError("steer", f"must be one of {', '.join(STEER_MODES)}, got {mode!r}")
    axles = v.steered_axles
    need = {"front": {Axle.FRONT}, "rear": {Axle.REAR}}.get(mode, {Axle.FRONT, Axle.REAR})
    if not need <= set(axles):
        has = ", ".join(str(a) for a in axles) or "none"
        raise ParameterError(
            "steer",
            f"{v.name} ({v.layout}) steers only: {has}; {mode!r} needs {', '.join(sorted(need))}",
        )


def settle_time_s(v: Vehicle, speed: float) -> float:
    """Time for the slowest mode of the lagged 3-DOF model to decay to e^-8, within 1.5-30 s."""
    a_mat, _ = lin.linear3(v, speed)
    if v.steer_lag_s > 0:
        a_mat, _ = lin.with_steer_lag(a_mat, np.zeros((a_mat.shape[0], 2)), v.steer_lag_s)
    sigma = float(np.min(-np.real(np.linalg.eigvals(a_mat))))
    if not sigma > 0:
        raise ParameterError(
            "speed",
            f"{v.name} is unstable at {speed:g} m/s (linear 3-DOF eigenvalue with real part "
            f"{-sigma:.3g} 1/s); an open-loop comparison needs a stable vehicle",
        )
    return min(max(8.0 / sigma, 1.5), 30.0)


def make_manoeuvre(
    v: Vehicle,
    kind: str,
    speed_mps: float | None = None,
    steer_mode: str = "front",
    amplitude_rad: float | None = None,
    frequency_hz: float | None = None,
    duration_s: float | None = None,
    start_s: float = 0.5,
) -> Manoeuvre:
    """Build a manoeuvre with defaults scaled to the vehicle.

    * step: ``amplitude`` (default 2 deg) from ``start_s``, held until the
      slowest mode has settled (``settle_time_s``); the steady window is the
      last 25 % of the hold.
    * sine: ``amplitude`` (default 2 deg) at ``frequency_hz`` (default 0.5 Hz),
      the transient plus two whole periods for the steady-state gain.
    * double_lane_change: out, one period straight, back. The period (default)
      is the time to cover six body lengths; the amplitude (default) moves the
      linearised kinematic vehicle sideways by twice its body width (the
      ISO 3888-1 proportions of a 1.8 m wide car on a 3.5 m offset). An
      amplitude beyond the steer limit is clipped and ``steer_limited`` set.
    * ramp: steer rising linearly from zero at ``start_s`` to ``amplitude``
      (default three times the kinematic steer ``L mu g / V^2`` of a mu g turn,
      within the steer limit) at the end (default 10 s): a quasi-static sweep of
      lateral acceleration through tyre saturation. No steady state.
    """
    if kind not in MANOEUVRES:
        raise ParameterError("manoeuvre", f"must be one of {', '.join(MANOEUVRES)}, got {kind!r}")
    check_steer_mode(v, steer_mode)
    speed = v.nominal_speed_mps if speed_mps is None else float(speed_mps)
    if not (math.isfinite(speed) and 0 < speed <= v.max_speed_mps):
        raise ParameterError(
            "speed",
            f"must be in (0, {v.max_speed_mps:g}] m/s for {v.name}, got {speed!r}",
        )
    limit = v.max_steer_rad
    if amplitude_rad is not None and not (
        math.isfinite(amplitude_rad) and 0 < abs(amplitude_rad) <= limit
    ):
        raise ParameterError(
            "amplitude",
            f"must be nonzero with |amplitude| <= the steer limit {math.degrees(limit):.4g} deg, "
            f"got {math.degrees(amplitude_rad):.4g} deg",
        )
    if frequency_hz is not None and not (math.isfinite(frequency_hz) and 0 < frequency_hz <= 50):
        raise ParameterError("frequency", f"must be in (0, 50] Hz, got {frequency_hz!r}")
    if kind in ("step", "ramp") and frequency_hz is not None:
        raise ParameterError("frequency", "applies to sine and double_lane_change only")
    settle = settle_time_s(v, speed)

    lane_offset = None
    limited = False
    if kind == "step":
        amp = DEFAULT_STEP_AMPLITUDE_RAD if amplitude_rad is None else amplitude_rad
        length = settle / 0.75
        steady_from = start_s + 0.75 * length
        freq = None
    elif kind == "ramp":
        # to three times the kinematic steer of a mu g turn (or the steer limit): far past
        # the tyres' saturation, where the linear models keep rising
        mu_g = v.tyre_friction_coefficient * GRAVITY_MPS2
        amp = min(3.0 * v.wheelbase_m * mu_g / speed**2, limit)
        if amplitude_rad is not None:
            amp = amplitude_rad
        length = DEFAULT_RAMP_DURATION_S
        steady_from = freq = None
    elif kind == "sine":
        amp = DEFAULT_STEP_AMPLITUDE_RAD if amplitude_rad is None else amplitude_rad
        freq = DEFAULT_SINE_FREQUENCY_HZ if frequency_hz is None else frequency_hz
        period = 1.0 / freq
        transient = period * math.ceil(settle / period)
        steady_from = start_s + transient
        length = transient + 2 * period
    else:
        freq = speed / (6.0 * v.body_length_m) if frequency_hz is None else frequency_hz
        period = 1.0 / freq
        length = 3 * period + settle
        steady_from = None
        probe = Manoeuvre(kind, steer_mode, 1.0, speed, 0.0, 3 * period, freq)
        unit_offset = _kinematic_lateral_offset(v, steer_mode, speed, probe.shape, 2 * period)
        if amplitude_rad is None:
            lane_offset = 2.0 * v.body_width_m
            amp = lane_offset / unit_offset
        else:
            amp = amplitude_rad
            lane_offset = amp * unit_offset
        if abs(amp) > limit:
            amp, limited = math.copysign(limit, amp), True
            lane_offset = amp * unit_offset
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ParameterError("duration", f"must be > 0 s, got {duration_s!r}")
        length = duration_s - start_s
        if length <= 0:
            raise ParameterError(
                "duration",
                f"must exceed the start time {start_s:g} s, got {duration_s}",
            )
        if steady_from is not None and steady_from >= duration_s:
            steady_from = start_s + 0.75 * length
    return Manoeuvre(
        kind=kind,
        steer_mode=steer_mode,
        amplitude_rad=float(amp),
        speed_mps=speed,
        start_s=start_s,
        duration_s=start_s + length,
        frequency_hz=freq,
        steady_from_s=steady_from,
        max_steer_rad=limit,
        steer_limited=limited,
        lane_offset_m=lane_offset,
    )


# --- traces -----------------------------------------------------------------------


@dataclass(frozen=True)
class Trace:
    """One model's response on the common grid; ``signals`` holds ``TRACE_SIGNALS``."""

    model: str
    time_s: np.ndarray
    signals: dict[str, np.ndarray]
    has_roll: bool = True


def sample_times(m: Manoeuvre, sample_dt_s: float) -> np.ndarray:
    n = round(m.duration_s / sample_dt_s)
    return sample_dt_s * np.arange(n + 1)


def run_plant(
    plant: Plant, m: Manoeuvre, sample_dt_s: float, name: str, has_roll: bool = True
) -> Trace:
    """Drive ``plant`` through the manoeuvre on the closed loop, commands given from outside.

    The manoeuvre is open loop: a ``concic.run.closed_loop.ClosedLoop`` along a
    straight reference (the start heading, no end) holds each command for one
    sample. Sample 0 is the reset state; sample k (k >= 1) is the plant's
    signal row after the last physics step of interval k-1, i.e. at t_k.
    """
    from concic.paths.shapes import straight
    from concic.run.closed_loop import ClosedLoop

    dt = plant.physics_dt_s
    n_sub = round(sample_dt_s / dt)
    if n_sub < 1 or abs(n_sub * dt - sample_dt_s) > 1e-9 * sample_dt_s:
        raise InputError(
            "compare",
            "sample_dt_s",
            f"must be a whole multiple of the plant's physics step {dt:g} s, got {sample_dt_s:g}",
        )
    times = sample_times(m, sample_dt_s)
    cmds = m.commands(times[:-1])
    n_body = len(BODY_SIGNALS)
    rows = np.empty((len(times), n_body))
    reach_m = 2.0 * abs(m.speed_mps) * float(times[-1]) + 10.0
    loop = ClosedLoop(
        plant,
        straight(reach_m),
        getattr(plant, "vehicle", None),
        duration_s=float(times[-1]),
        control_dt_s=sample_dt_s,
        speed_mps=m.speed_mps,
        stop_at_path_end=False,
        physics_rows=True,
    )
    rows[0] = _body_row(loop.reset())
    for k, (d_f, d_r) in enumerate(cmds):
        result = loop.step(SteerCommand(float(d_f), float(d_r), speed_mps=m.speed_mps))
        rows[k + 1] = result.physics_rows[-1, :n_body]
    signals = {s: rows[:, BODY_SIGNALS.index(s)].copy() for s in TRACE_SIGNALS}
    return Trace(name, times, signals, has_roll)


def _body_row(obs: Any) -> np.ndarray:
    return np.array([float(getattr(obs.state, s)) for s in BODY_SIGNALS])


def linear_matrices(v: Vehicle, kind: str, speed: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(A, B, roll index or -1) of the lagged linear model; states V_w, Omega first."""
    if kind == "linear3":
        a_mat, b_mat = lin.linear3(v, speed)
        i_roll = lin.STATES_3DOF.index("roll_rad")
    elif kind == "linear2":
        a_mat, b_mat = lin.linear2(v, speed)
        i_roll = -1
    else:
        raise InputError("compare", "model", f"not a linear model: {kind!r}")
    if v.steer_lag_s > 0:
        a_mat, b_mat = lin.with_steer_lag(a_mat, b_mat, v.steer_lag_s)
    return a_mat, b_mat, i_roll


def run_linear(
    v: Vehicle, kind: str, m: Manoeuvre, sample_dt_s: float, substeps: int = 10
) -> Trace:
    """Exact zero-order-hold response of ``linear3``/``linear2`` at constant V = m.speed_mps.

    psi is integrated exactly as an extra linear state (psi' = Omega); X and Y
    (X' = V cos psi - V_w sin psi, Y' = V sin psi + V_w cos psi) by the
    trapezoidal rule on ``substeps`` sub-intervals per sample.
    """
    speed = m.speed_mps
    a_mat, b_mat, i_roll = linear_matrices(v, kind, speed)
    n, n_u = a_mat.shape[0], b_mat.shape[1]
    lagged = v.steer_lag_s > 0
    c_ay, d_ay = lin.lateral_accel_row(a_mat, b_mat, speed)
    # Augment with psi, then discretise [x; psi] under a held input.
    big = np.zeros((n + 1 + n_u, n + 1 + n_u))
    big[:n, :n] = a_mat
    big[n, 1] = 1.0
    big[:n, n + 1 :] = b_mat
    h = sample_dt_s / substeps
    phi = expm(big * h)
    ad, bd = phi[: n + 1, : n + 1], phi[: n + 1, n + 1 :]

    times = sample_times(m, sample_dt_s)
    cmds = m.commands(times[:-1])
    n_fine = len(cmds) * substeps + 1
    z = np.zeros((n_fine, n + 1))
    u_fine = np.repeat(cmds, substeps, axis=0)
    for j in range(n_fine - 1):
        z[j + 1] = ad @ z[j] + bd @ u_fine[j]
    v_w, psi = z[:, 0], z[:, n]
    x_dot = speed * np.cos(psi) - v_w * np.sin(psi)
    y_dot = speed * np.sin(psi) + v_w * np.cos(psi)
    x_pos, y_pos = _cumtrapz(x_dot, h * np.arange(n_fine)), _cumtrapz(y_dot, h * np.arange(n_fine))
    zs = z[::substeps]
    # The sample at t_k reports the command of the interval that ends there (as plants do).
    u_at = np.vstack([np.zeros((1, n_u)), cmds])
    if lagged:
        steer = zs[:, n - 2 : n]
    else:
        steer = u_at
    signals = {
        "lateral_speed_mps": zs[:, 0],
        "yaw_rate_radps": zs[:, 1],
        "roll_rad": zs[:, i_roll] if i_roll >= 0 else np.zeros(len(times)),
        "lateral_accel_mps2": zs[:, :n] @ c_ay + u_at @ d_ay,
        "x_m": x_pos[::substeps],
        "y_m": y_pos[::substeps],
        "yaw_rad": zs[:, n],
        "forward_speed_mps": np.full(len(times), speed),
        "front_steer_rad": steer[:, 0],
        "rear_steer_rad": steer[:, 1],
    }
    return Trace(kind, times, signals, has_roll=i_roll >= 0)


def validation_options(kind: str) -> dict[str, Any]:
    """Plant options for validation: the bicycle and kinematic plants integrate with the
    adaptive ``solve_ivp`` (error-controlled whatever the physics step), not the fixed-step
    RK4 runs use, so a model compared at its sample step is not judged by its integrator
    (the linear plants' zero-order hold is exact at any step)."""
    adaptive = kind in ("nonlinear3", "nonlinear2", "kinematic")
    return {"integrator": "solve_ivp"} if adaptive else {}


def model_available(kind: str) -> bool:
    """Whether the installed code provides the model (plants may still be under construction)."""
    if kind in LINEAR_KINDS:
        return True
    if kind not in PLANT_KINDS:
        return False
    module_name, factory = PLANT_KINDS[kind]
    try:
        module = importlib.import_module(module_name)
    except ImportError:
        return False
    return hasattr(module, factory)


def run_model(
    v: Vehicle, kind: str, m: Manoeuvre, sample_dt_s: float, physics_dt_s: float | None = None
) -> Trace:
    """The response of one model: a plant kind, or one of the linear models."""
    if kind in LINEAR_KINDS:
        return run_linear(v, kind, m, sample_dt_s)
    plant = make_plant(kind, v, physics_dt_s or sample_dt_s, **validation_options(kind))
    return run_plant(plant, m, sample_dt_s, kind, has_roll=kind not in _NO_ROLL)


# --- metrics ----------------------------------------------------------------------


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def steady_value(m: Manoeuvre, t: np.ndarray, y: np.ndarray) -> float | None:
    """Steady-state value (step: window mean) or sinusoidal amplitude (sine); None otherwise."""
    if m.steady_from_s is None:
        return None
    sel = t >= m.steady_from_s - 1e-9
    if m.kind == "step":
        return float(np.mean(y[sel]))
    # Least-squares fit y = c + s sin(wt) + k cos(wt) over whole periods: the gain at w.
    w = 2 * math.pi * m.frequency_hz
    tau = t[sel] - m.start_s
    basis = np.column_stack([np.ones_like(tau), np.sin(w * tau), np.cos(w * tau)])
    coef, *_ = np.linalg.lstsq(basis, y[sel], rcond=None)
    # The gain only; phase errors show in the RMS error and the correlation.
    return float(math.hypot(coef[1], coef[2]))


# Below this fraction of its reference scale a steady value or peak counts as "about zero".
SIGNIFICANCE = 0.1


def reference_scales(v: Vehicle, m: Manoeuvre) -> dict[str, float]:
    """Natural size of each output for a front steer of the manoeuvre's amplitude A.

    Kinematic steady turn: yaw rate V A / L, lateral acceleration V^2 A / L,
    roll M_s h a_y / (K_phi - M_s g h) (the steady roll of (4.43)); lateral
    velocity V A (the crab speed of in-phase steer). Errors in the verdict are
    taken relative to ``max(|sim value|, SIGNIFICANCE * scale)``, so an output
    that is about zero by symmetry (yaw rate under in-phase steer, V_w under
    counter-phase steer of a vehicle with a = b) is judged by its absolute
    error against the scale, not by a relative error of a near-zero number.
    """
    amp, speed = abs(m.amplitude_rad), m.speed_mps
    a_y = speed**2 * amp / v.wheelbase_m
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    return {
        "lateral_speed_mps": speed * amp,
        "yaw_rate_radps": speed * amp / v.wheelbase_m,
        "roll_rad": ms_h * a_y / (v.roll_stiffness_nm_per_rad - ms_h * GRAVITY_MPS2),
        "lateral_accel_mps2": a_y,
    }


def output_metrics(
    m: Manoeuvre, t: np.ndarray, sim: np.ndarray, model: np.ndarray, scale_ref: float | None = None
) -> dict:
    """Error metrics of one output; ``scale_ref`` (``reference_scales``) adds the floored ones."""
    err = model - sim
    rms = float(np.sqrt(np.mean(err**2)))
    peak_sim = float(np.max(np.abs(sim)))
    scale = max(peak_sim, float(np.max(np.abs(model))))
    if np.std(sim) > 0 and np.std(model) > 0:
        corr = float(np.corrcoef(sim, model)[0, 1])
    else:
        corr = None
    ss_sim, ss_model = steady_value(m, t, sim), steady_value(m, t, model)
    rel = None
    # A steady value at round-off level of the signal has no meaningful relative error.
    if ss_sim is not None and abs(ss_sim) > 1e-9 * max(scale, 1e-300):
        rel = (ss_model - ss_sim) / abs(ss_sim)
    out = {
        "rms_error": rms,
        "peak_error": float(np.max(np.abs(err))),
        "rms_over_peak": rms / peak_sim if peak_sim > 0 else None,
        "correlation": corr,
        "steady_sim": ss_sim,
        "steady_model": ss_model,
        "steady_rel_err": rel,
    }
    if scale_ref is not None:
        floor = SIGNIFICANCE * scale_ref
        out["reference_scale"] = scale_ref
        # a signal that never moves in either (a straight, steady log): nothing to scale by,
        # no relative error to state
        scale = max(peak_sim, floor)
        out["rms_over_scale"] = rms / scale if scale > 0 else None
        out["steady_err_over_scale"] = (
            None if ss_sim is None or scale <= 0 else (ss_model - ss_sim) / max(abs(ss_sim), floor)
        )
    return out


@dataclass(frozen=True)
class Tolerance:
    """Adequacy bounds (issue 3's validation bounds): steady-state relative errors, RMS/peak.

    Checked on the floored metrics (``steady_err_over_scale``, ``rms_over_scale``):
    the same as the plain relative ones unless the sim's value is about zero.
    """

    yaw_rate_steady: float = 0.03
    lateral_velocity_steady: float = 0.05
    roll_steady: float = 0.10
    rms_over_peak: float = 0.10

    def checks(self) -> tuple[tuple[str, str, float], ...]:
        return (
            ("yaw_rate_radps", "steady_err_over_scale", self.yaw_rate_steady),
            ("lateral_speed_mps", "steady_err_over_scale", self.lateral_velocity_steady),
            ("roll_rad", "steady_err_over_scale", self.roll_steady),
            ("yaw_rate_radps", "rms_over_scale", self.rms_over_peak),
            ("lateral_speed_mps", "rms_over_scale", self.rms_over_peak),
            ("roll_rad", "rms_over_scale", self.rms_over_peak),
        )


@dataclass(frozen=True)
class ModelResult:
    model: str
    outputs: dict[str, dict]  # output -> metrics; roll is None for models without roll
    path: dict[str, float]
    adequate: bool
    failed: tuple[str, ...]  # "output:metric" over the tolerance

    def summary(self) -> dict[str, float | None]:
        out = {}
        for key, (output, metric) in SUMMARY_KEYS.items():
            per = self.outputs.get(output)
            out[key] = None if per is None else per[metric]
        return out


def compare_traces(
    vehicle: Vehicle, m: Manoeuvre, sim: Trace, model: Trace, tol: Tolerance
) -> ModelResult:
    """Metrics of ``model`` against ``sim`` on their common grid, and the verdict."""
    if sim.time_s.shape != model.time_s.shape or not np.allclose(sim.time_s, model.time_s):
        raise ValueError(f"traces {sim.model} and {model.model} are not on the same time grid")
    t = sim.time_s
    scales = reference_scales(vehicle, m)
    outputs: dict[str, Any] = {}
    for name in OUTPUTS:
        if name == "roll_rad" and not (model.has_roll and sim.has_roll):
            outputs[name] = None
            continue
        outputs[name] = output_metrics(
            m, t, sim.signals[name], model.signals[name], scales.get(name)
        )
    dist = np.hypot(
        model.signals["x_m"] - sim.signals["x_m"], model.signals["y_m"] - sim.signals["y_m"]
    )
    travelled = float(np.sum(np.hypot(np.diff(sim.signals["x_m"]), np.diff(sim.signals["y_m"]))))
    path = {
        "rms_position_error_m": float(np.sqrt(np.mean(dist**2))),
        "peak_position_error_m": float(np.max(dist)),
        "final_position_error_m": float(dist[-1]),
        "peak_over_distance": float(np.max(dist)) / travelled if travelled > 0 else None,
    }
    failed = []
    for output, metric, bound in tol.checks():
        per = outputs.get(output)
        if per is None or per[metric] is None:
            continue  # not modelled (roll of a 2-DOF model) or no steady state (lane change)
        if not abs(per[metric]) <= bound:
            failed.append(f"{output}:{metric}")
    return ModelResult(model.model, outputs, path, not failed, tuple(failed))


def departure_accel_mps2(sim: Trace, model: Trace, tolerance: float) -> float | None:
    """The sim's lateral acceleration where the model's first departs from it by more than
    ``tolerance`` (relative), or None if it never does.

    For a ramp steer this is where a model stops describing the vehicle: the thesis puts
    the linear models' limit near 0.3 g (tyres linear up to about 4 deg, 4.1-4.2). Samples
    below 0.05 g are skipped (their relative errors are ratios of small numbers).
    """
    a_sim = sim.signals["lateral_accel_mps2"]
    a_model = model.signals["lateral_accel_mps2"]
    floor = 0.05 * GRAVITY_MPS2
    for a, b in zip(a_sim, a_model, strict=True):
        if abs(a) >= floor and abs(b - a) > tolerance * abs(a):
            return float(abs(a))
    return None


# --- the whole comparison -------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    vehicle: Vehicle
    manoeuvre: Manoeuvre
    sim_kind: str
    sim: Trace
    traces: dict[str, Trace]
    results: dict[str, ModelResult]
    tolerance: Tolerance
    unavailable: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        m = self.manoeuvre
        models = {}
        for name, res in self.results.items():
            models[name] = {
                **res.summary(),
                "adequate": res.adequate,
                "failed": list(res.failed),
                "outputs": res.outputs,
                "path": res.path,
            }
        return {
            "vehicle": self.vehicle.name,
            "manoeuvre": m.kind,
            "speed_mps": m.speed_mps,
            "steer": m.steer_mode,
            "sim": self.sim_kind,
            "amplitude_rad": m.amplitude_rad,
            "frequency_hz": m.frequency_hz,
            "duration_s": m.duration_s,
            "steer_limited": m.steer_limited,
            "lane_offset_m": m.lane_offset_m,
            "tolerance": {
                "yaw_rate_steady_rel_err": self.tolerance.yaw_rate_steady,
                "lateral_velocity_steady_rel_err": self.tolerance.lateral_velocity_steady,
                "roll_steady_rel_err": self.tolerance.roll_steady,
                "rms_over_peak": self.tolerance.rms_over_peak,
            },
            "adequate_models": [n for n, r in self.results.items() if r.adequate],
            "unavailable_models": list(self.unavailable),
            "models": models,
        }


def parse_models(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [n for n in names if n not in MODEL_KINDS]
    if not names or bad:
        raise ParameterError(
            "models",
            f"must be a comma-separated list of {', '.join(MODEL_KINDS)}, got {text!r}",
        )
    return names


def compare(
    v: Vehicle,
    m: Manoeuvre,
    sim_kind: str = "mujoco",
    models: Sequence[str] | None = None,
    sample_dt_s: float = 0.01,
    sim_physics_dt_s: float = 0.001,
    tolerance: Tolerance | None = None,
    sim_plant: Plant | None = None,
    progress: Callable[[str], None] | None = None,
) -> Comparison:
    """Run the sim and every requested (default: every available) model; compare each to the sim."""
    tolerance = tolerance or Tolerance()
    if sim_plant is None:
        if sim_kind not in PLANT_KINDS:
            raise ParameterError(
                "sim", f"must be one of {', '.join(PLANT_KINDS)}, got {sim_kind!r}"
            )
        if not model_available(sim_kind):
            raise ParameterError(
                "sim", f"plant kind {sim_kind!r} is not available in this installation"
            )
        sim_plant = make_plant(sim_kind, v, sim_physics_dt_s, **validation_options(sim_kind))
    if models is None:
        chosen = [k for k in MODEL_KINDS if model_available(k)]
        unavailable = tuple(k for k in MODEL_KINDS if k not in chosen)
    else:
        missing = [k for k in models if not model_available(k)]
        if missing:
            raise ParameterError(
                "models", f"not available in this installation: {', '.join(missing)}"
            )
        chosen, unavailable = list(models), ()
    if progress:
        progress(f"sim {sim_kind}")
    sim = run_plant(sim_plant, m, sample_dt_s, sim_kind, has_roll=sim_kind not in _NO_ROLL)
    traces, results = {}, {}
    for kind in chosen:
        if progress:
            progress(kind)
        traces[kind] = run_model(v, kind, m, sample_dt_s)
        results[kind] = compare_traces(v, m, sim, traces[kind], tolerance)
    return Comparison(v, m, sim_kind, sim, traces, results, tolerance, unavailable)


# --- output files ----------------------------------------------------------------


def write_csv(out_dir: Path, c: Comparison) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    traces_path = out_dir / "traces.csv"
    runs = {"sim": c.sim, **c.traces}
    with traces_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s"] + [f"{name}/{s}" for name in runs for s in TRACE_SIGNALS])
        cols = [runs[name].signals[s] for name in runs for s in TRACE_SIGNALS]
        for k, t in enumerate(c.sim.time_s):
            w.writerow([f"{t:.6g}"] + [f"{col[k]:.9g}" for col in cols])
    metrics_path = out_dir / "metrics.csv"
    with metrics_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["model", "output", "metric", "value"])
        for name, res in c.results.items():
            for output, per in res.outputs.items():
                for metric, value in (per or {}).items():
                    w.writerow([name, output, metric, "" if value is None else f"{value:.9g}"])
            for metric, value in res.path.items():
                w.writerow([name, "path", metric, "" if value is None else f"{value:.9g}"])
            w.writerow([name, "verdict", "adequate", int(res.adequate)])
    json_path = out_dir / "comparison.json"
    json_path.write_text(json.dumps(c.to_dict(), indent=2))
    return [traces_path, metrics_path, json_path]


_LABELS = {
    "lateral_speed_mps": "lateral velocity V_w [m/s]",
    "yaw_rate_radps": "yaw rate Omega [rad/s]",
    "roll_rad": "roll phi [deg]",
    "lateral_accel_mps2": "lateral acceleration [m/s^2]",
}


def write_figures(out_dir: Path, c: Comparison) -> list[Path]:
    """Overlaid time histories (as the thesis's model-validation figures) and the paths."""
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    m = c.manoeuvre
    runs = {f"{c.sim_kind} (sim)": c.sim, **c.traces}
    styles = ["k-", "C0--", "C1-.", "C2:", "C3--", "C4-."]
    fig = Figure(figsize=(11, 9.5))
    axes = fig.subplots(3, 2, sharex=False)
    ax_steer = axes[0, 0]
    t = c.sim.time_s
    ax_steer.plot(t, np.degrees(m.commands(t)[:, 0]), "C7-", lw=1, label="front command")
    ax_steer.plot(t, np.degrees(m.commands(t)[:, 1]), "C8--", lw=1, label="rear command")
    ax_steer.plot(
        t, np.degrees(c.sim.signals["front_steer_rad"]), "k-", lw=1.5, label="front (sim)"
    )
    ax_steer.plot(t, np.degrees(c.sim.signals["rear_steer_rad"]), "k:", lw=1.5, label="rear (sim)")
    ax_steer.set_ylabel("steer angle [deg]")
    ax_steer.legend(fontsize=7)
    panels = [axes[0, 1], axes[1, 0], axes[1, 1], axes[2, 0]]
    for ax, output in zip(panels, _LABELS, strict=True):
        for (name, tr), style in zip(runs.items(), styles, strict=False):
            if output == "roll_rad" and not tr.has_roll:
                continue
            y = tr.signals[output]
            ax.plot(
                tr.time_s, np.degrees(y) if output == "roll_rad" else y, style, lw=1.2, label=name
            )
        ax.set_ylabel(_LABELS[output])
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    panels[0].legend(fontsize=7)
    ax_path = axes[2, 1]
    for (name, tr), style in zip(runs.items(), styles, strict=False):
        ax_path.plot(tr.signals["x_m"], tr.signals["y_m"], style, lw=1.2, label=name)
    ax_path.set_xlabel("X [m]")
    ax_path.set_ylabel("Y [m]")
    ax_path.grid(alpha=0.3)
    ax_steer.set_xlabel("time [s]")
    ax_steer.grid(alpha=0.3)
    fig.suptitle(
        f"{c.vehicle.name}: {m.kind}, {m.steer_mode} steer, "
        f"{math.degrees(m.amplitude_rad):.3g} deg, {m.speed_mps:g} m/s"
        + (" (assumed parameter set)" if c.vehicle.assumed else "")
    )
    fig.tight_layout()
    path = out_dir / "response.png"
    fig.savefig(path, dpi=90)

    fig = Figure(figsize=(11, 6.5))
    axes = fig.subplots(2, 2)
    for ax, output in zip(axes.flat, _LABELS, strict=True):
        for (name, tr), style in zip(c.traces.items(), styles[1:], strict=False):
            if output == "roll_rad" and not tr.has_roll:
                continue
            err = tr.signals[output] - c.sim.signals[output]
            ax.plot(t, np.degrees(err) if output == "roll_rad" else err, style, lw=1.2, label=name)
        ax.set_ylabel("error in " + _LABELS[output], fontsize=8)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"model minus {c.sim_kind}")
    fig.tight_layout()
    err_path = out_dir / "errors.png"
    fig.savefig(err_path, dpi=90)
    return [path, err_path]


def format_report(c: Comparison) -> str:
    m = c.manoeuvre
    lines = [
        f"{c.vehicle.name}: {m.kind}, {m.steer_mode} steer, amplitude "
        f"{math.degrees(m.amplitude_rad):.4g} deg, {m.speed_mps:g} m/s, {m.duration_s:.3g} s; "
        f"sim = {c.sim_kind}"
    ]
    if m.steer_limited:
        lines.append(
            f"  amplitude clipped to the steer limit {math.degrees(m.max_steer_rad):.4g} deg"
        )
    if m.lane_offset_m is not None:
        lines.append(
            f"  kinematic lane offset {m.lane_offset_m:.3g} m, period {1 / m.frequency_hz:.3g} s"
        )

    def pct(per, metric):
        x = None if per is None else per.get(metric)
        return "   n/a" if x is None else f"{100 * x:+6.2f}"

    lines.append(
        "  model        steady err % (yaw, V_w, roll)   RMS error % (yaw, V_w, roll)   verdict"
    )
    outs = ("yaw_rate_radps", "lateral_speed_mps", "roll_rad")
    for name, res in c.results.items():
        steady = " ".join(pct(res.outputs[o], "steady_err_over_scale") for o in outs)
        rms = " ".join(pct(res.outputs[o], "rms_over_scale") for o in outs)
        verdict = "adequate" if res.adequate else "NOT adequate: " + ", ".join(res.failed)
        lines.append(f"  {name:<12} {steady}      {rms}   {verdict}")
    lines.append(
        f"  (errors relative to the sim's value, or to {SIGNIFICANCE:g} x the output's reference "
        "scale where the sim's value is smaller; the JSON has both)"
    )
    if m.kind == "ramp":
        mu_g = c.vehicle.tyre_friction_coefficient * GRAVITY_MPS2
        peak = float(np.max(np.abs(c.sim.signals["lateral_accel_mps2"])))
        lines.append(
            f"  ramp: sim peak lateral acceleration {peak / GRAVITY_MPS2:.3f} g "
            f"({peak / mu_g:.3f} mu g, tyre model {c.vehicle.tyre_model})"
        )
        for name, tr in c.traces.items():
            a = departure_accel_mps2(c.sim, tr, c.tolerance.rms_over_peak)
            where = "never" if a is None else f"at {a / GRAVITY_MPS2:.3f} g"
            lines.append(
                f"    {name:<12} lateral acceleration departs by > "
                f"{100 * c.tolerance.rms_over_peak:g} % {where}"
            )
    if c.unavailable:
        lines.append(f"  not available in this installation: {', '.join(c.unavailable)}")
    return "\n".join(lines)
