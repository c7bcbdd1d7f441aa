"""The nonlinear bicycle 3-DOF (4.26)-(4.33) replayed on a log, with its forward sensitivities.

``concic.analysis.identify`` fits ``--model nonlinear3`` through this replay. The lateral
states x = [V_w, Omega, p, phi] follow ``concic.dynamics.nonlinear.bicycle3`` with the
forward speed V_u(t) prescribed from the log (the drive forces balance the static
rolling resistance, so the tyres see the rolling-resistance side components the model
has) and the logged steering angles, linear between samples. The forward sensitivity
equations (6.9)-(6.13) in their nonlinear form

    lambda_j' = (df/dx) lambda_j + df/dp_j,   lambda_j(0) = 0

are integrated with the states by classical Runge-Kutta steps, ``substeps`` per sample. The
partial derivatives of the right-hand side come from central differences of the pure
function ``bicycle3`` (the trajectory's Jacobian does not: it is the integral of the
sensitivity equations, exact to the integration's order). Outputs: yaw rate, roll and
the lateral acceleration a_y = V_w' + V_u Omega.
"""

from __future__ import annotations

import numpy as np

from concic.dynamics import nonlinear as nl
from concic.vehicles import Vehicle

_LATERAL = slice(nl.I_VW, nl.I_PHI + 1)  # V_w, Omega, p, phi in the bicycle3 state
_N = 4


def _rhs_factory(params: nl.BicycleParams):
    v = params.vehicle
    wb = v.wheelbase_m
    n_f0 = v.weight_n * v.cg_to_rear_m / wb
    n_r0 = v.weight_n * v.cg_to_front_m / wb
    drive = (v.rolling_resistance * n_f0, v.rolling_resistance * n_r0)

    def rhs(x: np.ndarray, vu: float, steer: np.ndarray) -> np.ndarray:
        """[V_w', Omega', p', phi'] and a_y at the lateral state x."""
        full = np.zeros(8)
        full[nl.I_VU] = vu
        full[_LATERAL] = x
        u = [steer[0], steer[1], drive[0], drive[1], 0.0, 0.0]
        dx = nl.bicycle3(0.0, full, u, params)[_LATERAL]
        return dx

    return rhs


def simulate_nonlinear3(
    v: Vehicle,
    time_s: np.ndarray,
    steer: np.ndarray,
    speed: np.ndarray,
    outputs: list[str],
    fit: tuple[str, ...] = (),
    values: dict[str, float] | None = None,
    substeps: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Outputs (n_t, n_out) and d y / d p_j (n_par, n_t, n_out), as ``identify.simulate``;
    ``substeps`` RK4 steps per sample interval."""
    values = dict(values or {})
    vehicle = v.replace(**values) if values else v
    f = _rhs_factory(nl.BicycleParams(vehicle))
    perturbed = []
    for name in fit:
        p = float(getattr(vehicle, name))
        h = 1e-6 * abs(p)
        perturbed.append(
            (
                _rhs_factory(nl.BicycleParams(vehicle.replace(**{name: p + h}))),
                _rhs_factory(nl.BicycleParams(vehicle.replace(**{name: p - h}))),
                2.0 * h,
            )
        )
    n_par = len(fit)
    dt = float(time_s[1] - time_s[0])
    eps = np.array([1e-7, 1e-7, 1e-7, 1e-9])  # state steps for df/dx (m/s, rad/s, rad/s, rad)

    def augmented(z: np.ndarray, vu: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, lam = z[:_N], z[_N:].reshape(n_par, _N)
        fx = f(x, vu, u)
        jac = np.empty((_N, _N))
        for i in range(_N):
            step = np.zeros(_N)
            step[i] = eps[i]
            jac[:, i] = (f(x + step, vu, u) - f(x - step, vu, u)) / (2 * eps[i])
        dfdp = np.array([(up(x, vu, u) - dn(x, vu, u)) / h2 for up, dn, h2 in perturbed])
        dlam = lam @ jac.T + dfdp.reshape(n_par, _N)
        return np.concatenate([fx, dlam.ravel()]), np.vstack([jac, dfdp.reshape(n_par, _N)])

    n_t = len(time_s)
    z = np.zeros(_N * (1 + n_par))
    zs = np.empty((n_t, z.size))
    dz0 = np.empty((n_t, z.size))
    steer = np.asarray(steer, dtype=float)
    speed = np.asarray(speed, dtype=float)
    jac_rows = np.empty((n_t, _N))
    dfdp_rows = np.empty((n_t, max(n_par, 1)))
    h = dt / substeps
    for k in range(n_t):
        zs[k] = z
        d1, parts_k = augmented(z, speed[k], steer[k])
        dz0[k] = d1
        jac_rows[k] = parts_k[0]
        if n_par:
            dfdp_rows[k] = parts_k[_N:, 0]
        if k == n_t - 1:
            break
        for i in range(substeps):  # inputs linear over the sample interval
            a, m, b = i / substeps, (i + 0.5) / substeps, (i + 1.0) / substeps

            def at(frac: float, k: int = k) -> tuple[float, np.ndarray]:
                return (
                    (1 - frac) * speed[k] + frac * speed[k + 1],
                    (1 - frac) * steer[k] + frac * steer[k + 1],
                )

            if i > 0:
                d1, _ = augmented(z, *at(a))
            d2, _ = augmented(z + 0.5 * h * d1, *at(m))
            d3, _ = augmented(z + 0.5 * h * d2, *at(m))
            d4, _ = augmented(z + h * d3, *at(b))
            z = z + h / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)
    x = zs[:, :_N]
    y = np.empty((n_t, len(outputs)))
    dy = np.empty((n_par, n_t, len(outputs)))
    lam = zs[:, _N:].reshape(n_t, n_par, _N)
    for i, name in enumerate(outputs):
        if name == "yaw_rate_radps":
            y[:, i] = x[:, 1]
            dy[:, :, i] = lam[:, :, 1].T
        elif name == "roll_rad":
            y[:, i] = x[:, 3]
            dy[:, :, i] = lam[:, :, 3].T
        else:  # a_y = V_w' + V_u Omega
            y[:, i] = dz0[:, 0] + speed * x[:, 1]
            for j in range(n_par):
                dy[j, :, i] = (
                    np.einsum("ti,ti->t", lam[:, j, :], jac_rows)
                    + dfdp_rows[:, j]
                    + speed * lam[:, j, 1]
                )
    return y, dy
