"""Trajectory sensitivity of the sixth-order model to the vehicle's parameters (chapter 6).

The model is x' = A(alpha) x + B(alpha) u with x = [V_w, Omega, p, phi,
delta_f, delta_r] (6.24)-(6.30). For each parameter alpha_j the trajectory
sensitivity lambda_j = dx/d alpha_j obeys the forward sensitivity equation
(6.9)-(6.13)

    lambda_j' = A lambda_j + (dA/d alpha_j) x + (dB/d alpha_j) u,   lambda_j(0) = 0,

integrated together with the nominal trajectory by scipy's ``solve_ivp``.
The first-order change for a perturbation Delta alpha_j is
Delta x = lambda_j Delta alpha_j (6.4), (6.34); the thesis's study uses
+20 %, 10-degree steering steps and a 2 s horizon.

dA/d alpha_j: the coefficients of (6.28) mix parameters (I = I_x M - M_s^2 h^2
(6.29); a and b enter through L, a C_f, a^2 C_f, ...), so each derivative
needs the chain rule (6.15). :func:`sixth_order_matrices` builds A and B from
the parameter vector with plain arithmetic, and :func:`matrix_derivatives`
differentiates it by the complex step, dA/d alpha_j = Im A(alpha + i h e_j)/h.
The complex step carries the chain rule through every intermediate
coefficient exactly (it is forward-mode differentiation of the builder):
there is no subtraction, so h can be 1e-30 alpha_j and the derivative is
exact to rounding, where a central difference trades truncation against
cancellation and an analytic Appendix D (lost) would be a second, hand-derived
copy of (6.28) to keep in step. The tests check it against central
differences of the foundation's independent ``linear6``.

Global measures (6.16): for parameter vector alpha_k (alpha_1 = [M, M_s, I_x,
I_z], alpha_2 = [C_f, C_r, K_phi, D_phi], alpha_3 = [a, b, h, V]) the net
change Delta x^(k) = sum_{j in k} lambda_j Delta alpha_j, and per state i
the L2 measure I_k,i(t) = integral_0^t (Delta x^(k)_i)^2 dt, i.e. (6.16) with
Z = e_i e_i^T.

Two exact structural facts the numbers show (and the tests check). Every term of
(6.17)-(6.19) is linear in [M, M_s, I_x, I_z, C_f, C_r, K_phi, D_phi] (the gravity
moment M_s g h with M_s), so scaling all eight by one factor changes nothing:
sum_j alpha_j lambda_j = 0 over alpha_1 and alpha_2, hence Delta x^(1) = -Delta x^(2)
for the same relative perturbation and the L2 measures of alpha_1 and alpha_2 are
equal. And M_s and h enter only as the product M_s h, so their relative effects are
identical.

Steering input: the thesis applies 10-degree steps "to the front and rear wheels".
On a double-steer vehicle this module steps them in counter phase (a turn), the
reading under which the thesis's statements hold: yaw rate rising with V and falling
with a and b (Omega ~ 2 V delta / L). In phase (a crab) CONCIC III barely yaws at all.

Beyond the thesis, :func:`run_closed_loop_study` perturbs the plant of a scenario
parameter by parameter under its nominal controller and ranks the parameters by the
change of the RMS and maximum path offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from concic.analysis.characterize import check_layout, check_speed
from concic.core.errors import InputError, ParameterError, SimulationError
from concic.core.units import GRAVITY_MPS2
from concic.dynamics.linear import STATES_6DOF, SteerMode, steer_map
from concic.vehicles import Layout, Vehicle

# Parameter symbol -> Vehicle field (None: the forward speed, not a vehicle field).
PARAMETERS: dict[str, str | None] = {
    "M": "mass_kg",
    "M_s": "sprung_mass_kg",
    "I_x": "roll_inertia_kgm2",
    "I_z": "yaw_inertia_kgm2",
    "C_f": "cornering_stiffness_front_n_per_rad",
    "C_r": "cornering_stiffness_rear_n_per_rad",
    "K_phi": "roll_stiffness_nm_per_rad",
    "D_phi": "roll_damping_nms_per_rad",
    "a": "cg_to_front_m",
    "b": "cg_to_rear_m",
    "h": "roll_arm_m",
    "V": None,
}
PARAMETER_NAMES = tuple(PARAMETERS)
VECTORS: dict[str, tuple[str, ...]] = {
    "alpha_1": ("M", "M_s", "I_x", "I_z"),  # mass and inertia (6.31)
    "alpha_2": ("C_f", "C_r", "K_phi", "D_phi"),  # stiffness and damping (6.32)
    "alpha_3": ("a", "b", "h", "V"),  # geometric and kinematic (6.33)
}
RANKED_STATES = ("lateral_speed_mps", "yaw_rate_radps", "roll_rate_radps")
_STATE_INDEX = {name: i for i, name in enumerate(STATES_6DOF)}

MAX_HORIZON_S = 60.0


def nominal_parameters(v: Vehicle, speed_mps: float) -> np.ndarray:
    """alpha in ``PARAMETER_NAMES`` order."""
    return np.array([speed_mps if f is None else getattr(v, f) for f in PARAMETERS.values()])


def sixth_order_matrices(alpha: np.ndarray, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A(alpha), B(alpha) of (6.25)-(6.30), written out; complex-step safe.

    Independent of ``concic.dynamics.linear.linear6`` (tests compare them):
    the 3-DOF equations (6.17)-(6.23) solved for the accelerations with the
    coupled lateral/roll block inverted by hand, I = I_x M - M_s^2 h^2 (6.29).
    """
    m, m_s, i_x, i_z, c_f, c_r, k_phi, d_phi, a, b, h, v = alpha
    dtype = np.result_type(alpha.dtype, float)
    big_i = i_x * m - (m_s * h) ** 2
    ms_h = m_s * h
    # Lateral force and roll moment rows, coefficients on [V_w, Omega, p, phi, delta_f, delta_r].
    force = [-(c_f + c_r) / v, (b * c_r - a * c_f) / v - m * v, 0.0, 0.0, c_f, c_r]
    roll = [0.0, -ms_h * v, -d_phi, ms_h * GRAVITY_MPS2 - k_phi, 0.0, 0.0]
    yaw = [(b * c_r - a * c_f) / v, -(a * a * c_f + b * b * c_r) / v, 0.0, 0.0, a * c_f, -b * c_r]
    a_mat = np.zeros((6, 6), dtype=dtype)
    for k in range(6):
        a_mat[0, k] = (i_x * force[k] - ms_h * roll[k]) / big_i
        a_mat[1, k] = yaw[k] / i_z
        a_mat[2, k] = (m * roll[k] - ms_h * force[k]) / big_i
    a_mat[3, 2] = 1.0
    a_mat[4, 4] = a_mat[5, 5] = -1.0 / tau_s
    b_mat = np.zeros((6, 2), dtype=dtype)
    b_mat[4, 0] = b_mat[5, 1] = 1.0 / tau_s
    return a_mat, b_mat


def matrix_derivatives(alpha: np.ndarray, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    """dA/d alpha_j and dB/d alpha_j for every j by complex step.

    Shapes (n_par, 6, 6) and (n_par, 6, 2).
    """
    d_a, d_b = [], []
    for j in range(alpha.size):
        step = 1e-30 * max(abs(float(alpha[j])), 1e-3)
        shifted = alpha.astype(complex)
        shifted[j] += 1j * step
        a_c, b_c = sixth_order_matrices(shifted, tau_s)
        d_a.append(a_c.imag / step)
        d_b.append(b_c.imag / step)
    return np.array(d_a), np.array(d_b)


def default_steer_mode(v: Vehicle) -> SteerMode:
    """Both axles in counter phase on a double-steer vehicle (a turn), else front steer."""
    return SteerMode.COUNTER if v.layout is Layout.DOUBLE_STEER else SteerMode.FRONT


@dataclass(frozen=True)
class SensitivityStudy:
    """Nominal trajectory, sensitivities and the measures built from them."""

    vehicle: Vehicle
    speed_mps: float
    perturb: float
    horizon_s: float
    step_rad: float
    steer_mode: SteerMode
    time_s: np.ndarray  # (n_t,)
    nominal: np.ndarray  # (n_t, 6)
    sensitivity: np.ndarray  # (n_par, n_t, 6) = dx/d alpha_j
    alpha: np.ndarray  # (n_par,)

    @property
    def delta_alpha(self) -> np.ndarray:
        return self.perturb * self.alpha

    @property
    def delta_x(self) -> np.ndarray:
        """First-order Delta x_j(t) = lambda_j(t) Delta alpha_j (6.34): (n_par, n_t, 6)."""
        return self.sensitivity * self.delta_alpha[:, None, None]

    def vector_delta_x(self, vector: str) -> np.ndarray:
        idx = [PARAMETER_NAMES.index(p) for p in VECTORS[vector]]
        return self.delta_x[idx].sum(axis=0)

    def resimulated_delta_x(self) -> np.ndarray:
        """Delta x_j(t) by re-solving the model with alpha_j at (1 + perturb) x nominal.

        The first-order Delta x (6.34) is what the thesis plots; this is the change it
        approximates, so a user sees where +perturb is no longer small (1/V, 1/I_z, ...).
        The response to a step is exact on the uniform time grid by the matrix
        exponential of the model augmented with the constant input: (n_par, n_t, 6).
        """
        from scipy.linalg import expm

        dt = float(self.time_s[1] - self.time_s[0])
        u = self.step_rad * steer_map(self.steer_mode)[:, 0]
        out = np.empty_like(self.sensitivity)
        for j in range(self.alpha.size):
            alpha = self.alpha.copy()
            alpha[j] *= 1.0 + self.perturb
            a_mat, b_mat = sixth_order_matrices(alpha, self.vehicle.steer_lag_s)
            aug = np.zeros((7, 7))
            aug[:6, :6], aug[:6, 6] = a_mat, b_mat @ u
            step = expm(aug * dt)
            z = np.zeros(7)
            z[6] = 1.0
            for k in range(self.time_s.size):
                out[j, k] = z[:6]
                z = step @ z
        return out - self.nominal[None]

    def l2_measure(self, vector: str) -> np.ndarray:
        """I_k,i(t) = integral_0^t (Delta x^(k)_i)^2 dt (6.16), per state: (n_t, 6)."""
        from scipy.integrate import cumulative_trapezoid

        dx = self.vector_delta_x(vector)
        return cumulative_trapezoid(dx**2, self.time_s, axis=0, initial=0.0)

    def relative_effect(self) -> np.ndarray:
        """||Delta x_j,i||_2 / ||x_i||_2 over the horizon, per parameter and state: (n_par, 6).

        The size of the change a +perturb on alpha_j makes to state i, as a
        fraction of that state's own nominal size (0 where the state is 0).
        """
        from scipy.integrate import trapezoid

        nominal = np.sqrt(trapezoid(self.nominal**2, self.time_s, axis=0))
        change = np.sqrt(trapezoid(self.delta_x**2, self.time_s, axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(nominal > 0, change / nominal, 0.0)

    def ranking(self) -> dict[str, list[str]]:
        """Parameters by decreasing relative effect on V_w, Omega and roll rate."""
        eff = self.relative_effect()
        out = {}
        for state in RANKED_STATES:
            col = eff[:, _STATE_INDEX[state]]
            out[state] = [PARAMETER_NAMES[j] for j in np.argsort(-col, kind="stable")]
        return out

    def to_dict(self) -> dict[str, Any]:
        eff = self.relative_effect()
        dx = self.delta_x
        exact = self.resimulated_delta_x()
        params = {}
        for j, name in enumerate(PARAMETER_NAMES):
            params[name] = {
                "field": PARAMETERS[name] or "speed_mps",
                "nominal": float(self.alpha[j]),
                "delta": float(self.delta_alpha[j]),
                "relative_effect": {s: float(eff[j, _STATE_INDEX[s]]) for s in RANKED_STATES},
                "delta_x_final": {s: float(dx[j, -1, _STATE_INDEX[s]]) for s in RANKED_STATES},
                "delta_x_peak": {
                    s: float(dx[j, np.argmax(np.abs(dx[j, :, i])), i])
                    for s, i in ((s, _STATE_INDEX[s]) for s in RANKED_STATES)
                },
                "delta_x_final_resimulated": {
                    s: float(exact[j, -1, _STATE_INDEX[s]]) for s in RANKED_STATES
                },
            }
        l2 = {}
        for vec in VECTORS:
            meas = self.l2_measure(vec)[-1]
            l2[vec] = {s: float(meas[_STATE_INDEX[s]]) for s in RANKED_STATES}
        return {
            "vehicle": self.vehicle.name,
            "assumed_parameters": self.vehicle.assumed,
            "speed_mps": self.speed_mps,
            "perturb": self.perturb,
            "horizon_s": self.horizon_s,
            "step_deg": math.degrees(self.step_rad),
            "steer_mode": str(self.steer_mode),
            "model": "sixth-order linear (6.24)-(6.30)",
            "nominal_final": {s: float(self.nominal[-1, _STATE_INDEX[s]]) for s in RANKED_STATES},
            "parameters": params,
            "l2_measures": {"definition": "integral_0^horizon (Delta x_i)^2 dt", **l2},
            "ranking": self.ranking(),
        }


def check_study_inputs(
    v: Vehicle, perturb: float, horizon_s: float, step_deg: float, steer_mode: SteerMode | str
) -> SteerMode:
    """Refuse out-of-range study settings with one line naming the parameter."""
    if not (math.isfinite(perturb) and 0.0 < perturb <= 1.0):
        raise ParameterError("perturb", f"must be > 0 and <= 1 (a fraction), got {perturb!r}")
    if not (math.isfinite(horizon_s) and 0.0 < horizon_s <= MAX_HORIZON_S):
        raise ParameterError(
            "horizon", f"must be > 0 and <= {MAX_HORIZON_S:g} s, got {horizon_s!r}"
        )
    max_deg = math.degrees(v.max_steer_rad)
    if not (math.isfinite(step_deg) and 0.0 < step_deg <= max_deg):
        raise ParameterError(
            "step_deg",
            f"must be > 0 and <= the steer limit {max_deg:.4g} deg of {v.name}, got {step_deg!r}",
        )
    allowed = [SteerMode.FRONT] + (
        [SteerMode.REAR, SteerMode.BOTH, SteerMode.COUNTER]
        if v.layout is Layout.DOUBLE_STEER
        else []
    )
    if steer_mode not in {str(m) for m in allowed}:
        raise ParameterError(
            "steer_mode",
            f"must be one of {', '.join(allowed)} for {v.name}, got {steer_mode!r}",
        )
    return SteerMode(steer_mode)


def run_study(
    v: Vehicle,
    speed_mps: float | None = None,
    perturb: float = 0.2,
    horizon_s: float = 2.0,
    step_deg: float = 10.0,
    steer_mode: SteerMode | str | None = None,
    n_samples: int = 801,
) -> SensitivityStudy:
    """Step response of the sixth-order model and its sensitivities (6.9)-(6.13)."""
    from scipy.integrate import solve_ivp

    check_layout(v)
    speed_mps = check_speed(v.nominal_speed_mps if speed_mps is None else speed_mps)
    mode = check_study_inputs(
        v, perturb, horizon_s, step_deg, default_steer_mode(v) if steer_mode is None else steer_mode
    )
    if not v.steer_lag_s > 0.0:
        raise ParameterError(
            "vehicle",
            f"must be > 0 s for the sixth-order model (6.24), got {v.steer_lag_s!r} for {v.name}",
            field="steer_lag_s",
        )
    step_rad = math.radians(step_deg)
    alpha = nominal_parameters(v, speed_mps)
    a_mat, b_mat = sixth_order_matrices(alpha, v.steer_lag_s)
    d_a, d_b = matrix_derivatives(alpha, v.steer_lag_s)
    u = step_rad * steer_map(mode)[:, 0]  # [delta_f_cmd, delta_r_cmd]
    n, n_par = 6, alpha.size
    # Stacked linear system z' = S z + g, z = [x, mu_1, ..., mu_n_par] with the scaled
    # sensitivities mu_j = alpha_j lambda_j = dx/d(ln alpha_j): they all have the size of the
    # states, so one absolute tolerance fits every one (raw lambda_j span ten decades).
    # A parameter at 0 (h = 0 in a user's file) keeps the raw lambda_j.
    scale = np.where(alpha != 0.0, alpha, 1.0)
    big = np.zeros((n * (n_par + 1), n * (n_par + 1)))
    forcing = np.zeros(n * (n_par + 1))
    big[:n, :n] = a_mat
    forcing[:n] = b_mat @ u
    for j in range(n_par):
        rows = slice(n * (j + 1), n * (j + 2))
        big[rows, rows] = a_mat
        big[rows, :n] = scale[j] * d_a[j]
        forcing[rows] = scale[j] * (d_b[j] @ u)
    time_s = np.linspace(0.0, horizon_s, n_samples)
    sol = solve_ivp(
        lambda _t, z: big @ z + forcing,
        (0.0, horizon_s),
        np.zeros(big.shape[0]),
        # Not stiff: the fastest mode (tyres, 60 1/s on concic3) is a decade from the slowest.
        # Radau stalled in tiny steps once the response settled (5e5 evaluations over 8 s).
        method="DOP853",
        t_eval=time_s,
        rtol=1e-10,
        atol=1e-13 * max(step_rad, 1e-12),
    )
    if not sol.success or not np.all(np.isfinite(sol.y)):
        t_fail = float(sol.t[-1]) if sol.t.size else 0.0
        raise SimulationError(t_fail, f"sensitivity integration failed: {sol.message}")
    z = sol.y.T  # (n_t, n (n_par+1))
    nominal = z[:, :n]
    sens = np.stack([z[:, n * (j + 1) : n * (j + 2)] / scale[j] for j in range(n_par)])
    return SensitivityStudy(
        vehicle=v,
        speed_mps=speed_mps,
        perturb=perturb,
        horizon_s=horizon_s,
        step_rad=step_rad,
        steer_mode=mode,
        time_s=time_s,
        nominal=nominal,
        sensitivity=sens,
        alpha=alpha,
    )


# --- text, CSV and figures ------------------------------------------------------------------

_SHORT = {"lateral_speed_mps": "V_w", "yaw_rate_radps": "Omega", "roll_rate_radps": "p"}


def format_report(study: SensitivityStudy) -> str:
    from scipy.integrate import trapezoid

    v = study.vehicle
    eff = study.relative_effect()
    norms = np.sqrt(trapezoid(study.nominal**2, study.time_s, axis=0))
    lines = [
        f"{v.name} at {study.speed_mps:g} m/s: sixth-order model (6.24)-(6.30), "
        f"{math.degrees(study.step_rad):g} deg {study.steer_mode} steer step, "
        f"{study.horizon_s:g} s, each parameter +{100 * study.perturb:g} %"
        + ("  (ASSUMED parameter set)" if v.assumed else ""),
        "",
        "Relative effect ||Delta x_i|| / ||x_i|| (L2 over the horizon), per parameter:",
        f"  {'param':<7}{'nominal':>12}" + "".join(f"{_SHORT[s]:>10}" for s in RANKED_STATES),
        f"  {'||x_i||':<19}"
        + "".join(f"{norms[_STATE_INDEX[s]]:>10.3g}" for s in RANKED_STATES)
        + "  (nominal L2 norm of the state: the scale of the percentages)",
    ]
    for j, name in enumerate(PARAMETER_NAMES):
        cells = "".join(f"{100 * eff[j, _STATE_INDEX[s]]:9.2f}%" for s in RANKED_STATES)
        lines.append(f"  {name:<7}{study.alpha[j]:>12.5g}{cells}")
    lines += ["", "Ranking (largest effect first):"]
    for state, names in study.ranking().items():
        lines.append(f"  {_SHORT[state]:<6} " + " > ".join(names[:6]) + " > ...")
    lines += ["", "L2 measures (6.16) of the vector-induced change, integral of (Delta x_i)^2 dt:"]
    for vec, members in VECTORS.items():
        meas = study.l2_measure(vec)[-1]
        cells = "  ".join(f"{_SHORT[s]} {meas[_STATE_INDEX[s]]:.3e}" for s in RANKED_STATES)
        lines.append(f"  {vec} [{', '.join(members)}]: {cells}")
    lines.append(
        "  (alpha_1 and alpha_2 agree: scaling every mass and every force coefficient "
        "together leaves the motion unchanged)"
    )
    return "\n".join(lines)


def write_csv(study: SensitivityStudy, out_dir) -> list:
    import csv
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    traj = out_dir / "sensitivity_trajectories.csv"
    with traj.open("w", newline="") as fh:
        w = csv.writer(fh)
        head = ["time_s"] + [f"x_{s}" for s in STATES_6DOF]
        head += [f"dx_{p}_{s}" for p in PARAMETER_NAMES for s in STATES_6DOF]
        w.writerow(head)
        dx = study.delta_x
        for k, t in enumerate(study.time_s):
            row = [t, *study.nominal[k]]
            for j in range(len(PARAMETER_NAMES)):
                row.extend(dx[j, k])
            w.writerow([repr(float(c)) for c in row])
    l2 = out_dir / "l2_measures.csv"
    with l2.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", *(f"{vec}_{s}" for vec in VECTORS for s in RANKED_STATES)])
        meas = {vec: study.l2_measure(vec) for vec in VECTORS}
        for k, t in enumerate(study.time_s):
            row = [t] + [meas[vec][k, _STATE_INDEX[s]] for vec in VECTORS for s in RANKED_STATES]
            w.writerow([repr(float(c)) for c in row])
    return [traj, l2]


def write_figures(study: SensitivityStudy, out_dir) -> list:
    """One figure per parameter (nominal vs perturbed V_w, Omega, p: figs 6.3-6.16 style)
    and one per parameter vector (L2 measures: figs 6.7, 6.12, 6.17 style)."""
    from pathlib import Path

    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = study.time_s
    dx = study.delta_x
    exact = study.resimulated_delta_x()
    paths = []
    pct = f"+{100 * study.perturb:g} %"
    for j, name in enumerate(PARAMETER_NAMES):
        fig = Figure(figsize=(12, 3.4), layout="constrained")
        axes = fig.subplots(1, 3)
        for ax, state in zip(axes, RANKED_STATES, strict=True):
            i = _STATE_INDEX[state]
            ax.plot(t, study.nominal[:, i], "k-", label="nominal")
            ax.plot(t, study.nominal[:, i] + dx[j, :, i], "C3--", label=f"{name} {pct}, λ Δα")
            ax.plot(t, study.nominal[:, i] + exact[j, :, i], "C0:", label="re-solved")
            ax.set_title(state)
            ax.set_xlabel("t [s]")
        axes[0].legend()
        fig.suptitle(
            f"{study.vehicle.name}: effect of {name} {pct} (first order (6.34) and re-solved)"
        )
        path = out_dir / f"param_{name}.png"
        fig.savefig(path, dpi=80)
        paths.append(path)
    for vec, members in VECTORS.items():
        meas = study.l2_measure(vec)
        fig = Figure(figsize=(12, 3.4), layout="constrained")
        axes = fig.subplots(1, 3)
        for ax, state in zip(axes, RANKED_STATES, strict=True):
            ax.plot(t, meas[:, _STATE_INDEX[state]], "C0-")
            ax.set_title(f"I_L2 of {state}")
            ax.set_xlabel("t [s]")
        fig.suptitle(f"{study.vehicle.name}: L2 sensitivity measure (6.16) of {vec} {members}")
        path = out_dir / f"l2_{vec}.png"
        fig.savefig(path, dpi=80)
        paths.append(path)
    return paths


# --- beyond the thesis: sensitivity of closed-loop tracking ---------------------------------

CLOSED_LOOP_PARAMETERS: dict[str, str] = {
    **{name: f for name, f in PARAMETERS.items() if f is not None},
    "tau": "steer_lag_s",  # the actuator lag the path loop must live with
}
"""The chapter 6 vehicle parameters plus the steering lag. The forward speed is the
scenario's own setting (``--set speed.speed_mps=...``), not a vehicle parameter."""

CLOSED_LOOP_METRICS = ("rms_offset_m", "max_abs_offset_m")


@dataclass(frozen=True)
class ClosedLoopRun:
    """One run of the scenario: the plant's ``parameter`` scaled by ``factor``."""

    parameter: str | None  # None: the nominal run
    factor: float
    status: str  # the runner's status, or "invalid" when the perturbed vehicle is refused
    reason: str
    metrics: tuple[float, ...]  # CLOSED_LOOP_METRICS order; NaN when not run
    end_time_s: float = 0.0

    @property
    def completed(self) -> bool:
        return self.status == "completed"


@dataclass(frozen=True)
class ClosedLoopStudy:
    """The scenario's tracking metrics with each plant parameter at (1 +/- perturb) x nominal.

    Only the plant is perturbed: the controller is built and reset with the
    scenario's nominal vehicle, as a controller designed on nominal data
    meets a vehicle whose real parameters differ. Every run draws the same
    noise (``default_rng(scenario.seed)``), so a change is the parameter's
    doing, not another noise sample's.
    """

    scenario: Any  # concic.run.scenario.Scenario
    perturb: float
    parameters: tuple[str, ...]
    nominal: ClosedLoopRun
    plus: tuple[ClosedLoopRun, ...]
    minus: tuple[ClosedLoopRun, ...]

    def change(self, metric: str) -> np.ndarray:
        """(n_par, 2): metric at +perturb and at -perturb minus nominal; NaN if not completed."""
        k = CLOSED_LOOP_METRICS.index(metric)
        nom = self.nominal.metrics[k]
        out = np.full((len(self.parameters), 2), np.nan)
        for j, runs in enumerate(zip(self.plus, self.minus, strict=True)):
            for s, run in enumerate(runs):
                if run.completed:
                    out[j, s] = run.metrics[k] - nom
        return out

    def relative_change(self, metric: str) -> np.ndarray:
        nom = self.nominal.metrics[CLOSED_LOOP_METRICS.index(metric)]
        return self.change(metric) / nom if nom > 0 else self.change(metric) * np.nan

    def elasticity(self, metric: str) -> np.ndarray:
        """d ln(metric) / d ln(alpha_j) by central difference over +/- perturb: (n_par,)."""
        rel = self.relative_change(metric)
        return (rel[:, 0] - rel[:, 1]) / (2.0 * self.perturb)

    def effect(self, metric: str) -> np.ndarray:
        """max(|Delta+|, |Delta-|) / nominal per parameter.

        A perturbed run that diverged or left the path counts as infinite (the loop is
        fragile to it); a side whose perturbed vehicle was refused ("invalid") is left
        out, and NaN remains where neither side could run.
        """
        rel = np.abs(self.relative_change(metric))
        out = np.full(len(self.parameters), np.nan)
        for j, runs in enumerate(zip(self.plus, self.minus, strict=True)):
            sides = [
                rel[j, s] if run.completed else math.inf
                for s, run in enumerate(runs)
                if run.status != "invalid"
            ]
            if sides:
                out[j] = max(sides)
        return out

    def ranking(self) -> dict[str, list[str]]:
        """Parameters by decreasing effect on each metric: failed runs first, untested last."""
        out = {}
        for metric in CLOSED_LOOP_METRICS:
            key = np.nan_to_num(self.effect(metric), nan=-1.0, posinf=np.inf)
            out[metric] = [self.parameters[j] for j in np.argsort(-key, kind="stable")]
        return out

    def to_dict(self) -> dict[str, Any]:
        sc = self.scenario

        def run_dict(run: ClosedLoopRun) -> dict[str, Any]:
            out = {
                "factor": run.factor,
                "status": run.status,
                "reason": run.reason,
                "end_time_s": run.end_time_s,
            }
            for k, metric in enumerate(CLOSED_LOOP_METRICS):
                out[metric] = None if math.isnan(run.metrics[k]) else run.metrics[k]
            return out

        params = {}
        for j, name in enumerate(self.parameters):
            field = CLOSED_LOOP_PARAMETERS[name]
            entry: dict[str, Any] = {
                "field": field,
                "nominal": float(getattr(sc.vehicle, field)),
                "plus": run_dict(self.plus[j]),
                "minus": run_dict(self.minus[j]),
            }
            for metric in CLOSED_LOOP_METRICS:
                rel = self.relative_change(metric)[j]
                el = self.elasticity(metric)[j]
                entry[metric] = {
                    "relative_change_plus": None if math.isnan(rel[0]) else float(rel[0]),
                    "relative_change_minus": None if math.isnan(rel[1]) else float(rel[1]),
                    "elasticity": None if math.isnan(el) else float(el),
                }
            params[name] = entry
        return {
            "scenario": sc.name,
            "source": sc.source,
            "plant": sc.plant,
            "controller": sc.controller.name,
            "vehicle": sc.vehicle.name,
            "perturb": self.perturb,
            "perturbed": "plant only; the controller keeps the nominal vehicle",
            "nominal": run_dict(self.nominal),
            "parameters": params,
            "ranking": self.ranking(),
        }


def _closed_loop_run(scenario: Any, parameter: str | None, factor: float) -> ClosedLoopRun:
    from concic.plants import make_plant
    from concic.run.runner import simulate

    vehicle = scenario.vehicle
    options = dict(scenario.plant_options)
    if parameter is None:
        plant = make_plant(scenario.plant, vehicle, scenario.simulation.physics_dt_s, **options)
    else:
        field = CLOSED_LOOP_PARAMETERS[parameter]
        # A perturbed vehicle the parameter checks or the plant builder refuse (M_s >= M, say)
        # is reported for that parameter; the study goes on with the others.
        try:
            vehicle = vehicle.replace(**{field: getattr(vehicle, field) * factor})
            plant = make_plant(scenario.plant, vehicle, scenario.simulation.physics_dt_s, **options)
        except InputError as err:
            return ClosedLoopRun(parameter, factor, "invalid", str(err), (math.nan,) * 2)
    result = simulate(scenario, plant=plant)
    metrics = tuple(float(result.summary[m]) for m in CLOSED_LOOP_METRICS)
    return ClosedLoopRun(
        parameter, factor, result.status, result.reason, metrics, result.end_time_s
    )


def run_closed_loop_study(
    scenario: Any,
    perturb: float = 0.2,
    overrides: tuple[str, ...] = (),
    parameters: tuple[str, ...] | None = None,
) -> ClosedLoopStudy:
    """Run ``scenario`` (a Scenario or a file) nominally and with each plant parameter scaled
    by 1 + perturb and 1 - perturb: 1 + 2 n_par runs of the runner's loop, nothing written."""
    from concic.run.scenario import Scenario, load_scenario

    if not (math.isfinite(perturb) and 0.0 < perturb < 1.0):
        raise ParameterError(
            "perturb", f"must be > 0 and < 1 for a closed-loop study, got {perturb!r}"
        )
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise ParameterError("set", "apply overrides when loading the scenario file")
    names = tuple(CLOSED_LOOP_PARAMETERS) if parameters is None else tuple(parameters)
    for name in names:
        if name not in CLOSED_LOOP_PARAMETERS:
            allowed = ", ".join(CLOSED_LOOP_PARAMETERS)
            raise InputError("parameters", name, f"unknown parameter; allowed: {allowed}")
    nominal = _closed_loop_run(scenario, None, 1.0)
    if not nominal.completed:
        raise SimulationError(
            nominal.end_time_s,
            f"the nominal run of {scenario.name} did not complete ({nominal.status}): "
            f"{nominal.reason}",
        )
    plus = tuple(_closed_loop_run(scenario, name, 1.0 + perturb) for name in names)
    minus = tuple(_closed_loop_run(scenario, name, 1.0 - perturb) for name in names)
    return ClosedLoopStudy(scenario, perturb, names, nominal, plus, minus)


def format_closed_loop_report(study: ClosedLoopStudy) -> str:
    sc = study.scenario
    nom = dict(zip(CLOSED_LOOP_METRICS, study.nominal.metrics, strict=True))
    pct = 100 * study.perturb
    lines = [
        f"{sc.name}: {sc.controller.name} on {sc.plant} ({sc.vehicle.name}), each plant "
        f"parameter +/-{pct:g} % under the nominal controller",
        f"nominal: RMS offset {1000 * nom['rms_offset_m']:.4g} mm, "
        f"max |offset| {1000 * nom['max_abs_offset_m']:.4g} mm",
        "",
        f"Relative change of the metric at +{pct:g} % / -{pct:g} %:",
        f"  {'param':<7}{'nominal':>12}{'RMS +':>10}{'RMS -':>10}{'max +':>10}{'max -':>10}",
    ]
    rel = {m: study.relative_change(m) for m in CLOSED_LOOP_METRICS}
    for j, name in enumerate(study.parameters):
        value = getattr(sc.vehicle, CLOSED_LOOP_PARAMETERS[name])
        cells = ""
        for metric in CLOSED_LOOP_METRICS:
            for s, run in enumerate((study.plus[j], study.minus[j])):
                cells += (
                    f"{100 * rel[metric][j, s]:9.2f}%" if run.completed else f"{run.status:>10}"
                )
        lines.append(f"  {name:<7}{value:>12.5g}{cells}")
    failed = [r for r in study.plus + study.minus if not r.completed]
    for run in failed:
        lines.append(f"  {run.parameter} x {run.factor:g}: {run.status}: {run.reason}")
    lines += ["", "Ranking (largest effect first):"]
    for metric, names in study.ranking().items():
        lines.append(f"  {metric:<17} " + " > ".join(names[:6]) + " > ...")
    return "\n".join(lines)


def write_closed_loop_csv(study: ClosedLoopStudy, out_dir) -> list:
    import csv
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "closed_loop_sensitivity.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["parameter", "factor", "status", *CLOSED_LOOP_METRICS])
        for run in (study.nominal, *study.plus, *study.minus):
            w.writerow([run.parameter or "nominal", run.factor, run.status, *run.metrics])
    return [path]


def write_closed_loop_figure(study: ClosedLoopStudy, out_dir) -> list:
    """Bars of the relative metric change per parameter, + and - perturbation."""
    from pathlib import Path

    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    x = np.arange(len(study.parameters))
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    axes = fig.subplots(1, len(CLOSED_LOOP_METRICS))
    pct = 100 * study.perturb
    for ax, metric in zip(axes, CLOSED_LOOP_METRICS, strict=True):
        rel = 100 * study.relative_change(metric)
        ax.bar(x - 0.2, rel[:, 0], 0.4, color="C3", label=f"+{pct:g} %")
        ax.bar(x + 0.2, rel[:, 1], 0.4, color="C0", label=f"-{pct:g} %")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(x, study.parameters)
        ax.set_ylabel("change [%]")
        ax.set_title(metric)
    axes[0].legend()
    fig.suptitle(
        f"{study.scenario.name}: tracking metrics vs plant parameters "
        f"({study.scenario.controller.name} on {study.scenario.plant})"
    )
    path = out_dir / "closed_loop_sensitivity.png"
    fig.savefig(path, dpi=80)
    return [path]
