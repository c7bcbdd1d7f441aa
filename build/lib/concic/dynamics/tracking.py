"""Path-tracking error model (7.19)-(7.25) and its slow/fast split (7.31)-(7.33).

State x = [e_d, V_w, Omega, e_theta] (``STATES_TRACKING``), constant forward
speed V, path curvature kappa as an exogenous input:

    e_d'     = V_w + V e_theta                 (7.21)
    [V_w, Omega]' = 2-DOF A, B of equations.md (7.15)-(7.18)
    e_theta' = Omega - V kappa                 (7.19; kappa = 0 on a straight path)

so x' = A x + B u + E kappa. Inputs: the front steer angle, or [delta_f,
delta_r] for double steering. With steering lag the commanded angles become
the inputs and the actual angles extra states after e_theta (6.24-style, via
``concic.dynamics.linear.with_steer_lag``).

A has a double eigenvalue at 0 with a single eigenvector (a 2x2 Jordan block:
the kinematic pair e_d, e_theta), plus the fast 2-DOF (and lag) poles. Naive
eigenvector matrices are singular there, so ``slow_fast_split`` does not use
eigenvectors: because the fast states never depend on e_d and e_theta (the
columns of A for e_d and e_theta vanish outside the slow rows), the
transformation z_s = x_s + M x_f with M solving the Sylvester equation
A_ss M - M A_ff = A_sf block-diagonalises A exactly:

    z_s' = A_ss z_s + (B_s + M B_f) u,   x_f' = A_ff x_f + B_f u.

A_ss = [[0, V], [0, 0]] is the thesis's Jordan block (7.33) in the
coordinates (e_d, e_theta); scaling the second coordinate by V gives
[[0, 1], [0, 0]]. The slow coordinates are the physical errors plus fast
corrections, so weights q_1, q_2 on them mean what they say; z_s = x_s
whenever the fast states are at rest. The split needs the fast spectrum to
exclude 0 (any V > 0 for a stable 2-DOF vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from concic.dynamics.linear import linear2, with_steer_lag
from concic.vehicles import Vehicle

STATES_TRACKING = ("offset_m", "lateral_speed_mps", "yaw_rate_radps", "heading_error_rad")
SLOW_STATES = (0, 3)


@dataclass(frozen=True)
class TrackingModel:
    """x' = A x + B u + E kappa with named states and inputs."""

    a: np.ndarray
    b: np.ndarray
    e: np.ndarray  # column multiplying the path curvature
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    speed_mps: float


def tracking_model(
    vehicle: Vehicle,
    speed_mps: float,
    *,
    double_steer: bool = False,
    steer_lag_s: float | None = None,
) -> TrackingModel:
    """The error model (7.22)-(7.25) at forward speed V.

    ``double_steer``: inputs [delta_f, delta_r] (else delta_f only).
    ``steer_lag_s``: append first-order steering lag states (inputs become the
    commanded angles); ``None`` or 0 for an ideal actuator.
    """
    a2, b2 = linear2(vehicle, speed_mps)
    v = speed_mps
    a = np.zeros((4, 4))
    a[0, 1], a[0, 3] = 1.0, v
    a[1:3, 1:3] = a2
    a[3, 2] = 1.0
    cols = [0, 1] if double_steer else [0]
    b = np.zeros((4, len(cols)))
    b[1:3, :] = b2[:, cols]
    e = np.array([0.0, 0.0, 0.0, -v])
    inputs = ("front_steer_rad", "rear_steer_rad")[: len(cols)]
    states = STATES_TRACKING
    if steer_lag_s:
        a, b = with_steer_lag(a, b, steer_lag_s)
        e = np.concatenate([e, np.zeros(len(cols))])
        states = (*states, *inputs)
        inputs = tuple(name.replace("_rad", "_cmd_rad") for name in inputs)
    return TrackingModel(a, b, e, states, inputs, v)


@dataclass(frozen=True)
class SlowFastSplit:
    """Block-diagonal form of the error model (see the module docstring).

    ``transform`` (n x n) maps x to [z_s, x_f]; ``slow_rows`` = transform[:2]
    gives the slow coordinates z_s = slow_rows @ x.
    """

    a_slow: np.ndarray  # 2x2 Jordan block [[0, V], [0, 0]]
    b_slow: np.ndarray  # 2 x m
    a_fast: np.ndarray
    b_fast: np.ndarray
    coupling: np.ndarray  # M, 2 x (n-2)
    slow_rows: np.ndarray  # 2 x n in the original state order
    fast_index: tuple[int, ...]

    @property
    def fast_eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.a_fast)


def slow_fast_split(
    a: np.ndarray, b: np.ndarray, slow: tuple[int, ...] = SLOW_STATES
) -> SlowFastSplit:
    """Separate the kinematic (slow) pair from the fast modes, (7.31)-(7.33)."""
    n = a.shape[0]
    fast = tuple(i for i in range(n) if i not in slow)
    s_idx, f_idx = np.array(slow), np.array(fast)
    a_fs = a[np.ix_(f_idx, s_idx)]
    if np.any(np.abs(a_fs) > 1e-12 * max(1.0, np.abs(a).max())):
        raise ValueError("the fast states depend on the slow ones: not the tracking structure")
    a_ss, a_sf, a_ff = a[np.ix_(s_idx, s_idx)], a[np.ix_(s_idx, f_idx)], a[np.ix_(f_idx, f_idx)]
    if np.min(np.abs(np.linalg.eigvals(a_ff))) < 1e-9:
        raise ValueError("a fast eigenvalue is at the origin: no slow/fast separation")
    # A_ss M + M (-A_ff) = A_sf
    m = linalg.solve_sylvester(a_ss, -a_ff, a_sf)
    rows = np.zeros((len(slow), n))
    rows[:, s_idx] = np.eye(len(slow))
    rows[:, f_idx] = m
    b_slow = b[s_idx] + m @ b[f_idx]
    return SlowFastSplit(a_ss, b_slow, a_ff, b[f_idx], m, rows, fast)


def kinematic_slow_subsystem(wheelbase_m: float, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic limit of the slow subsystem for the rear-axle reference point:
    e_d' = V e_theta, e_theta' = (V/L) delta (equations.md's check)."""
    v = speed_mps
    return np.array([[0.0, v], [0.0, 0.0]]), np.array([[0.0], [v / wheelbase_m]])


def steady_state(model: TrackingModel, curvature_per_m: float, zero_heading: bool = False):
    """Equilibrium (x_ss, u_ss) of the error model on a path of constant curvature.

    Conditions: x' = 0 and e_d = 0; for two steering inputs also e_theta = 0
    (the double-steering vehicle can turn without body side-slip angle to the
    path, so it is the natural second condition; ``zero_heading`` forces it
    for one input too, which is then generally infeasible). The lag states, if
    any, equal the inputs automatically. Solved as one linear system.
    """
    a, b, e = model.a, model.b, model.e
    n, m = b.shape
    constraints = [np.eye(n)[0]]
    if m >= 2 or zero_heading:
        constraints.append(np.eye(n)[3])
    k = len(constraints)
    lhs = np.zeros((n + k, n + m))
    lhs[:n, :n], lhs[:n, n:] = a, b
    lhs[n:, :n] = np.asarray(constraints)
    rhs = np.concatenate([-e * curvature_per_m, np.zeros(k)])
    sol, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    return sol[:n], sol[n:]
