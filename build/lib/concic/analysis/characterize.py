"""Dynamic characterisation of a vehicle at one forward speed (thesis chapter 5).

Answers "which model does this vehicle need at this speed?" with the numbers
the thesis defines:

- the roll number N_roll = M_s^2 h^2 / (I_x M) (5.17): when it is small the
  3-DOF model's roll pole pair is nearly cancelled by a zero pair sharing the
  factor F(s) = I_x s^2 + D_phi s + (K_phi - M_s g h) (5.18), and the 2-DOF
  model (5.19)-(5.22) is enough;
- the stability factor, steer class and characteristic / critical speed;
- the velocity constant lambda_v = -(C_f + C_r)/(M V) and the yaw eigenvalue
  lambda_y = -(a^2 C_f + b^2 C_r)/(I_z V) (5.24)-(5.26), the two eigenvalues of
  the neutral-steer vehicle, and the yaw number N_yaw = lambda_y / lambda_v
  (5.35);
- the eigenvalues of both linear models and the transfer functions from each
  steering input to lateral speed, yaw rate and roll (python-control).

The recommendation compares the lateral/yaw decay rates against the bandwidth
of the path-tracking loop that will be closed around the vehicle; see
:func:`path_loop_bandwidth_radps`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import BadCoefficients

from concic.core.errors import ParameterError
from concic.dynamics.linear import (
    INPUTS_2,
    STATES_3DOF,
    linear2,
    linear3,
)
from concic.vehicles import Axle, Layout, Vehicle

ROLL_NUMBER_LIMIT = 0.2
"""Above this roll number the 3-DOF model is recommended.

The thesis calls CONCIC III's 0.15 small enough for the pole-zero cancellation
of (5.18) and the 2-DOF model; the passenger cars of section 5.4 (about 0.55)
are not. The limit sits between them; the reported yaw-rate mismatch between
the two models lets the user judge a vehicle close to it.
"""

TIME_SCALE_SEPARATION = 10.0
"""A decade between the slowest lateral/yaw mode and the path loop bandwidth.

With that separation the lateral/yaw transients have decayed to e^-10 of
their start within one path-loop time constant, so the path loop sees the
kinematic (no-slip) vehicle; this is the usual singular-perturbation margin.
"""

# Transfer-function outputs: state index in the 3-DOF layout; roll is not in the 2-DOF model.
TF_OUTPUTS = {"lateral_speed_mps": 0, "yaw_rate_radps": 1, "roll_rad": 3}
assert STATES_3DOF[3] == "roll_rad" and STATES_3DOF[1] == "yaw_rate_radps"


def check_speed(speed_mps: float, parameter: str = "speed") -> float:
    """The forward speed every linear model needs: finite and > 0."""
    if not (isinstance(speed_mps, int | float) and math.isfinite(speed_mps) and speed_mps > 0):
        raise ParameterError(parameter, f"must be a finite number > 0 m/s, got {speed_mps!r}")
    return float(speed_mps)


def check_layout(vehicle: Vehicle, parameter: str = "vehicle") -> None:
    """The chapter 5-6 models are bicycle models driven by steering angles."""
    if vehicle.layout is Layout.DIFFDRIVE:
        raise ParameterError(
            parameter,
            f"{vehicle.name!r} is a diffdrive vehicle with no steered axle; the chapter 5-6 "
            "models need layout double_steer, tricycle or car",
            field="layout",
        )


def steer_inputs(vehicle: Vehicle) -> tuple[str, ...]:
    """Names of the steering inputs this vehicle actually has (front, and rear if steered)."""
    names = {Axle.FRONT: INPUTS_2[0], Axle.REAR: INPUTS_2[1]}
    return tuple(names[axle] for axle in vehicle.steered_axles)


# --- characterisation numbers (5.17), (5.24)-(5.26), (5.35) --------------------------------


def velocity_constant_per_s(v: Vehicle, speed_mps: float) -> float:
    """lambda_v = -(C_f + C_r)/(M V) (5.24): the lateral-speed eigenvalue at neutral steer."""
    c_sum = v.cornering_stiffness_front_n_per_rad + v.cornering_stiffness_rear_n_per_rad
    return -c_sum / (v.mass_kg * speed_mps)


def yaw_eigenvalue_per_s(v: Vehicle, speed_mps: float) -> float:
    """lambda_y = -(a^2 C_f + b^2 C_r)/(I_z V) (5.25): the yaw eigenvalue at neutral steer."""
    return -_yaw_moment_stiffness(v) / (v.yaw_inertia_kgm2 * speed_mps)


def yaw_number(v: Vehicle) -> float:
    """N_yaw = lambda_y/lambda_v = M (a^2 C_f + b^2 C_r)/(I_z (C_f + C_r)) (5.35); speed-free."""
    c_sum = v.cornering_stiffness_front_n_per_rad + v.cornering_stiffness_rear_n_per_rad
    return v.mass_kg * _yaw_moment_stiffness(v) / (v.yaw_inertia_kgm2 * c_sum)


def _yaw_moment_stiffness(v: Vehicle) -> float:
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    return (
        a * a * v.cornering_stiffness_front_n_per_rad + b * b * v.cornering_stiffness_rear_n_per_rad
    )


def path_loop_bandwidth_radps(v: Vehicle, speed_mps: float) -> float:
    """Bandwidth of a path-tracking loop closed on the kinematic slow subsystem: V/L.

    The slow subsystem of the error dynamics (7.19)-(7.25) is the kinematic
    pair e_d' = V e_theta, e_theta' = (V/L) delta. Posed per unit distance
    travelled it is a double integrator, and the LQR of (7.30)-(7.36) on it has
    the speed-free gains k_1 = sqrt(q_1/R), k_2 = sqrt(q_2/R + 2 L k_1)
    (equations.md). Closing delta = -(k_1 e_d + k_2 e_theta) gives, in time,

        s^2 + (V k_2 / L) s + V^2 k_1 / L = 0,
        omega_n = V sqrt(k_1/L),   zeta = k_2 / (2 sqrt(k_1 L)).

    The reference weighting prices one wheelbase of offset like one radian of
    steer (q_1/R = 1/L^2) and leaves e_theta free (q_2 = 0): k_1 = 1/L, so
    zeta = 1/sqrt(2) and omega_n = V/L, which for zeta = 1/sqrt(2) is also the
    -3 dB bandwidth. Physically: the loop corrects an offset within about one
    wheelbase of travel, the tightest a vehicle can follow with its own
    geometry. A user whose controller is faster or slower passes its bandwidth
    explicitly (``concic characterize --path-bandwidth``).
    """
    return speed_mps / v.wheelbase_m


# --- models ---------------------------------------------------------------------------------


def sorted_eigenvalues(a_mat: np.ndarray) -> list[list[float]]:
    """Eigenvalues as [real, imag] pairs, sorted by real then imaginary part."""
    eig = np.linalg.eigvals(a_mat)
    return [[float(z.real), float(z.imag)] for z in sorted(eig, key=lambda z: (z.real, z.imag))]


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in sorted(values, key=lambda z: (z.real, z.imag))]


def tf_entry(a_mat, b_col, out_index: int) -> dict[str, Any]:
    import control

    n = a_mat.shape[0]
    c_row = np.zeros((1, n))
    c_row[0, out_index] = 1.0
    with warnings.catch_warnings():
        # A numerator whose leading coefficients cancel to rounding level: trimmed below.
        warnings.simplefilter("ignore", BadCoefficients)
        tf = control.ss2tf(control.ss(a_mat, b_col.reshape(n, 1), c_row, 0.0))
    num = np.atleast_1d(np.squeeze(tf.num[0][0]))
    den = np.atleast_1d(np.squeeze(tf.den[0][0]))
    keep = np.flatnonzero(np.abs(num) > 1e-10 * np.max(np.abs(num)))
    num = num[keep[0] :] if keep.size else np.zeros(1)
    tf = control.tf(num, den)
    return {
        "num": [float(c) for c in num],
        "den": [float(c) for c in den],
        "dc_gain": float(np.real(control.dcgain(tf))),
        "zeros": _pairs(tf.zeros()),
        "poles": _pairs(tf.poles()),
    }


def transfer_functions(v: Vehicle, speed_mps: float) -> dict[str, dict[str, dict[str, Any]]]:
    """input -> output -> {"3dof": tf, "2dof": tf}; roll only in the 3-DOF model.

    Each tf is {num, den (highest power first), dc_gain, zeros, poles}.
    Outputs are lateral speed [m/s], yaw rate [rad/s] and roll [rad] per radian
    of steer.
    """
    a3, b3 = linear3(v, speed_mps)
    a2, b2 = linear2(v, speed_mps)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name in steer_inputs(v):
        col = INPUTS_2.index(name)
        per_output: dict[str, dict[str, Any]] = {}
        for out_name, idx in TF_OUTPUTS.items():
            entry = {"3dof": tf_entry(a3, b3[:, col], idx)}
            if idx < 2:
                entry["2dof"] = tf_entry(a2, b2[:, col], idx)
            per_output[out_name] = entry
        out[name] = per_output
    return out


def response_mismatch(v: Vehicle, speed_mps: float, up_to_radps: float) -> dict[str, float]:
    """Per output, max over 0 <= omega <= up_to of |G3 - G2| / max|G3|, worst steer input.

    How far the 2-DOF model's frequency response strays from the 3-DOF one
    over the band a path loop uses (the caller picks the band); 0 would mean
    the roll pair cancels exactly. Evaluated by solving (j omega I - A) x = b,
    independent of the transfer-function polynomials.
    """
    a3, b3 = linear3(v, speed_mps)
    a2, b2 = linear2(v, speed_mps)
    omegas = np.concatenate([[0.0], np.geomspace(1e-3 * up_to_radps, up_to_radps, 200)])
    worst = {"lateral_speed_mps": 0.0, "yaw_rate_radps": 0.0}
    for name in steer_inputs(v):
        col = INPUTS_2.index(name)
        for out_name in worst:
            idx = TF_OUTPUTS[out_name]
            g3 = _freq_response(a3, b3[:, col], idx, omegas)
            g2 = _freq_response(a2, b2[:, col], idx, omegas)
            rel = float(np.max(np.abs(g3 - g2)) / np.max(np.abs(g3)))
            worst[out_name] = max(worst[out_name], rel)
    return worst


def _freq_response(a_mat, b_col, out_index, omegas) -> np.ndarray:
    n = a_mat.shape[0]
    eye = np.eye(n)
    return np.array([np.linalg.solve(1j * w * eye - a_mat, b_col)[out_index] for w in omegas])


# --- recommendation -------------------------------------------------------------------------


@dataclass(frozen=True)
class Recommendation:
    """Which model to use, and the numbers the choice rests on."""

    model: str  # "kinematic" | "2dof" | "3dof"
    roll_number: float
    roll_number_limit: float
    response_mismatch_2dof_vs_3dof: dict[str, float]
    velocity_constant_per_s: float
    slowest_mode_per_s: float  # smallest |Re| among the chosen dynamic model's eigenvalues
    path_loop_bandwidth_radps: float
    path_loop_bandwidth_source: str
    velocity_constant_ratio: float  # |lambda_v| / path bandwidth
    slowest_mode_ratio: float  # slowest |Re lambda| / path bandwidth
    separation_required: float
    reasons: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "roll_number": self.roll_number,
            "roll_number_limit": self.roll_number_limit,
            "response_mismatch_2dof_vs_3dof": dict(self.response_mismatch_2dof_vs_3dof),
            "velocity_constant_per_s": self.velocity_constant_per_s,
            "slowest_mode_per_s": self.slowest_mode_per_s,
            "path_loop_bandwidth_radps": self.path_loop_bandwidth_radps,
            "path_loop_bandwidth_source": self.path_loop_bandwidth_source,
            "velocity_constant_ratio": self.velocity_constant_ratio,
            "slowest_mode_ratio": self.slowest_mode_ratio,
            "separation_required": self.separation_required,
            "reasons": list(self.reasons),
        }


def recommend(
    v: Vehicle, speed_mps: float, path_bandwidth_radps: float | None = None
) -> Recommendation:
    """Kinematic, 2-DOF or 3-DOF, in the thesis's order.

    1. Roll number (5.17) <= ``ROLL_NUMBER_LIMIT``: roll cancels, the dynamic
       model is the 2-DOF one; otherwise the 3-DOF one.
    2. The dynamic model's slowest mode and the velocity constant (5.24) both
       at least ``TIME_SCALE_SEPARATION`` times the path loop bandwidth (and
       the vehicle stable): the path loop cannot excite the lateral/yaw
       dynamics, and the kinematic model is enough.
    """
    source = "given"
    if path_bandwidth_radps is None:
        path_bandwidth_radps = path_loop_bandwidth_radps(v, speed_mps)
        source = "V/L (kinematic slow-subsystem LQR, q1/R = 1/L^2, q2 = 0)"
    n_roll = v.roll_number
    dynamic = "2dof" if n_roll <= ROLL_NUMBER_LIMIT else "3dof"
    a_mat = linear2(v, speed_mps)[0] if dynamic == "2dof" else linear3(v, speed_mps)[0]
    real_parts = np.linalg.eigvals(a_mat).real
    stable = bool(np.all(real_parts < 0.0))
    slowest = float(np.min(np.abs(real_parts)))
    lam_v = velocity_constant_per_s(v, speed_mps)
    v_ratio = abs(lam_v) / path_bandwidth_radps
    s_ratio = slowest / path_bandwidth_radps
    mismatch = response_mismatch(v, speed_mps, 10.0 * path_bandwidth_radps)
    reasons = [
        f"roll number {n_roll:.3f} {'<=' if dynamic == '2dof' else '>'} {ROLL_NUMBER_LIMIT:g}: "
        + (
            "the roll pole pair is cancelled by a zero pair (5.18), roll can be dropped"
            if dynamic == "2dof"
            else "roll couples into lateral and yaw motion, keep the 3-DOF model"
        )
        + f" (up to 10x the path bandwidth the 2-DOF response differs from the 3-DOF one by "
        f"{100 * mismatch['lateral_speed_mps']:.1f} % in lateral speed, "
        f"{100 * mismatch['yaw_rate_radps']:.1f} % in yaw rate)"
    ]
    if not stable:
        model = dynamic
        reasons.append(
            f"the {dynamic} model is unstable at {speed_mps:g} m/s (above the critical speed): "
            "a kinematic model would hide it"
        )
    elif min(v_ratio, s_ratio) >= TIME_SCALE_SEPARATION:
        model = "kinematic"
        reasons.append(
            f"velocity constant {abs(lam_v):.3g} 1/s and slowest mode {slowest:.3g} 1/s are "
            f"{v_ratio:.1f}x and {s_ratio:.1f}x the path loop bandwidth "
            f"{path_bandwidth_radps:.3g} rad/s (>= {TIME_SCALE_SEPARATION:g}x): "
            "lateral/yaw transients die out before the path loop notices, kinematic model enough"
        )
    else:
        model = dynamic
        reasons.append(
            f"velocity constant {abs(lam_v):.3g} 1/s and slowest mode {slowest:.3g} 1/s are only "
            f"{v_ratio:.1f}x and {s_ratio:.1f}x the path loop bandwidth "
            f"{path_bandwidth_radps:.3g} rad/s (< {TIME_SCALE_SEPARATION:g}x): "
            f"the path loop sees the lateral/yaw dynamics, use the {dynamic} model"
        )
    return Recommendation(
        model=model,
        roll_number=n_roll,
        roll_number_limit=ROLL_NUMBER_LIMIT,
        response_mismatch_2dof_vs_3dof=mismatch,
        velocity_constant_per_s=lam_v,
        slowest_mode_per_s=slowest,
        path_loop_bandwidth_radps=path_bandwidth_radps,
        path_loop_bandwidth_source=source,
        velocity_constant_ratio=v_ratio,
        slowest_mode_ratio=s_ratio,
        separation_required=TIME_SCALE_SEPARATION,
        reasons=tuple(reasons),
    )


# --- the whole report -----------------------------------------------------------------------


@dataclass(frozen=True)
class Characterisation:
    vehicle: Vehicle
    speed_mps: float
    velocity_constant_per_s: float
    yaw_eigenvalue_per_s: float
    yaw_number: float
    eigenvalues_2dof: list[list[float]]
    eigenvalues_3dof: list[list[float]]
    transfer_functions: dict[str, dict[str, dict[str, Any]]]
    recommendation: Recommendation

    def to_dict(self) -> dict[str, Any]:
        """The public JSON form (keys are an interface: see issue 6)."""
        v = self.vehicle
        out: dict[str, Any] = {
            "vehicle": v.name,
            "assumed_parameters": v.assumed,
            "speed_mps": self.speed_mps,
            "roll_number": v.roll_number,
            "stability_factor_s2_per_m2": v.stability_factor_s2_per_m2,
            "steer_class": v.steer_class,
        }
        if v.characteristic_speed_mps is not None:
            out["characteristic_speed_mps"] = v.characteristic_speed_mps
        if v.critical_speed_mps is not None:
            out["critical_speed_mps"] = v.critical_speed_mps
        out.update(
            {
                "velocity_constant_per_s": self.velocity_constant_per_s,
                "yaw_eigenvalue_per_s": self.yaw_eigenvalue_per_s,
                "yaw_number": self.yaw_number,
                "eigenvalues_2dof": self.eigenvalues_2dof,
                "eigenvalues_3dof": self.eigenvalues_3dof,
                "transfer_functions": self.transfer_functions,
                "recommended_model": self.recommendation.to_dict(),
            }
        )
        return out


def characterize(
    v: Vehicle, speed_mps: float, path_bandwidth_radps: float | None = None
) -> Characterisation:
    """Every chapter 5 number for vehicle ``v`` at forward speed ``speed_mps``."""
    check_layout(v)
    speed_mps = check_speed(speed_mps)
    if path_bandwidth_radps is not None:
        path_bandwidth_radps = check_positive(path_bandwidth_radps, "path_bandwidth", "rad/s")
    return Characterisation(
        vehicle=v,
        speed_mps=speed_mps,
        velocity_constant_per_s=velocity_constant_per_s(v, speed_mps),
        yaw_eigenvalue_per_s=yaw_eigenvalue_per_s(v, speed_mps),
        yaw_number=yaw_number(v),
        eigenvalues_2dof=sorted_eigenvalues(linear2(v, speed_mps)[0]),
        eigenvalues_3dof=sorted_eigenvalues(linear3(v, speed_mps)[0]),
        transfer_functions=transfer_functions(v, speed_mps),
        recommendation=recommend(v, speed_mps, path_bandwidth_radps),
    )


def check_positive(value: float, parameter: str, unit: str) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ParameterError(parameter, f"must be > 0 {unit}, got {value!r}")
    return float(value)


# --- text report ----------------------------------------------------------------------------


def _fmt_eig(pairs: list[list[float]]) -> str:
    parts = []
    for re_, im in pairs:
        if abs(im) < 1e-9 * max(1.0, abs(re_)):
            parts.append(f"{re_:.2f}")
        elif im > 0:
            parts.append(f"{re_:.2f}±{im:.2f}j")
    return ", ".join(parts)


def format_report(c: Characterisation) -> str:
    """Human-readable summary: the recommendation first, then the numbers behind it."""
    v, r = c.vehicle, c.recommendation
    lines = [
        f"{v.name} at {c.speed_mps:g} m/s"
        + ("  (ASSUMED parameter set: the thesis's tables are lost)" if v.assumed else ""),
        "",
        f"Recommended model: {r.model}",
    ]
    lines += [f"  - {reason}" for reason in r.reasons]
    if v.characteristic_speed_mps is not None:
        speed_line = f"characteristic speed {v.characteristic_speed_mps:.2f} m/s"
    elif v.critical_speed_mps is not None:
        speed_line = f"critical speed {v.critical_speed_mps:.2f} m/s"
    else:
        speed_line = "no characteristic or critical speed"
    lines += [
        "",
        "Chapter 5 numbers",
        f"  roll number N_roll (5.17)        {v.roll_number:.4f}",
        f"  stability factor A_s             {v.stability_factor_s2_per_m2:.4g} s^2/m^2"
        f"  ({v.steer_class}, {speed_line})",
        f"  velocity constant lambda_v       {c.velocity_constant_per_s:.3f} 1/s",
        f"  yaw eigenvalue lambda_y          {c.yaw_eigenvalue_per_s:.3f} 1/s",
        f"  yaw number N_yaw (5.35)          {c.yaw_number:.4f}",
        f"  path loop bandwidth              {r.path_loop_bandwidth_radps:.3f} rad/s"
        f"  ({r.path_loop_bandwidth_source})",
        f"  eigenvalues 2-DOF [1/s]          {_fmt_eig(c.eigenvalues_2dof)}",
        f"  eigenvalues 3-DOF [1/s]          {_fmt_eig(c.eigenvalues_3dof)}",
        "",
        "Steady-state (DC) gains per radian of steer, 3-DOF (2-DOF)",
    ]
    units = {"lateral_speed_mps": "m/s", "yaw_rate_radps": "rad/s", "roll_rad": "rad"}
    for inp, outs in c.transfer_functions.items():
        for out_name, entry in outs.items():
            g3 = entry["3dof"]["dc_gain"]
            g2 = entry.get("2dof", {}).get("dc_gain")
            tail = f"  ({g2:+.4g})" if g2 is not None else ""
            label = f"{inp.removesuffix('_rad')} -> {out_name}"
            lines.append(f"  {label:<38} {g3:+.4g} {units[out_name]}/rad{tail}")
    lines += [
        "",
        "Full transfer functions, poles and zeros: --json; loci against speed: concic loci",
    ]
    return "\n".join(lines)
