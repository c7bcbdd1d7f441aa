"""Tyre forces for the MuJoCo testbed, as numba kernels (no MuJoCo callback).

Wheel-ground contacts are frictionless, so MuJoCo supplies only the normal
load N. Per wheel and physics step the kernel computes, in the wheel frame
(h: rolling direction, l = z x h: lateral):

* slip angle (equations.md; 4.9-4.10, 4.20-4.21), ``beta = -atan(v_l / max(|v_h|, v_floor))``
  from the contact point's velocity: identical to
  ``delta - atan2(V_w + x Omega, V_u - y Omega)`` when driving forward faster
  than ``v_floor``; bounded (|beta| < pi/2) and finite at standstill;
* lateral force ``F_y = C beta`` (4.7-4.8), linear by default. Low-speed
  regularisation: ``|F_y| <= m_lat |v_l| / dt``, the force that would stop the
  contact's lateral sliding within one step (``m_lat``: half the rigid-body
  effective mass at the contact). It binds only below about
  ``C dt / m_lat`` (about 0.1 m/s on CONCIC III), and it removes the
  step-to-step chatter of the explicit stiff damper ``C / v_floor``;
* longitudinal force from the slip velocity ``s = omega r - v_h`` of the
  spinning wheel, ``F_x = C_x s / sqrt(v_h^2 + v_eps^2)``. Explicitly this is
  unstable for ``dt C_x r^2 / (v_eps J) > 2`` (tyre-forces-notes.md; 35 on
  CONCIC III), so the kernel evaluates it linearly implicitly over the spin
  dynamics ``J omega' = T - r F_x`` (4.14, 4.17): with ``k = C_x / sqrt(...)``,
  ``F_x = k (s + dt r T / J) / (1 + k dt r^2 / J)``. Stable for any k, and
  in steady rolling it gives ``F_x = T / r`` with ``s = T / (r k)``, exactly
  the continuous model's slip;
* rolling resistance ``F_R = f_r N`` (4.11) against the rolling direction
  (smooth sign ``tanh(v_h / v_roll)``), applied at the wheel centre so that,
  as in the thesis, it does not enter the spin balance (4.14);
* optional saturation: the tyre force vector (F_x, F_y) is scaled to
  ``|F| <= mu N`` (never the default for validation, equations.md);
* with ``Vehicle.tyre_model`` ``fiala`` or ``pacejka``, F_y is that law of
  ``concic.dynamics.tyres`` (the compiled functions the analytical models
  call) at the wheel's measured load, with the wheel's static load as the
  nominal load, and (F_x, F_y) is limited by its friction ellipse instead of
  the optional circle;
* a wheel in the air (N = 0) carries nothing; below ``load_floor_n`` the
  tyre's forces fade linearly with N, so lift-off is continuous.

Cached on disk through ``concic.core.jit.kernel``, whose stamp covers
``concic.dynamics.tyres`` too: numba's plain ``cache=True`` is keyed on this file
alone and kept calling a stale copy of the tyre laws after they changed.

Casters are the same wheel with their own small cornering stiffness, no drive
torque and a free swivel: their side force at the trailing contact turns them
into the direction of travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from concic.core.jit import kernel
from concic.dynamics import tyres as tl

# Columns of the per-wheel integer table (built by concic.plants.mujoco.plant).
I_WHEEL_BODY, I_CARRIER_BODY, I_SPIN_DOF, I_TOUCH_ADR, I_ACTUATOR, I_ROOT_BODY = range(6)
N_ICOLS = 6
# Columns of the per-wheel float table.
(
    F_RADIUS,
    F_C_LAT,
    F_C_LONG,
    F_SPIN_INERTIA,
    F_M_LAT,
    F_LOAD_FLOOR,
    F_TORQUE_LIMIT,
    F_NOMINAL_LOAD,
) = range(8)
N_FCOLS = 8
# Columns of the per-wheel output table (what the plant reports and logs).
O_LOAD, O_SLIP, O_FY, O_FX, O_FROLL, O_SPIN = range(6)
N_OCOLS = 6


@dataclass(frozen=True)
class TyreModel:
    """Tyre-model options shared by every wheel (defaults as concic.dynamics.nonlinear)."""

    slip_speed_floor_mps: float = 0.05  # v_floor in the slip-angle denominator
    longitudinal_slip_speed_mps: float = 0.1  # v_eps of the longitudinal slip
    longitudinal_stiffness_ratio: float = 1.0  # C_x / C of the same wheel
    rolling_speed_scale_mps: float = 0.01  # v_roll of the smooth sign of F_R
    saturate: bool = False  # |(F_x, F_y)| <= mu N
    load_floor_fraction: float = 0.005  # load_floor_n = this * vehicle weight

    def scalars(
        self, rolling_resistance: float, mu: float, dt_s: float, vehicle=None
    ) -> np.ndarray:
        """The kernel's scalar table (see ``S_*``); ``vehicle`` gives the tyre law (linear)."""
        law = [float(tl.LINEAR), 1.3, 0.0, 1.0, 1.0, 1.0]
        if vehicle is not None:
            law = [
                float(tl.model_code(vehicle.tyre_model)),
                vehicle.tyre_pacejka_shape,
                vehicle.tyre_pacejka_curvature,
                vehicle.tyre_peak_load_exponent,
                vehicle.tyre_stiffness_load_exponent,
                vehicle.tyre_longitudinal_peak_ratio,
            ]
        return np.array(
            [
                rolling_resistance,
                self.slip_speed_floor_mps,
                self.longitudinal_slip_speed_mps,
                self.rolling_speed_scale_mps,
                mu,
                1.0 if self.saturate else 0.0,
                dt_s,
                *law,
            ]
        )


(
    S_FR,
    S_VFLOOR,
    S_VEPS,
    S_VROLL,
    S_MU,
    S_SATURATE,
    S_DT,
    S_MODEL,
    S_SHAPE,
    S_CURVATURE,
    S_PEAK_EXP,
    S_STIFF_EXP,
    S_LONG_RATIO,
) = range(13)


@kernel(inline="always")
def wheel_force(
    v_h, v_l, spin, load, torque, radius, c_lat, c_long, j_spin, m_lat, load_floor, s, n0=0.0
):
    """Forces of one tyre in its wheel frame: (F_x, F_y, F_R, beta).

    v_h, v_l: contact-point velocity of the (non-spinning) wheel frame along
    the rolling direction and across it; spin: wheel spin rate relative to
    its carrier; load: normal load N; torque: drive torque on the spin axis;
    n0: the wheel's nominal (static) load of the load-sensitive laws.
    F_x, F_y act at the contact point; F_R (signed, along h) at the centre.
    """
    dt = s[S_DT]
    beta = -math.atan(v_l / max(abs(v_h), s[S_VFLOOR]))
    if load <= 0.0:
        return 0.0, 0.0, 0.0, beta
    contact = min(1.0, load / load_floor)
    model = int(s[S_MODEL])
    peak = 0.0
    if model == tl.LINEAR:
        fy = c_lat * beta
    else:
        fy, peak = tl.lateral_force(
            model,
            beta,
            c_lat,
            s[S_MU],
            load,
            n0,
            s[S_SHAPE],
            s[S_CURVATURE],
            s[S_PEAK_EXP],
            s[S_STIFF_EXP],
        )
    cap = m_lat * abs(v_l) / dt
    if abs(fy) > cap:
        fy = math.copysign(cap, fy)
    k = c_long / math.sqrt(v_h * v_h + s[S_VEPS] * s[S_VEPS])
    slip = spin * radius - v_h
    fx = k * (slip + dt * radius * torque / j_spin) / (1.0 + k * dt * radius * radius / j_spin)
    fx *= contact
    fy *= contact
    if model != tl.LINEAR:
        fx, fy = tl.friction_ellipse(fx, fy, s[S_LONG_RATIO] * peak, peak)
    elif s[S_SATURATE] > 0.0:
        limit = s[S_MU] * load
        mag = math.sqrt(fx * fx + fy * fy)
        if mag > limit:
            fx *= limit / mag
            fy *= limit / mag
    f_roll = -s[S_FR] * load * math.tanh(v_h / s[S_VROLL])
    return fx, fy, f_roll, beta


@kernel(aot="f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[::1], f8[:, ::1]")
def wheel_forces(v_h, v_l, spin, load, torque, ftab, s, out):
    """``wheel_force`` over arrays of wheels; out[:, :4] = F_x, F_y, F_R, beta."""
    for i in range(v_h.shape[0]):
        fx, fy, fr, beta = wheel_force(
            v_h[i],
            v_l[i],
            spin[i],
            load[i],
            torque[i],
            ftab[i, F_RADIUS],
            ftab[i, F_C_LAT],
            ftab[i, F_C_LONG],
            ftab[i, F_SPIN_INERTIA],
            ftab[i, F_M_LAT],
            ftab[i, F_LOAD_FLOOR],
            s,
            ftab[i, F_NOMINAL_LOAD],
        )
        out[i, 0] = fx
        out[i, 1] = fy
        out[i, 2] = fr
        out[i, 3] = beta


@kernel
def apply_tyre_forces(
    itab, ftab, s, xipos, xmat, cvel, subtree_com, qvel, ctrl, sensordata, xfrc, wout
):
    """Gather each wheel's state from MjData arrays, evaluate, write ``xfrc_applied``.

    Reads positions and velocities computed by ``mj_step1`` (xipos, xmat,
    cvel, subtree_com), the touch sensors of the previous ``mj_step2`` (the
    normal load lags one step) and the drive actuators' ``ctrl``.
    """
    for i in range(itab.shape[0]):
        wb = itab[i, I_WHEEL_BODY]
        cb = itab[i, I_CARRIER_BODY]
        root = itab[i, I_ROOT_BODY]
        r = ftab[i, F_RADIUS]
        # spin axis a: the wheel body's y axis (unchanged by spin); xmat is row-major
        ax = xmat[wb, 1]
        ay = xmat[wb, 4]
        az = xmat[wb, 7]
        # rolling direction h = a x z, horizontal
        hx = ay
        hy = -ax
        hn = math.sqrt(hx * hx + hy * hy)
        if hn < 1e-9:  # wheel lying flat: no rolling direction
            for j in range(6):
                xfrc[wb, j] = 0.0
            for j in range(N_OCOLS):
                wout[i, j] = 0.0
            continue
        hx /= hn
        hy /= hn
        lx = -hy  # l = z x h
        ly = hx
        # lowest point of the rim: centre - r * (z projected into the wheel plane)
        dx = -az * ax
        dy = -az * ay
        dz = 1.0 - az * az
        dn = math.sqrt(dx * dx + dy * dy + dz * dz)
        cx = xipos[wb, 0]
        cy = xipos[wb, 1]
        cz = xipos[wb, 2]
        px = cx - r * dx / dn
        py = cy - r * dy / dn
        pz = cz - r * dz / dn
        # contact-point velocity of the carrier (non-spinning) frame: cvel is [ang, lin] at
        # the subtree centre of mass of the root body
        ox = px - subtree_com[root, 0]
        oy = py - subtree_com[root, 1]
        oz = pz - subtree_com[root, 2]
        wx = cvel[cb, 0]
        wy = cvel[cb, 1]
        wz = cvel[cb, 2]
        vx = cvel[cb, 3] + wy * oz - wz * oy
        vy = cvel[cb, 4] + wz * ox - wx * oz
        v_h = vx * hx + vy * hy
        v_l = vx * lx + vy * ly
        spin = qvel[itab[i, I_SPIN_DOF]]
        load = max(sensordata[itab[i, I_TOUCH_ADR]], 0.0)
        act = itab[i, I_ACTUATOR]
        torque = 0.0
        if act >= 0:
            lim = ftab[i, F_TORQUE_LIMIT]
            torque = min(max(ctrl[act], -lim), lim)
        fx, fy, fr, beta = wheel_force(
            v_h,
            v_l,
            spin,
            load,
            torque,
            r,
            ftab[i, F_C_LAT],
            ftab[i, F_C_LONG],
            ftab[i, F_SPIN_INERTIA],
            ftab[i, F_M_LAT],
            ftab[i, F_LOAD_FLOOR],
            s,
            ftab[i, F_NOMINAL_LOAD],
        )
        # tyre force at the contact point, rolling resistance at the centre
        tfx = fx * hx + fy * lx
        tfy = fx * hy + fy * ly
        xfrc[wb, 0] = tfx + fr * hx
        xfrc[wb, 1] = tfy + fr * hy
        xfrc[wb, 2] = 0.0
        rx = px - cx
        ry = py - cy
        rz = pz - cz
        xfrc[wb, 3] = -rz * tfy
        xfrc[wb, 4] = rz * tfx
        xfrc[wb, 5] = rx * tfy - ry * tfx
        wout[i, O_LOAD] = load
        wout[i, O_SLIP] = beta
        wout[i, O_FY] = fy
        wout[i, O_FX] = fx
        wout[i, O_FROLL] = fr
        wout[i, O_SPIN] = spin
