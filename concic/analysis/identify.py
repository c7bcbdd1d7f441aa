"""Identify vehicle parameters from a measured log by output-error least squares.

The model is replayed with the log's measured steering and (mean) speed; the named
``Vehicle`` fields are fitted by ``scipy.optimize.least_squares`` to the measured
yaw rate, lateral acceleration and (3-DOF, when logged) roll.

Models: ``linear3`` (4.41)-(4.43) and ``linear2`` (4.44)-(4.45) at constant forward
speed V, built by ``concic.analysis.sensitivity.sixth_order_matrices`` (the linear
2-DOF model is its lateral/yaw block with M_s h = 0, which decouples roll exactly,
(5.19)-(5.22)). When ``steer_lag_s`` is fitted the logged steering is read as the
*command* and the first-order lag (6.24)-(6.30) is part of the model; otherwise the
logged angles are the wheels' own and enter directly. ``nonlinear3``: the bicycle 3-DOF
(4.26)-(4.33) with the logged speed, through ``concic.analysis.identify_nonlinear``.

Jacobian: the forward sensitivity equations (6.9)-(6.13),
``lambda_j' = A lambda_j + (dA/dp_j) x + (dB/dp_j) u``, integrated with the model,
with dA/dp_j, dB/dp_j by complex step on the matrix builder
(``sensitivity.matrix_derivatives``'s method). Model and sensitivities are one
linear system, discretised exactly for inputs linear between samples
(first-order hold), so the Jacobian is the exact derivative of the residual the
optimiser sees. Finite differences appear only in the tests, as a cross-check.

Assumptions, stated because a log can break them: the log starts in straight,
steady driving (the lateral states start at zero, as after ``concic excite``'s
lead-in); the speed is nearly constant (a spread above ``SPEED_SPREAD`` of the mean is
reported in the warnings); measurement noise is white and independent between outputs.

Statistics: each output's residual is weighted by the inverse of its own RMS residual
(a first fit weights by the output's spread, a second by its residual), which is the
Gaussian maximum-likelihood weighting with unknown per-output noise. Standard errors are
``sqrt(diag(s^2 (J^T J)^-1))`` with ``s^2`` the weighted residual variance; the
correlation matrix follows from the same covariance. A parameter the data cannot
determine (J rank-deficient, |correlation| > ``CORRELATION_LIMIT``, or a relative
standard error above ``RELATIVE_ERROR_LIMIT``) is named in a warning, and its
standard error is then not a confident number (``None`` when J is singular).

Fit per output: ``NRMSE = ||y - y_hat|| / ||y - mean(y)||`` and
``fit % = 100 (1 - NRMSE)`` (100 % is a perfect fit, 0 % no better than the mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

from concic.analysis.identify_nonlinear import simulate_nonlinear3
from concic.analysis.sensitivity import PARAMETERS, sixth_order_matrices
from concic.core.errors import ParameterError
from concic.io.logs import VehicleLog
from concic.vehicles import Vehicle

MODELS = ("linear3", "linear2", "nonlinear3")
# Vehicle field -> index in sensitivity's alpha vector ("steer_lag_s" is tau, separate).
_ALPHA_INDEX = {f: i for i, f in enumerate(PARAMETERS.values()) if f is not None}
FITTABLE = (*_ALPHA_INDEX, "steer_lag_s")
ROLL_FIELDS = ("roll_stiffness_nm_per_rad", "roll_damping_nms_per_rad", "roll_inertia_kgm2")
ROLL_FIELDS += ("sprung_mass_kg", "roll_arm_m")
CORRELATION_LIMIT = 0.95
RELATIVE_ERROR_LIMIT = 0.25
RANK_TOLERANCE = 1e-8  # singular values below this fraction of the largest: rank-deficient
SPEED_SPREAD = 0.05
RK4_STEP_LIMIT = 0.5  # dt x rate: RK4's error on exp(-rate t) per step is then < 3e-4
_I_ROLL = 3  # roll angle in the 3-DOF state [V_w, Omega, p, phi]


@dataclass(frozen=True)
class ModelSpec:
    """Which states and inputs of the sixth-order layout a model keeps."""

    kind: str
    lag: bool

    @property
    def states(self) -> list[int]:
        base = [0, 1, 2, 3] if self.kind == "linear3" else [0, 1]
        return base + ([4, 5] if self.lag else [])

    @property
    def has_roll(self) -> bool:
        return self.kind in ("linear3", "nonlinear3")


def model_matrices(
    v: Vehicle, spec: ModelSpec, speed_mps: float, values: dict[str, Any] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the model with ``values`` (field -> number, may be complex) over ``v``'s.

    Complex-step safe: every number goes through ``sixth_order_matrices``' arithmetic.
    """
    values = values or {}
    alpha: list[Any] = [
        speed_mps if f is None else values.get(f, getattr(v, f)) for f in PARAMETERS.values()
    ]
    if spec.kind == "linear2":
        alpha[list(PARAMETERS.values()).index("roll_arm_m")] = 0.0  # M_s h = 0: no roll coupling
    tau = values.get("steer_lag_s", v.steer_lag_s) if spec.lag else 1.0
    alpha_arr = np.array(
        alpha,
        dtype=complex if any(np.iscomplexobj(a) for a in alpha) or np.iscomplexobj(tau) else float,
    )
    a6, b6 = sixth_order_matrices(alpha_arr, tau)
    keep = spec.states
    if spec.lag:
        return a6[np.ix_(keep, keep)], b6[keep]
    return a6[np.ix_(keep, keep)], a6[np.ix_(keep, [4, 5])]


def output_rows(
    a_mat: np.ndarray, b_mat: np.ndarray, spec: ModelSpec, speed_mps: float, outputs: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """(C, D) of the fitted outputs; a_y = V_w' + V Omega from the first state row."""
    n, m = a_mat.shape[0], b_mat.shape[1]
    dtype = np.result_type(a_mat, b_mat)
    c = np.zeros((len(outputs), n), dtype=dtype)
    d = np.zeros((len(outputs), m), dtype=dtype)
    for i, name in enumerate(outputs):
        if name == "yaw_rate_radps":
            c[i, 1] = 1.0
        elif name == "lateral_accel_mps2":
            c[i] = a_mat[0]
            c[i, 1] += speed_mps
            d[i] = b_mat[0]
        elif name == "roll_rad":
            c[i, _I_ROLL] = 1.0
    return c, d


def simulate(
    v: Vehicle,
    spec: ModelSpec,
    speed_mps: float,
    time_s: np.ndarray,
    steer: np.ndarray,
    outputs: list[str],
    fit: tuple[str, ...] = (),
    values: dict[str, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Outputs (n_t, n_out) and their sensitivities d y / d p_j (n_par, n_t, n_out).

    Model and forward sensitivity equations (6.9)-(6.13) as one linear system
    ``z = [x, lambda_1, ...]``, discretised exactly for steering linear between samples.
    """
    values = dict(values or {})
    a_mat, b_mat = model_matrices(v, spec, speed_mps, values)
    c_mat, d_mat = output_rows(a_mat, b_mat, spec, speed_mps, outputs)
    n, m, n_par = a_mat.shape[0], b_mat.shape[1], len(fit)
    d_a, d_b, d_c, d_d = [], [], [], []
    for name in fit:
        h = 1e-30 * max(abs(values.get(name, getattr(v, name))), 1e-3)
        shifted = {**values, name: values.get(name, getattr(v, name)) + 1j * h}
        a_c, b_c = model_matrices(v, spec, speed_mps, shifted)
        c_c, dd_c = output_rows(a_c, b_c, spec, speed_mps, outputs)
        d_a.append(a_c.imag / h)
        d_b.append(b_c.imag / h)
        d_c.append(c_c.imag / h)
        d_d.append(dd_c.imag / h)
    size = n * (1 + n_par)
    big = np.zeros((size + 2 * m, size + 2 * m))
    big[:n, :n] = a_mat
    big[:n, size : size + m] = b_mat
    for j in range(n_par):
        rows = slice(n * (j + 1), n * (j + 2))
        big[rows, rows] = a_mat
        big[rows, :n] = d_a[j]
        big[rows, size : size + m] = d_b[j]
    big[size : size + m, size + m :] = np.eye(m)  # u' = du, du' = 0 over a sample
    dt = float(time_s[1] - time_s[0])
    phi = expm(big * dt)
    ad, g0, g1 = phi[:size, :size], phi[:size, size : size + m], phi[:size, size + m :]
    u = np.asarray(steer, dtype=float)
    du = np.diff(u, axis=0) / dt
    forcing = u[:-1] @ g0.T + du @ g1.T
    z = np.zeros((len(time_s), size))
    for k in range(len(time_s) - 1):
        z[k + 1] = ad @ z[k] + forcing[k]
    x = z[:, :n]
    y = x @ c_mat.T + u @ d_mat.T
    dy = np.empty((n_par, len(time_s), len(outputs)))
    for j in range(n_par):
        lam = z[:, n * (j + 1) : n * (j + 2)]
        dy[j] = lam @ c_mat.T + x @ d_c[j].T + u @ d_d[j].T
    return y, dy


@dataclass(frozen=True)
class Identification:
    vehicle: Vehicle  # the starting vehicle
    fitted: Vehicle
    model: str
    lag: bool
    log: VehicleLog
    fit: tuple[str, ...]
    initial: np.ndarray
    estimate: np.ndarray
    std_error: np.ndarray  # NaN where the data cannot determine the parameter
    correlation: np.ndarray
    outputs: tuple[str, ...]
    measured: np.ndarray  # (n_t, n_out)
    predicted: np.ndarray
    initial_prediction: np.ndarray
    nrmse: dict[str, float]
    speed_mps: float
    warnings: tuple[str, ...]
    singular_values: np.ndarray
    nfev: int
    vehicle_file: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fit_percent(self) -> dict[str, float]:
        return {k: 100.0 * (1.0 - v) for k, v in self.nrmse.items()}

    def to_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "model": self.model,
            "steer_lag_in_model": self.lag,
            "log": self.log.source,
            "samples": len(self.log.time_s),
            "sample_dt_s": self.log.dt_s,
            "speed_mps": self.speed_mps,
            "vehicle": self.vehicle.name,
            "parameters": {
                name: {
                    "estimate": float(self.estimate[j]),
                    "std_error": num(self.std_error[j]),
                    "initial": float(self.initial[j]),
                }
                for j, name in enumerate(self.fit)
            },
            "fit_percent": self.fit_percent,
            "nrmse": self.nrmse,
            "correlation": [[num(c) for c in row] for row in self.correlation],
            "warnings": list(self.warnings),
            "vehicle_file": None if self.vehicle_file is None else str(self.vehicle_file),
            "function_evaluations": self.nfev,
        }


def check_fit(v: Vehicle, fit: tuple[str, ...], model: str, log: VehicleLog) -> None:
    if model not in MODELS:
        raise ParameterError("model", f"must be one of {', '.join(MODELS)}, got {model!r}")
    if not fit:
        raise ParameterError("fit", "name at least one vehicle field to fit")
    for name in fit:
        if name not in FITTABLE:
            raise ParameterError(
                "fit", f"{name!r} cannot be fitted; allowed: {', '.join(FITTABLE)}"
            )
        if model == "nonlinear3" and name == "steer_lag_s":
            raise ParameterError("fit", "steer_lag_s is fitted with the linear models only")
        if model == "linear2" and name in ROLL_FIELDS:
            raise ParameterError(
                "fit", f"{name} is a roll parameter: the linear2 model has no roll"
            )
    if len(set(fit)) != len(fit):
        raise ParameterError("fit", "names a field twice")
    if "steer_lag_s" in fit and not v.steer_lag_s > 0:
        raise ParameterError("fit", f"steer_lag_s needs a starting value > 0, {v.name} has 0")
    if not np.mean(log["speed_mps"]) > 0:
        raise ParameterError("data", "the log's mean speed must be > 0 (forward driving)")


def nrmse(y: np.ndarray, y_hat: np.ndarray) -> float:
    spread = float(np.linalg.norm(y - np.mean(y)))
    return float(np.linalg.norm(y - y_hat)) / spread if spread > 0 else math.inf


def identify(
    v: Vehicle,
    log: VehicleLog,
    fit: tuple[str, ...],
    model: str = "linear3",
    initial: dict[str, float] | None = None,
) -> Identification:
    """Fit the fields ``fit`` of ``v`` to ``log`` (start: ``v``'s values, or ``initial``)."""
    from scipy.optimize import least_squares

    fit = tuple(fit)
    check_fit(v, fit, model, log)
    spec = ModelSpec(model, lag="steer_lag_s" in fit)
    outputs = ["yaw_rate_radps", "lateral_accel_mps2"]
    if spec.has_roll and log.has("roll_rad"):
        outputs.append("roll_rad")
    speed = float(np.mean(log["speed_mps"]))
    warnings: list[str] = []
    spread = float(np.std(log["speed_mps"])) / speed
    if spread > SPEED_SPREAD:
        warnings.append(
            f"speed varies by {100 * spread:.3g} % (std over mean): the linear models assume "
            "a constant speed"
        )
    if model == "nonlinear3":
        # RK4 substeps: accurate while the step times the fastest lateral/yaw rate (the
        # velocity constant (5.24) plus the yaw eigenvalue (5.25), from the start) is small
        c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
        rate = (c_f + c_r) / (v.mass_kg * speed)
        rate += (v.cg_to_front_m**2 * c_f + v.cg_to_rear_m**2 * c_r) / (v.yaw_inertia_kgm2 * speed)
        substeps = max(1, math.ceil(log.dt_s * rate / RK4_STEP_LIMIT))
    else:
        substeps = 1
    steer = np.column_stack([log["steer_front_rad"], log["steer_rear_rad"]])
    measured = np.column_stack([log[o] for o in outputs])
    start = {f: float(getattr(v, f)) for f in fit}
    start.update(initial or {})
    p0 = np.array([start[f] for f in fit])
    if not np.all(p0 > 0):
        raise ParameterError("initial", "starting values must be > 0")

    def replay(values: dict[str, float], fit: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        if model == "nonlinear3":
            return simulate_nonlinear3(
                v, log.time_s, steer, log["speed_mps"], outputs, fit, values, substeps
            )
        return simulate(v, spec, speed, log.time_s, steer, outputs, fit, values)

    def run(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return replay(dict(zip(fit, theta * p0, strict=True)), fit)

    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def cached(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = run(theta)
        return cache[key]

    spread_y = np.std(measured, axis=0)
    weights = 1.0 / np.where(spread_y > 0, spread_y, 1.0)

    def residual(theta: np.ndarray) -> np.ndarray:
        y, _ = cached(theta)
        return ((y - measured) * weights).ravel()

    def jacobian(theta: np.ndarray) -> np.ndarray:
        _, dy = cached(theta)
        # d r / d theta_j = w * dy/dp_j * p0_j: (n_t * n_out, n_par)
        return (dy * weights * p0[:, None, None]).reshape(len(fit), -1).T

    theta = np.ones(len(fit))
    nfev = 0
    bounds = (np.full(len(fit), 1e-3), np.full(len(fit), np.inf))
    for _ in range(2):  # weights by spread, then by each output's own residual (ML)
        sol = least_squares(
            residual,
            theta,
            jac=jacobian,
            bounds=bounds,
            x_scale="jac",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=200,
        )
        theta, nfev = sol.x, nfev + sol.nfev
        y, _ = cached(theta)
        rms = np.sqrt(np.mean((y - measured) ** 2, axis=0))
        if not np.all(rms > 0):
            break
        weights = 1.0 / rms
    y, _ = cached(theta)
    r = residual(theta)
    jac = jacobian(theta)
    dof = max(r.size - len(fit), 1)
    s2 = float(r @ r) / dof
    sv = np.linalg.svd(jac, compute_uv=False)
    rank_ok = sv.size and sv[-1] > RANK_TOLERANCE * max(sv[0], 1e-300)
    estimate = theta * p0
    if rank_ok:
        cov_theta = s2 * np.linalg.inv(jac.T @ jac)
        std = np.sqrt(np.diag(cov_theta)) * p0
        corr = cov_theta / np.sqrt(np.outer(np.diag(cov_theta), np.diag(cov_theta)))
    else:
        std = np.full(len(fit), np.nan)
        corr = np.full((len(fit), len(fit)), np.nan)
        # which directions the data do not see: the parameters in the null space
        _, _, vt = np.linalg.svd(jac, full_matrices=False)
        null = [fit[j] for j in range(len(fit)) if np.any(np.abs(vt[-1:, j]) > 0.1)] or list(fit)
        names = ", ".join(null) if np.any(sv > 0) else ", ".join(fit)
        warnings.append(
            f"not identifiable from this log: {names} (the Jacobian is rank-deficient; "
            "does the log excite the lateral motion?)"
        )
    if rank_ok:
        for i in range(len(fit)):
            for j in range(i + 1, len(fit)):
                if abs(corr[i, j]) > CORRELATION_LIMIT:
                    warnings.append(
                        f"{fit[i]} and {fit[j]} are correlated ({corr[i, j]:+.3f}): the log "
                        "cannot tell them apart"
                    )
        for j, name in enumerate(fit):
            rel = std[j] / abs(estimate[j])
            if rel > RELATIVE_ERROR_LIMIT:
                warnings.append(
                    f"{name} is poorly identified: standard error {100 * rel:.3g} % of the estimate"
                )
    p_init = replay(dict(zip(fit, p0, strict=True)), ())[0]
    fitted = v.replace(**dict(zip(fit, (float(e) for e in estimate), strict=True)))
    return Identification(
        vehicle=v,
        fitted=fitted,
        model=model,
        lag=spec.lag,
        log=log,
        fit=fit,
        initial=p0,
        estimate=estimate,
        std_error=std,
        correlation=corr,
        outputs=tuple(outputs),
        measured=measured,
        predicted=y,
        initial_prediction=p_init,
        nrmse={o: nrmse(measured[:, i], y[:, i]) for i, o in enumerate(outputs)},
        speed_mps=speed,
        warnings=tuple(warnings),
        singular_values=sv,
        nfev=nfev,
    )


# --- output ----------------------------------------------------------------------------


def vehicle_file_data(
    ident: Identification, base: str | Path | None, log_name: str
) -> dict[str, Any]:
    """The fitted vehicle as vehicle-file data: the starting vehicle's own description (a
    preset as ``base = <preset>``, a vehicle file's fields as written) with the fitted
    fields replaced."""
    import tomllib

    v = ident.fitted
    if base is None:
        data: dict[str, Any] = {k: val for k, val in v.to_dict().items() if k != "assumed"}
    elif isinstance(base, Path):
        with base.open("rb") as fh:
            data = tomllib.load(fh)
    else:
        data = {"base": base}
    for name in ident.fit:
        data[name] = float(getattr(v, name))
    data["name"] = f"{ident.vehicle.name}_fitted"
    data["note"] = f"identified from {log_name} by concic identify ({ident.model})"
    return data


def write_vehicle_file(ident: Identification, path: str | Path, base: str | Path | None) -> Path:
    import tomli_w

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = vehicle_file_data(ident, base, Path(ident.log.source).name)
    lines = "# fitted by concic identify; standard errors:\n"
    for j, name in enumerate(ident.fit):
        lines += f"#   {name} = {ident.estimate[j]:.6g} +/- {ident.std_error[j]:.3g}\n"
    path.write_text(lines + tomli_w.dumps(data))
    return path


def write_figures(ident: Identification, out_dir: str | Path) -> list[Path]:
    """Measured vs predicted (initial and fitted) per output: ``fit_<output>.png``."""
    from concic.io.figures import save_figure, time_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    t = ident.log.time_s
    for i, name in enumerate(ident.outputs):
        fit_pct = ident.fit_percent[name]
        fig, ax = time_figure(f"{name}: {ident.model} fit {fit_pct:.1f} %", name)
        ax.plot(t, ident.measured[:, i], "k-", lw=1.0, label="measured")
        ax.plot(t, ident.initial_prediction[:, i], "C0:", lw=1.0, label="initial")
        ax.plot(t, ident.predicted[:, i], "C3--", lw=1.0, label="fitted")
        ax.legend(loc="best")
        paths.append(save_figure(fig, out_dir / f"fit_{name}.png"))
    return paths


def format_report(ident: Identification) -> str:
    lines = [
        f"{ident.vehicle.name}: {ident.model} fitted to {ident.log.source} "
        f"({len(ident.log.time_s)} samples, {ident.speed_mps:.4g} m/s)",
        f"  {'parameter':<38}{'initial':>12}{'estimate':>12}{'std error':>12}",
    ]
    for j, name in enumerate(ident.fit):
        se = ident.std_error[j]
        se_text = f"{se:12.4g}" if math.isfinite(se) else f"{'-':>12}"
        lines.append(f"  {name:<38}{ident.initial[j]:12.5g}{ident.estimate[j]:12.5g}{se_text}")
    lines.append("  fit: " + ", ".join(f"{k} {v:.2f} %" for k, v in ident.fit_percent.items()))
    if len(ident.fit) > 1 and np.all(np.isfinite(ident.correlation)):
        lines.append("  correlation:")
        for j, name in enumerate(ident.fit):
            row = " ".join(f"{c:+.3f}" for c in ident.correlation[j])
            lines.append(f"    {name:<38}{row}")
    for w in ident.warnings:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)
