"""Compiled fixed-step RK4 for the nonlinear bicycle plants, a whole control interval per call.

The model is ``concic.dynamics.nonlinear._bicycle_eval`` (bicycle 3-DOF
(4.26)-(4.33) with roll, or 2-DOF (4.34)-(4.36)), linear tyres with the
low-speed floors, the optional first-order steering lag, and the plant's PI
speed loop (``concic.plants.analytic.plant._SpeedLoop``) whose integral is the
last state, written again here operation for operation in numba.
``run_interval`` holds one command for ``n_steps`` physics steps of
``n_sub`` RK4 substeps each, fills the runner's signal rows inside the
compiled code, and leaves the signal row of the final state in ``sig`` (so the
plant needs no second kernel call to report its state).

Cost per physics step: four model evaluations. The first RK4 stage of a step
is the model at the state the previous step ended on, which is also the
evaluation the signal row of that state needs, so it is computed once and
used twice; only the interval's first step pays an extra evaluation (the
command has just changed).

The parameter vector (``P_*``), the command vector (``C_*``), the speed loop
(``drive_forces``) and the status codes are shared with the kinematic kernel
(``concic.plants.analytic.kinematic_rk4``).

Stiffness (issue 10: a stiff vehicle must never go unstable silently): RK4 is
stable for h |lambda| up to about 2.6 in every left-half-plane direction (2.785
on the negative real axis, 2.83 on the imaginary one). ``substeps_for`` takes
the spectral radius of the model's Jacobian at the current state (the tyre
terms C / (M V) grow as the speed falls) and splits each physics step into
``ceil(rho dt / STABLE_H_LAMBDA)`` substeps; the plant re-checks whenever the
forward speed has moved by a fifth since the last check, and hands a model
that would need more than ``MAX_SUBSTEPS`` to ``solve_ivp`` (LSODA) instead.
"""

from __future__ import annotations

import math

import numpy as np

from concic.core.jit import kernel

STABLE_H_LAMBDA = 2.5  # inside RK4's stability region in every left-half-plane direction
MAX_SUBSTEPS = 64  # beyond this a stiff solver is cheaper than explicit substeps

# parameter vector (P_*) and command vector (C_*) layouts
(
    P_M,
    P_A,
    P_B,
    P_CF,
    P_CR,
    P_FR,
    P_H,
    P_MSH,
    P_IX,
    P_DPHI,
    P_KPHI,
    P_IZ,
    P_TAU,
    P_FLOOR,
    P_VROLL,
    P_RADIUS,
    P_ROLL,
    P_KP,
    P_KI,
    P_FF,
    P_FLIM,
    P_NDRIVEN,
    P_NFRONT,
    P_NREAR,
    P_G,
    P_DT,
    P_NSUB,
    P_VMAX,
) = range(28)
N_P = 28  # P_DT: physics step (s); P_NSUB: RK4 substeps per step; P_VMAX: speed limit (m/s)
C_DF, C_DR, C_MODE, C_VREF, C_FF_FRONT, C_FF_REAR, C_FDIST, C_NDIST = range(8)
N_C = 8
MODE_SPEED, MODE_FORCE = 0, 1
N_SIGNALS = 11 + 4 * 2  # BODY_SIGNALS, then 4 per-axle signals x (front, rear)
N_AUX = 11  # per-evaluation signals rhs() leaves in aux
N_WORK = 6  # rows of the work array: k1, k2, k3, k4, stage state, next state
# One buffer per plant holds what a kernel call reads and writes (each argument costs the
# dispatcher ~50 ns): [signal row | aux | command | parameters | state]; offsets B_*.
B_AUX = N_SIGNALS
B_C = B_AUX + N_AUX
B_P = B_C + N_C
B_Z = B_P + N_P


@kernel
def drive_forces(z, p, c):
    """(front axle force, rear axle force, d integral / dt): the plant's speed loop."""
    if c[C_MODE] == MODE_FORCE:
        return c[C_FF_FRONT], c[C_FF_REAR], 0.0
    err = c[C_VREF] - z[3]
    integral = z[z.shape[0] - 1]
    raw = p[P_FF] + p[P_M] * (p[P_KP] * err + p[P_KI] * integral)
    if raw > p[P_FLIM]:
        force, d_int = p[P_FLIM], min(err, 0.0)
    elif raw < -p[P_FLIM]:
        force, d_int = -p[P_FLIM], max(err, 0.0)
    else:
        force, d_int = raw, err
    share = force / p[P_NDRIVEN]
    return share * p[P_NFRONT], share * p[P_NREAR], d_int


@kernel
def rhs(z, p, c, dz, aux):
    """dz/dt of the bicycle model plus speed-loop integral; aux (11) gets the signals."""
    roll = p[P_ROLL] != 0.0
    lag = p[P_TAU] > 0.0
    psi, vu, vw, om = z[2], z[3], z[4], z[5]
    i_steer = 8 if roll else 6
    if lag:
        d_f, d_r = z[i_steer], z[i_steer + 1]
    else:
        d_f, d_r = c[C_DF], c[C_DR]
    ft_f, ft_r, d_int = drive_forces(z, p, c)
    m, a, b = p[P_M], p[P_A], p[P_B]
    wb = a + b
    f_r = p[P_FR]
    cf, sf = math.cos(d_f), math.sin(d_f)
    cr, sr = math.cos(d_r), math.sin(d_r)
    vyf, vyr = vw + a * om, vw - b * om
    long_f, lat_f = vu * cf + vyf * sf, -vu * sf + vyf * cf
    long_r, lat_r = vu * cr + vyr * sr, -vu * sr + vyr * cr
    beta_f = -math.atan(lat_f / max(long_f, p[P_FLOOR]))
    beta_r = -math.atan(lat_r / max(long_r, p[P_FLOOR]))
    fy_f, fy_r = p[P_CF] * beta_f, p[P_CR] * beta_r
    roll_f = math.tanh(long_f / p[P_VROLL])
    roll_r = math.tanh(long_r / p[P_VROLL])
    weight = m * p[P_G]
    n_f0, n_r0 = weight * b / wb, weight * a / wb
    k_load = m * p[P_H] / wb
    fu0 = (
        (ft_f - f_r * n_f0 * roll_f) * cf
        - fy_f * sf
        + (ft_r - f_r * n_r0 * roll_r) * cr
        - fy_r * sr
    )
    dfu_da = f_r * k_load * (roll_f * cf - roll_r * cr)
    a_u = fu0 / (m - dfu_da)
    n_f = max(n_f0 - k_load * a_u, 0.0)
    n_r = max(n_r0 + k_load * a_u, 0.0)
    fx_f = ft_f - f_r * n_f * roll_f
    fx_r = ft_r - f_r * n_r * roll_r
    f_u = fx_f * cf - fy_f * sf + fx_r * cr - fy_r * sr
    fw_f = fx_f * sf + fy_f * cf
    fw_r = fx_r * sr + fy_r * cr
    f_w = fw_f + fw_r + c[C_FDIST]
    n_z = a * fw_f - b * fw_r + c[C_NDIST]
    vu_dot = f_u / m + vw * om
    if roll:
        pr, phi = z[6], z[7]
        ms_h, i_x = p[P_MSH], p[P_IX]
        r_roll = -p[P_DPHI] * pr + (ms_h * p[P_G] - p[P_KPHI]) * phi
        det = m * i_x - ms_h * ms_h
        a_w = (i_x * f_w - ms_h * r_roll) / det
        dz[6] = (m * r_roll - ms_h * f_w) / det
        dz[7] = pr
    else:
        a_w = f_w / m
    cpsi, spsi = math.cos(psi), math.sin(psi)
    dz[0] = vu * cpsi - vw * spsi
    dz[1] = vu * spsi + vw * cpsi
    dz[2] = om
    dz[3] = vu_dot
    dz[4] = a_w - vu * om
    dz[5] = n_z / p[P_IZ]
    if lag:
        dz[i_steer] = (c[C_DF] - d_f) / p[P_TAU]
        dz[i_steer + 1] = (c[C_DR] - d_r) / p[P_TAU]
    dz[z.shape[0] - 1] = d_int
    aux[0] = d_f
    aux[1] = d_r
    aux[2] = a_w
    aux[3] = long_f / p[P_RADIUS]
    aux[4] = long_r / p[P_RADIUS]
    aux[5] = n_f
    aux[6] = n_r
    aux[7] = beta_f
    aux[8] = beta_r
    aux[9] = fy_f
    aux[10] = fy_r


@kernel
def _signals(z, p, aux, row):
    """The runner's signal row (``signal_names(("front", "rear"))``) of state z."""
    roll = p[P_ROLL] != 0.0
    row[0] = z[0]
    row[1] = z[1]
    row[2] = z[2]
    row[3] = z[3]
    row[4] = z[4]
    row[5] = z[5]
    row[6] = z[7] if roll else 0.0
    row[7] = z[6] if roll else 0.0
    row[8] = aux[0]
    row[9] = aux[1]
    row[10] = aux[2]
    for j in range(8):
        row[11 + j] = aux[3 + j]


STATUS_OK, STATUS_NONFINITE, STATUS_SPEED, STATUS_ROLL, STATUS_OUT = range(5)


@kernel
def out_fits(out, n_steps):
    """Whether ``out`` takes ``n_steps`` signal rows (no row written when it has none)."""
    return out.shape[0] == 0 or (out.shape[0] >= n_steps and out.shape[1] == N_SIGNALS)


@kernel
def stage_argument(out, base, scale, slope):
    """out = base + scale slope: the state an RK4 stage evaluates the model at."""
    for j in range(base.shape[0]):
        out[j] = base[j] + scale * slope[j]


@kernel
def combine_stages(state, h, k1, k2, k3, k4):
    """state += h / 6 (k1 + 2 k2 + 2 k3 + k4): one RK4 step from its four stages."""
    for j in range(state.shape[0]):
        state[j] = state[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@kernel(aot="f8[::1], i8, b1, b1, f8, f8, f8, f8")
def apply_steer_speed(buf, b_c, steers_front, steers_rear, limit, front, rear, speed):
    """A steer angle per axle (clipped to the limit; 0 on an axle that does not steer) and a
    speed reference into the command at ``buf[b_c:]``, as ``AnalyticPlant._set_command``
    sets them for a ``SteerCommand`` without torques (the compiled closed loop's commands,
    ``concic.run.compiled_loop``)."""
    held_front, held_rear = 0.0, 0.0
    if steers_front:
        held_front = -limit if front < -limit else min(front, limit)
    if steers_rear:
        held_rear = -limit if rear < -limit else min(rear, limit)
    buf[b_c + C_DF] = held_front
    buf[b_c + C_DR] = held_rear
    buf[b_c + C_MODE] = MODE_SPEED
    buf[b_c + C_VREF] = speed


@kernel(aot="f8[::1], f8[:, ::1], f8[:, :], i8")
def run_interval(buf, work, out, n_steps):
    """``n_steps`` physics steps of ``p[P_NSUB]`` RK4 substeps; returns (steps done, status).

    ``buf`` (layout ``B_*``): the state z is advanced in place; a step whose
    state is not finite, too fast or rolled over is not taken (z keeps the last
    good state) and its status is returned; the signal row of the final state
    is left at its head. ``work`` (``N_WORK`` x len(z)) is scratch. ``out``:
    one signal row per step, or no rows (none written); ``STATUS_OUT`` if it
    has rows but too few.
    """
    if not out_fits(out, n_steps):
        return 0, STATUS_OUT
    write_out = out.shape[0] > 0
    sig, aux, c, p, z = buf[:N_SIGNALS], buf[B_AUX:B_C], buf[B_C:B_P], buf[B_P:B_Z], buf[B_Z:]
    n = z.shape[0]
    k1, k2, k3, k4, tmp, nxt = work[0], work[1], work[2], work[3], work[4], work[5]
    n_sub = int(p[P_NSUB])
    h = p[P_DT] / n_sub
    speed_limit = p[P_VMAX]
    roll = p[P_ROLL] != 0.0
    rhs(z, p, c, k1, aux)  # the command changed: stage 1 of the first step
    for k in range(n_steps):
        for j in range(n):
            nxt[j] = z[j]
        for i in range(n_sub):
            if i > 0:
                rhs(nxt, p, c, k1, aux)
            stage_argument(tmp, nxt, 0.5 * h, k1)
            rhs(tmp, p, c, k2, aux)
            stage_argument(tmp, nxt, 0.5 * h, k2)
            rhs(tmp, p, c, k3, aux)
            stage_argument(tmp, nxt, h, k3)
            rhs(tmp, p, c, k4, aux)
            combine_stages(nxt, h, k1, k2, k3, k4)
        for j in range(n):
            if not math.isfinite(nxt[j]):
                return k, STATUS_NONFINITE
        if math.hypot(nxt[3], nxt[4]) > speed_limit:
            return k, STATUS_SPEED
        if roll and abs(nxt[7]) > 0.5 * math.pi:
            return k, STATUS_ROLL
        for j in range(n):
            z[j] = nxt[j]
        rhs(z, p, c, k1, aux)  # the signals of z, and stage 1 of the next step
        if write_out:
            _signals(z, p, aux, out[k])
    _signals(z, p, aux, sig)
    return n_steps, STATUS_OK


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


def substeps_for(rho_per_s: float, dt_s: float) -> int:
    """RK4 substeps per physics step that keep h |lambda| within STABLE_H_LAMBDA."""
    return max(1, math.ceil(rho_per_s * dt_s / STABLE_H_LAMBDA))
