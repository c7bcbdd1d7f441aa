"""Compiled fixed-step RK4 for the kinematic plants, a whole control interval per call.

The models are ``concic.dynamics.kinematic``'s, written again here operation
for operation in numba:

* steered (``KIND_BICYCLE``: front steer only, bicycle / tricycle / car;
  ``KIND_DOUBLE``: both axles steered): pose, forward speed under the tractive
  force against rolling resistance ``f_r M g tanh(V_u / v_roll)``, the optional
  first-order steering lag, and the plant's PI speed loop
  (``concic.plants.analytic.rk4.drive_forces``) whose integral is the last state;
  state ``(X, Y, psi, V_u[, delta_f, delta_r], integral)``;
* differential drive (``KIND_DIFFDRIVE``, thesis 7.4): the command's wheel
  spin rates (in ``C_DF``, ``C_DR``) set ``V_u`` and ``Omega``; state
  ``(X, Y, psi, unused)``.

The parameter and command vectors are ``concic.plants.analytic.rk4``'s layout
(the bicycle's entries this model needs) followed by the ``P_*`` slots below.
Signals follow ``concic.plants.analytic.plant.KinematicPlant._signals``: zero
slip and side force, per-axle loads with longitudinal transfer (4.12)-(4.13),
and the lateral acceleration ``V_w' + V_u Omega`` with ``V_w'`` from
differentiating the no-slip constraints.

As ``rk4.run_interval``: the stage-1 evaluation of each step is the signal
evaluation of the state the previous step ended on; the substeps per physics
step come from the Jacobian's spectral radius (a short steering lag is what
makes this model stiff: ``1 / tau``), see ``rk4.substeps_for``.
"""

from __future__ import annotations

import math

import numpy as np

from concic.core.jit import kernel
from concic.plants.analytic import rk4

KIND_BICYCLE, KIND_DOUBLE, KIND_DIFFDRIVE = 0, 1, 2
P_KIND = rk4.N_P
P_HALF_TRACK = rk4.N_P + 1  # diffdrive: half the distance between the drive wheels
P_LOAD_LEFT = rk4.N_P + 2  # diffdrive: static drive-wheel loads (N)
P_LOAD_RIGHT = rk4.N_P + 3
N_P = rk4.N_P + 4
N_AUX = 8  # per-evaluation values rhs() leaves in aux
# the plant's buffer, as rk4's: [signal row | aux | command | parameters | state]
B_AUX = rk4.N_SIGNALS
B_C = B_AUX + N_AUX
B_P = B_C + rk4.N_C
B_Z = B_P + N_P


@kernel
def rhs(z, p, c, dz, aux):
    """dz/dt of the kinematic model (speed-loop integral last); aux gets what signals need."""
    n = z.shape[0]
    psi = z[2]
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if p[P_KIND] == KIND_DIFFDRIVE:
        r = p[rk4.P_RADIUS]
        w_l, w_r = c[rk4.C_DF], c[rk4.C_DR]
        vu = 0.5 * r * (w_r + w_l)
        om = 0.5 * r * (w_r - w_l) / p[P_HALF_TRACK]
        dz[0] = vu * cpsi
        dz[1] = vu * spsi
        dz[2] = om
        dz[n - 1] = 0.0
        aux[0] = vu
        aux[1] = om
        return
    lag = p[rk4.P_TAU] > 0.0
    double = p[P_KIND] == KIND_DOUBLE
    vu = z[3]
    if lag:
        d_f, d_r = z[4], z[5]
    else:
        d_f, d_r = c[rk4.C_DF], c[rk4.C_DR]
    if not double:
        d_r = 0.0
    a, b = p[rk4.P_A], p[rk4.P_B]
    wb = a + b
    tf, tr = math.tan(d_f), math.tan(d_r)
    vw = vu * (b * tf + a * tr) / wb
    om = vu * (tf - tr) / wb
    ft_f, ft_r, d_int = rk4.drive_forces(z, p, c)
    m = p[rk4.P_M]
    drag = p[rk4.P_FR] * m * p[rk4.P_G] * math.tanh(vu / p[rk4.P_VROLL])
    vu_dot = (ft_f + ft_r - drag) / m
    dz[0] = vu * cpsi - vw * spsi
    dz[1] = vu * spsi + vw * cpsi
    dz[2] = om
    dz[3] = vu_dot
    ddf, ddr = 0.0, 0.0
    if lag:
        cmd_r = c[rk4.C_DR] if double else 0.0
        ddf = (c[rk4.C_DF] - d_f) / p[rk4.P_TAU]
        ddr = (cmd_r - d_r) / p[rk4.P_TAU]
        dz[4] = ddf
        dz[5] = ddr
    dz[n - 1] = d_int
    # V_w' from differentiating the constraints: d tan(delta) / dt = (1 + tan^2) delta'
    dtf = (1.0 + tf * tf) * ddf
    dtr = (1.0 + tr * tr) * ddr if double else 0.0
    vw_dot = (vu_dot * (b * tf + a * tr) + vu * (b * dtf + a * dtr)) / wb
    aux[0] = vu
    aux[1] = om
    aux[2] = vw
    aux[3] = d_f
    aux[4] = d_r
    aux[5] = vw_dot + vu * om
    aux[6] = vu_dot - vw * om  # a_u, for the load transfer
    aux[7] = 0.0


@kernel
def _signals(z, p, c, aux, row):
    """The runner's signal row of state z (wheels: front/rear axle, or drive left/right)."""
    row[0] = z[0]
    row[1] = z[1]
    row[2] = z[2]
    row[3] = aux[0]
    row[5] = aux[1]
    row[6] = 0.0
    row[7] = 0.0
    for j in range(15, 19):  # slip angles and lateral forces: none without slip
        row[j] = 0.0
    if p[P_KIND] == KIND_DIFFDRIVE:
        row[4] = 0.0
        row[8] = 0.0
        row[9] = 0.0
        row[10] = aux[0] * aux[1]
        row[11] = c[rk4.C_DF]
        row[12] = c[rk4.C_DR]
        row[13] = p[P_LOAD_LEFT]
        row[14] = p[P_LOAD_RIGHT]
        return
    vu, om, vw = aux[0], aux[1], aux[2]
    a, b = p[rk4.P_A], p[rk4.P_B]
    wb = a + b
    row[4] = vw
    row[8] = aux[3]
    row[9] = aux[4]
    row[10] = aux[5]
    row[11] = math.hypot(vu, vw + a * om) / p[rk4.P_RADIUS]
    row[12] = math.hypot(vu, vw - b * om) / p[rk4.P_RADIUS]
    # (4.12)-(4.13): static split plus longitudinal load transfer
    weight = p[rk4.P_M] * p[rk4.P_G]
    transfer = p[rk4.P_M] * aux[6] * p[rk4.P_H] / wb
    row[13] = max(weight * b / wb - transfer, 0.0)
    row[14] = max(weight * a / wb + transfer, 0.0)


@kernel(aot="f8[::1], f8[:, ::1], f8[:, :], i8")
def run_interval(buf, work, out, n_steps):
    """``n_steps`` physics steps of ``p[P_NSUB]`` RK4 substeps; returns (steps done, status).

    Arguments and status codes as ``rk4.run_interval`` (buffer layout ``B_*``
    here; only ``STATUS_NONFINITE`` and ``STATUS_SPEED``, on ``|V_u|``, occur).
    """
    if not rk4.out_fits(out, n_steps):
        return 0, rk4.STATUS_OUT
    write_out = out.shape[0] > 0
    sig, aux, c, p, z = buf[: rk4.N_SIGNALS], buf[B_AUX:B_C], buf[B_C:B_P], buf[B_P:B_Z], buf[B_Z:]
    n = z.shape[0]
    k1, k2, k3, k4, tmp, nxt = work[0], work[1], work[2], work[3], work[4], work[5]
    n_sub = int(p[rk4.P_NSUB])
    h = p[rk4.P_DT] / n_sub
    speed_limit = p[rk4.P_VMAX]
    diff = p[P_KIND] == KIND_DIFFDRIVE
    rhs(z, p, c, k1, aux)  # the command changed: stage 1 of the first step
    for k in range(n_steps):
        for j in range(n):
            nxt[j] = z[j]
        for i in range(n_sub):
            if i > 0:
                rhs(nxt, p, c, k1, aux)
            rk4.stage_argument(tmp, nxt, 0.5 * h, k1)
            rhs(tmp, p, c, k2, aux)
            rk4.stage_argument(tmp, nxt, 0.5 * h, k2)
            rhs(tmp, p, c, k3, aux)
            rk4.stage_argument(tmp, nxt, h, k3)
            rhs(tmp, p, c, k4, aux)
            rk4.combine_stages(nxt, h, k1, k2, k3, k4)
        for j in range(n):
            if not math.isfinite(nxt[j]):
                return k, rk4.STATUS_NONFINITE
        if not diff and abs(nxt[3]) > speed_limit:
            return k, rk4.STATUS_SPEED
        for j in range(n):
            z[j] = nxt[j]
        rhs(z, p, c, k1, aux)  # the signals of z, and stage 1 of the next step
        if write_out:
            _signals(z, p, c, aux, out[k])
    _signals(z, p, c, aux, sig)
    return n_steps, rk4.STATUS_OK


@kernel(aot="f8[::1], f8[::1], f8[::1]")
def jacobian(z, p, c):
    """Central-difference Jacobian of ``rhs`` at z (the speed-loop integral included)."""
    n = z.shape[0]
    jac = np.empty((n, n))
    zp, zm = z.copy(), z.copy()
    fp, fm = np.empty(n), np.empty(n)
    aux = np.empty(N_AUX)
    for j in range(n):
        step = 1e-6 * max(1.0, abs(z[j]))
        zp[j] = z[j] + step
        zm[j] = z[j] - step
        rhs(zp, p, c, fp, aux)
        rhs(zm, p, c, fm, aux)
        for i in range(n):
            jac[i, j] = (fp[i] - fm[i]) / (2.0 * step)
        zp[j] = z[j]
        zm[j] = z[j]
    return jac
