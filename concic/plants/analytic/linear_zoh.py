"""Exact zero-order-hold stepping of the linear plants, a whole control interval per call.

The linear plant (``concic.plants.analytic.plant.LinearPlant``) holds the
forward speed V at its reset value; its lateral states (2-DOF (4.44)-(4.45)
or 3-DOF (4.41)-(4.43)), the optional first-order steering lags (6.24)-(6.30)
and the heading ``psi' = Omega`` then form one LTI system

    s' = F s + G u,   s = (psi, V_w, Omega[, p, phi][, delta_f, delta_r]),
                      u = (delta_f cmd, delta_r cmd, F_dist, N_dist),

whose input is constant over a control interval. Its exact discretisation
``s(t + h) = Phi(h) s + Gamma(h) u`` (``discretise``: the matrix exponential
of the augmented matrix ``[[F, G], [0, 0]] h``) is computed once per reset
for the substep h and for h / 2. Only the world position is nonlinear,
``X' = V cos psi - V_w sin psi``, ``Y' = V sin psi + V_w cos psi``, and it
depends on s alone, so it is a quadrature over the exactly known s(t):
Simpson's rule on (0, h/2, h), which is what RK4 reduces to for a right-hand
side that does not depend on the integrated variable (local error O(h^5)).

Why not RK4 on the whole state: the ZOH step is exact for any h, so no
stiffness (a short steering lag, the tyre modes C / (M V) at low speed) can
make it unstable and no LSODA fallback is needed; substeps are taken only for
the accuracy of the position quadrature, from the spectral radius of the
(psi, lateral) block, whose modes are what the integrand varies with (the
steering angle does not enter it).

Every signal but X and Y is linear in ``w = (s, u)``: ``row = C w + r0``
(``output_map``) with the plant's signals (lateral acceleration
``V_w' + V Omega``, the linearised slip angles (4.39)-(4.40), ``C beta``,
static loads, rolling speed ``V / r``).
"""

from __future__ import annotations

import math

import numpy as np

from concic.core.jit import kernel
from concic.plants.analytic import rk4

# h |lambda| per substep: Simpson's relative error on exp(lambda t) is 2e-5 there
ACCURATE_H_LAMBDA = 0.5
N_U = 4  # inputs: steer commands (front, rear), lateral force, yaw moment
# parameter vector: physics step, substeps, speed limit, V, roll flag, then r0
P_DT, P_NSUB, P_VMAX, P_SPEED, P_ROLL, P_R0 = range(6)
N_P = P_R0 + rk4.N_SIGNALS
# the plant's buffer, as rk4's without aux: [signal row | command | parameters | state]
B_C = rk4.N_SIGNALS
B_P = B_C + rk4.N_C
B_Z = B_P + N_P


def discretise(f_mat: np.ndarray, g_mat: np.ndarray, h_s: float) -> np.ndarray:
    """[Phi | Gamma] of ``s' = F s + G u`` with u held over h (exact zero-order hold)."""
    from scipy.linalg import expm  # scipy.linalg is loaded by every run (path tracking)

    ns, nu = g_mat.shape
    aug = np.zeros((ns + nu, ns + nu))
    aug[:ns, :ns] = f_mat
    aug[:ns, ns:] = g_mat
    return expm(aug * h_s)[:ns]


def work_array(f_mat: np.ndarray, g_mat: np.ndarray, out_map: np.ndarray, h_s: float) -> np.ndarray:
    """The kernel's operands, one array: [Phi | Gamma](h), (h / 2), the output map, scratch."""
    ns = f_mat.shape[0]
    work = np.zeros((2 * ns + rk4.N_SIGNALS + 3, ns + N_U))
    work[:ns] = discretise(f_mat, g_mat, h_s)
    work[ns : 2 * ns] = discretise(f_mat, g_mat, 0.5 * h_s)
    work[2 * ns : 2 * ns + rk4.N_SIGNALS] = out_map
    return work


@kernel
def _pose_rates(speed, psi, vw):
    c, s = math.cos(psi), math.sin(psi)
    return speed * c - vw * s, speed * s + vw * c


@kernel
def _matvec(work, first, ns, w, res):
    """res = work[first : first + ns] @ w."""
    for i in range(ns):
        acc = 0.0
        for j in range(w.shape[0]):
            acc += work[first + i, j] * w[j]
        res[i] = acc


@kernel
def _row(z, p, work, ns, w, row):
    """Signal row of the state whose (s, u) is w: C w + r0, with X and Y from z."""
    base = 2 * ns
    for i in range(rk4.N_SIGNALS):
        acc = p[P_R0 + i]
        for j in range(w.shape[0]):
            acc += work[base + i, j] * w[j]
        row[i] = acc
    row[0] = z[0]
    row[1] = z[1]


@kernel(aot="f8[::1], f8[:, ::1], f8[:, :], i8")
def run_interval(buf, work, out, n_steps):
    """``n_steps`` physics steps of ``p[P_NSUB]`` ZOH substeps; returns (steps done, status).

    In ``buf`` (layout ``B_*``) the state z = (X, Y, psi, V, s[1:], speed-loop
    integral) is advanced in place (V and the unused integral stay); ``work``
    is ``work_array``'s; ``out``, status codes and the signal row at the head
    of ``buf`` as ``rk4.run_interval``.
    """
    if not rk4.out_fits(out, n_steps):
        return 0, rk4.STATUS_OUT
    write_out = out.shape[0] > 0
    sig, c, p, z = buf[: rk4.N_SIGNALS], buf[B_C:B_P], buf[B_P:B_Z], buf[B_Z:]
    nw = work.shape[1]
    ns = nw - N_U
    scratch = 2 * ns + rk4.N_SIGNALS
    w, s_half, s_end = work[scratch], work[scratch + 1], work[scratch + 2]
    # w = (s, u): s from z (psi, then the states after V), u from the command
    w[0] = z[2]
    for i in range(1, ns):
        w[i] = z[3 + i]
    w[ns] = c[rk4.C_DF]
    w[ns + 1] = c[rk4.C_DR]
    w[ns + 2] = c[rk4.C_FDIST]
    w[ns + 3] = c[rk4.C_NDIST]
    n_sub = int(p[P_NSUB])
    h = p[P_DT] / n_sub
    speed = p[P_SPEED]
    roll = p[P_ROLL] != 0.0
    x, y = z[0], z[1]
    for k in range(n_steps):
        for _ in range(n_sub):
            _matvec(work, ns, ns, w, s_half)
            _matvec(work, 0, ns, w, s_end)
            dx0, dy0 = _pose_rates(speed, w[0], w[1])
            dx1, dy1 = _pose_rates(speed, s_half[0], s_half[1])
            dx2, dy2 = _pose_rates(speed, s_end[0], s_end[1])
            x += h / 6.0 * (dx0 + 4.0 * dx1 + dx2)
            y += h / 6.0 * (dy0 + 4.0 * dy1 + dy2)
            for i in range(ns):
                w[i] = s_end[i]
        if not (math.isfinite(x) and math.isfinite(y)):
            return k, rk4.STATUS_NONFINITE
        for i in range(ns):
            if not math.isfinite(w[i]):
                return k, rk4.STATUS_NONFINITE
        if math.hypot(speed, w[1]) > p[P_VMAX]:
            return k, rk4.STATUS_SPEED
        if roll and abs(w[4]) > 0.5 * math.pi:
            return k, rk4.STATUS_ROLL
        z[0], z[1], z[2] = x, y, w[0]
        for i in range(1, ns):
            z[3 + i] = w[i]
        if write_out:
            _row(z, p, work, ns, w, out[k])
    _row(z, p, work, ns, w, sig)
    return n_steps, rk4.STATUS_OK
