"""The MuJoCo vehicle behind the ``concic.core.types.Plant`` protocol.

One ``step(command, n_steps)`` runs a compiled loop (numba calling
``mj_step1`` / ``mj_step2`` of the very ``libmujoco`` the Python bindings
use, through their addresses passed in as integers, so that the loop is
cached on disk like the other kernels, ``concic.core.jit``): per physics
step, ``mj_step1`` (positions, velocities), the speed loop and the tyre
kernel (``concic.plants.mujoco.tyres``) writing ``xfrc_applied``, then
``mj_step2`` (actuation, constraints, integration), then the checks and the
signal row. No process-global ``mjcb_*`` callback is installed, so other
MuJoCo users in the process (viewer, batch, rollout) are unaffected. The
library is found next to the bindings under each platform's file name
(``libmujoco_candidates``); where it cannot be loaded, the same kernels run
between ``mujoco.mj_step1`` and ``mujoco.mj_step2`` in a Python loop, giving
the same numbers. MuJoCo warnings are read from ``data.warning.number``, the
bindings' live view of the counters.

Commands, as in ``concic.plants.analytic.plant``:

* ``SteerCommand``: steering angles clipped to +/- ``max_steer_rad`` go to
  position actuators behind MuJoCo's exact first-order filter with the
  vehicle's ``steer_lag_s`` (the steering servo adds about 2 ms); an axle the
  layout does not steer ignores its command. ``speed_mps`` feeds a PI speed
  loop on V_u (rolling-resistance feed-forward, force limited to mu M g,
  shared equally by the driven wheels as drive torque); ``drive_torque_nm``
  gives one torque per driven wheel (``Vehicle.wheels()`` order).
* ``WheelSpeedCommand`` (diffdrive): a PI loop per drive wheel on its spin rate.

Signals: pose, V_u, V_w (the base origin, i.e. the CG at zero roll, in the
yaw frame), Omega, roll (the roll hinge angle), steer angles (joint angles),
lateral acceleration (IMU accelerometer, W axis); per wheel (all contacts,
``Vehicle.wheels()`` order) spin rate, normal load, slip angle and lateral
tyre force of that step.

Errors: a MuJoCo warning raised during the step (e.g. ``mjWARN_BADQACC``,
after which MuJoCo resets the data), a non-finite state, a body speed beyond
``100 * max_speed_mps``, a roll beyond 90 degrees or a base tilted more than
60 degrees from upright (tipped over) raise
``SimulationError`` with the time of the failing step and the reason.
"""

from __future__ import annotations

import ctypes
import logging
import math
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from concic.core import jit
from concic.core.errors import InputError, SimulationError
from concic.core.jit import JIT_ENABLED, kernel
from concic.core.types import (
    BODY_SIGNALS,
    Command,
    Pose2D,
    SteerCommand,
    VehicleState,
    WheelSpeedCommand,
    make_vehicle_state,
    signal_names,
)
from concic.dynamics import tyres as tl
from concic.plants.commands import drive_torques
from concic.plants.mujoco import tyres as ty
from concic.plants.mujoco.model import compile_model, max_drive_torque_nm
from concic.plants.step_arguments import check_n_steps, check_signal_rows
from concic.vehicles import Axle, Layout, Vehicle


def libmujoco_candidates(folder: Path, version: str, platform: str) -> list[Path]:
    """The shared MuJoCo library files next to the bindings, most specific first.

    Linux wheels ship ``libmujoco.so.<version>``, macOS ones ``libmujoco.<version>.dylib``
    (or an unversioned ``libmujoco.dylib``), Windows ones ``mujoco.dll``.
    """
    if platform.startswith("win"):
        patterns = ["mujoco.dll", "mujoco*.dll"]
    elif platform == "darwin":
        patterns = [f"libmujoco.{version}.dylib", "libmujoco.dylib", "libmujoco*.dylib"]
    else:
        patterns = [f"libmujoco.so.{version}", "libmujoco.so", "libmujoco.so*"]
    found: list[Path] = []
    for pattern in patterns:
        for candidate in sorted(folder.glob(pattern)):
            if candidate not in found:
                found.append(candidate)
    return found


def _libmujoco() -> ctypes.CDLL | None:
    """The libmujoco the bindings loaded (same file, so dlopen returns the same instance).

    None when it cannot be found or loaded: the plant then steps in Python.
    """
    here = Path(mujoco.__file__).parent
    for candidate in libmujoco_candidates(here, mujoco.__version__, sys.platform):
        try:
            return ctypes.CDLL(str(candidate))
        except OSError:
            continue
    return None


def _function_address(lib: ctypes.CDLL | None, name: str) -> int:
    """The address of ``void name(const mjModel *, mjData *)`` in ``lib`` (0 without it)."""
    if lib is None:
        return 0
    return ctypes.cast(getattr(lib, name), ctypes.c_void_p).value or 0


_LIB = _libmujoco()
# passed to the compiled loop as arguments, never read as globals: numba would freeze a
# global's value into the cached machine code, and the library loads elsewhere in each process
MJ_STEP1_ADDRESS = _function_address(_LIB, "mj_step1")
MJ_STEP2_ADDRESS = _function_address(_LIB, "mj_step2")
COMPILED_LOOP_AVAILABLE = JIT_ENABLED and MJ_STEP1_ADDRESS != 0 and MJ_STEP2_ADDRESS != 0

# MuJoCo's own warning handler prints to stdout and appends to MUJOCO_LOG.TXT in the working
# folder (it would corrupt `concic run --json` and litter a user's folder); the plant reports
# every warning itself as a SimulationError. Routed to logging instead, as dm-control's handler
# did while the plant was built on dm-control's Physics.
_LOG = logging.getLogger(__name__)


def _log_mujoco_warning(message: str) -> None:
    _LOG.warning("MuJoCo: %s", message)


mujoco.set_mju_user_warning(_log_mujoco_warning)

WARNING_NAMES = tuple(k for k in mujoco.mjtWarning.__members__ if k != "mjNWARNING")

# Integer table of body addresses (B_*), control table (C_*), loop state (Z_*).
(
    B_BASE,
    B_QPOS_FREE,
    B_QVEL_FREE,
    B_ROLL_Q,
    B_ROLL_V,
    B_FSTEER_Q,
    B_RSTEER_Q,
    B_ACCEL,
    B_TYRES,
) = range(9)
N_B = 9
(
    C_MODE,
    C_SPEED_REF,
    C_KP,
    C_KI,
    C_FF,
    C_FLIMIT,
    C_MASS,
    C_DIST_FY,
    C_DIST_MZ,
    C_WREF_L,
    C_WREF_R,
    C_WKP,
    C_WKI,
    C_SPEED_MAX,
) = range(14)
N_C = 14
MODE_SPEED, MODE_TORQUE, MODE_WHEEL_SPEED, MODE_FREE = range(4)
Z_INT_SPEED, Z_INT_WL, Z_INT_WR = range(3)
N_Z = 3
STATUS_OK, STATUS_WARNING, STATUS_NONFINITE, STATUS_SPEED, STATUS_ROLL, STATUS_TIPPED = range(6)
TIP_COS = 0.5  # base z axis more than 60 degrees from vertical: the vehicle tipped over
N_BODY_SIGNALS = len(BODY_SIGNALS)  # _body_signals writes them in this order


@kernel(aot="i8[::1], f8[::1], f8[::1], f8[::1], f8[::1]")
def _body_signals(btab, qpos, qvel, sensordata, row):
    """The BODY_SIGNALS of the state after ``mj_step2`` (from qpos/qvel, not the stale xpos)."""
    a = btab[B_QPOS_FREE]
    v = btab[B_QVEL_FREE]
    qw, qx, qy, qz = qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r10 = 2.0 * (qx * qy + qw * qz)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    yaw = math.atan2(r10, r00)
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = qvel[v], qvel[v + 1]
    row[0] = qpos[a]
    row[1] = qpos[a + 1]
    row[2] = yaw
    row[3] = vx * c + vy * s
    row[4] = -vx * s + vy * c
    row[5] = r20 * qvel[v + 3] + r21 * qvel[v + 4] + r22 * qvel[v + 5]
    row[6] = qpos[btab[B_ROLL_Q]]
    row[7] = qvel[btab[B_ROLL_V]]
    row[8] = qpos[btab[B_FSTEER_Q]] if btab[B_FSTEER_Q] >= 0 else 0.0
    row[9] = qpos[btab[B_RSTEER_Q]] if btab[B_RSTEER_Q] >= 0 else 0.0
    row[10] = sensordata[btab[B_ACCEL] + 1]


@kernel
def _controls(itab, ftab, btab, ctl, z, qpos, qvel, ctrl, dt):
    """Speed loop (PI on V_u) or wheel-speed loops writing the drive actuators' ctrl."""
    mode = int(ctl[C_MODE])
    if mode == MODE_SPEED:
        a = btab[B_QPOS_FREE]
        v = btab[B_QVEL_FREE]
        qw, qz = qpos[a + 3], qpos[a + 6]
        qx, qy = qpos[a + 4], qpos[a + 5]
        yaw = math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))
        v_u = qvel[v] * math.cos(yaw) + qvel[v + 1] * math.sin(yaw)
        err = ctl[C_SPEED_REF] - v_u
        raw = ctl[C_FF] + ctl[C_MASS] * (ctl[C_KP] * err + ctl[C_KI] * z[Z_INT_SPEED])
        lim = ctl[C_FLIMIT]
        if raw > lim:
            force = lim
            z[Z_INT_SPEED] += min(err, 0.0) * dt
        elif raw < -lim:
            force = -lim
            z[Z_INT_SPEED] += max(err, 0.0) * dt
        else:
            force = raw
            z[Z_INT_SPEED] += err * dt
        n_driven = 0
        for i in range(itab.shape[0]):
            if itab[i, ty.I_ACTUATOR] >= 0:
                n_driven += 1
        for i in range(itab.shape[0]):
            act = itab[i, ty.I_ACTUATOR]
            if act >= 0:
                ctrl[act] = force / n_driven * ftab[i, ty.F_RADIUS]
    elif mode == MODE_WHEEL_SPEED:
        k = 0
        for i in range(itab.shape[0]):
            act = itab[i, ty.I_ACTUATOR]
            if act < 0:
                continue
            ref = ctl[C_WREF_L] if k == 0 else ctl[C_WREF_R]
            err = ref - qvel[itab[i, ty.I_SPIN_DOF]]
            zi = Z_INT_WL + k
            lim = ftab[i, ty.F_TORQUE_LIMIT]
            raw = ctl[C_WKP] * err + ctl[C_WKI] * z[zi]
            if raw > lim:
                ctrl[act] = lim
                z[zi] += min(err, 0.0) * dt
            elif raw < -lim:
                ctrl[act] = -lim
                z[zi] += max(err, 0.0) * dt
            else:
                ctrl[act] = raw
                z[zi] += err * dt
            k += 1


@kernel
def _disturbance(btab, ctl, qpos, xpos, xipos, xfrc):
    """Body-frame lateral force at the CG (the base origin) and yaw moment, on the base."""
    b = btab[B_BASE]
    a = btab[B_QPOS_FREE]
    qw, qz = qpos[a + 3], qpos[a + 6]
    qx, qy = qpos[a + 4], qpos[a + 5]
    yaw = math.atan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))
    fy = ctl[C_DIST_FY]
    fx_w = -fy * math.sin(yaw)
    fy_w = fy * math.cos(yaw)
    # xfrc acts at the base's own centre of mass; shift the force to the base origin
    rx = xpos[b, 0] - xipos[b, 0]
    ry = xpos[b, 1] - xipos[b, 1]
    rz = xpos[b, 2] - xipos[b, 2]
    xfrc[b, 0] = fx_w
    xfrc[b, 1] = fy_w
    xfrc[b, 2] = 0.0
    xfrc[b, 3] = -rz * fy_w
    xfrc[b, 4] = rz * fx_w
    xfrc[b, 5] = rx * fy_w - ry * fx_w + ctl[C_DIST_MZ]


@kernel(
    aot=(
        "i8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8[::1], f8[::1], f8[::1], f8[::1], "
        "f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
        "f8[:, ::1], f8[:, ::1]"
    )
)
def _before_step2(
    itab,
    ftab,
    s,
    btab,
    ctl,
    z,
    qpos,
    qvel,
    ctrl,
    sensordata,
    xpos,
    xipos,
    xmat,
    cvel,
    subtree_com,
    xfrc,
    wout,
):
    """Between ``mj_step1`` and ``mj_step2``: the speed loop, the tyre forces, the disturbance."""
    _controls(itab, ftab, btab, ctl, z, qpos, qvel, ctrl, s[ty.S_DT])
    if btab[B_TYRES] != 0:
        ty.apply_tyre_forces(
            itab, ftab, s, xipos, xmat, cvel, subtree_com, qvel, ctrl, sensordata, xfrc, wout
        )
    _disturbance(btab, ctl, qpos, xpos, xipos, xfrc)


@kernel(
    aot=(
        "i8, i8[:, ::1], i8[::1], f8[::1], f8[::1], f8[::1], f8[::1], i4[:], i4[::1], "
        "f8[:, ::1], f8[::1], f8[:, :], b1"
    )
)
def _after_step2(
    k, itab, btab, ctl, qpos, qvel, sensordata, warn, warn0, wout, row, out, write_out
):
    """After ``mj_step2``: warnings, checks and the signal row k; returns the status."""
    for j in range(warn.shape[0]):
        if warn[j] != warn0[j]:
            return STATUS_WARNING + 10 * j
    for j in range(qvel.shape[0]):
        if not math.isfinite(qvel[j]):
            return STATUS_NONFINITE
    for j in range(qpos.shape[0]):
        if not math.isfinite(qpos[j]):
            return STATUS_NONFINITE
    _body_signals(btab, qpos, qvel, sensordata, row)
    if math.hypot(row[3], row[4]) > ctl[C_SPEED_MAX]:
        return STATUS_SPEED
    if abs(row[6]) > 0.5 * math.pi:
        return STATUS_ROLL
    a = btab[B_QPOS_FREE]
    qx, qy = qpos[a + 4], qpos[a + 5]
    if 1.0 - 2.0 * (qx * qx + qy * qy) < TIP_COS:
        return STATUS_TIPPED
    if write_out:
        nw = itab.shape[0]
        for j in range(N_BODY_SIGNALS):
            out[k, j] = row[j]
        base = N_BODY_SIGNALS
        for i in range(nw):
            out[k, base + i] = qvel[itab[i, ty.I_SPIN_DOF]]
            out[k, base + nw + i] = wout[i, ty.O_LOAD]
            out[k, base + 2 * nw + i] = wout[i, ty.O_SLIP]
            out[k, base + 3 * nw + i] = wout[i, ty.O_FY]
    return STATUS_OK


def _run_python(n_steps, model, data, tables, views, warn, wout, out, write_out):
    """The loop in Python (mj_step1, the numba kernels, mj_step2): where libmujoco cannot
    be loaded through ctypes. The same kernels in the same order give the same numbers."""
    itab, ftab, s, btab, ctl, z = tables
    qpos, qvel, ctrl, sensordata, xpos, xipos, xmat, cvel, subtree_com, xfrc = views
    warn0 = warn.copy()
    row = np.empty(N_BODY_SIGNALS)
    for k in range(n_steps):
        mujoco.mj_step1(model, data)
        _before_step2(
            itab,
            ftab,
            s,
            btab,
            ctl,
            z,
            qpos,
            qvel,
            ctrl,
            sensordata,
            xpos,
            xipos,
            xmat,
            cvel,
            subtree_com,
            xfrc,
            wout,
        )
        mujoco.mj_step2(model, data)
        status = _after_step2(
            k, itab, btab, ctl, qpos, qvel, sensordata, warn, warn0, wout, row, out, write_out
        )
        if status != STATUS_OK:
            return k, status
    return n_steps, STATUS_OK


# Cached on disk like the kernels it calls: mj_step1 / mj_step2 are called through their
# addresses (call_void_pp), passed in as integers, as are the model and data pointers.
@kernel(
    aot=(
        "i8, i8, i8, i8, i8, i8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8[::1], f8[::1], "
        "f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, "
        "::1], f8[:, ::1], f8[:, ::1], i4[:], f8[:, ::1], f8[:, :], b1"
    )
)
def run_steps(
    n_steps,
    step1_address,
    step2_address,
    model_ptr,
    data_ptr,
    itab,
    ftab,
    s,
    btab,
    ctl,
    z,
    qpos,
    qvel,
    ctrl,
    sensordata,
    xpos,
    xipos,
    xmat,
    cvel,
    subtree_com,
    xfrc,
    warn,
    wout,
    out,
    write_out,
):
    """``n_steps`` physics steps; returns (steps done, status) and fills ``out`` rows."""
    warn0 = warn.copy()
    row = np.empty(N_BODY_SIGNALS)
    for k in range(n_steps):
        jit.call_void_pp(step1_address, model_ptr, data_ptr)
        _before_step2(
            itab,
            ftab,
            s,
            btab,
            ctl,
            z,
            qpos,
            qvel,
            ctrl,
            sensordata,
            xpos,
            xipos,
            xmat,
            cvel,
            subtree_com,
            xfrc,
            wout,
        )
        jit.call_void_pp(step2_address, model_ptr, data_ptr)
        status = _after_step2(
            k, itab, btab, ctl, qpos, qvel, sensordata, warn, warn0, wout, row, out, write_out
        )
        if status != STATUS_OK:
            return k, status
    return n_steps, STATUS_OK


@kernel(aot="f8[::1], f8[::1], i8[::1], i8[::1], f8, b1, f8, f8, f8")
def apply_steer_speed(ctrl, ctl, front_act, rear_act, limit, tyre_forces, front, rear, speed):
    """A steer angle per axle (clipped to the limit) and a speed reference, as
    ``MujocoPlant._set_command`` sets them for a ``SteerCommand`` without torques (the
    compiled closed loop's commands, ``concic.run.compiled_loop``)."""
    front = min(max(front, -limit), limit)
    for j in range(front_act.shape[0]):
        ctrl[front_act[j]] = front
    rear = min(max(rear, -limit), limit)
    for j in range(rear_act.shape[0]):
        ctrl[rear_act[j]] = rear
    ctl[C_SPEED_REF] = speed
    if tyre_forces:
        ctl[C_MODE] = MODE_SPEED


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


class MujocoPlant:
    """CONCIC III (or the tricycle / diffdrive / car layout) simulated in MuJoCo with tyre forces.

    Options: ``tyre`` (``TyreModel``: saturation, low-speed floors),
    ``tyre_forces=False`` (frictionless and no tyre forces: the bare model, for
    benchmarks), ``steer_lag=False`` (no steering filter),
    ``speed_loop_bandwidth_radps`` (4, as the analytical plants),
    ``wheel_speed_bandwidth_radps`` (diffdrive wheel loops, 20),
    ``compiled_loop`` (default: where libmujoco loads; False steps in Python with
    the same kernels and the same numbers, slower).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        physics_dt_s: float = 0.001,
        *,
        tyre: ty.TyreModel | None = None,
        tyre_forces: bool = True,
        steer_lag: bool = True,
        speed_loop_bandwidth_radps: float = 4.0,
        wheel_speed_bandwidth_radps: float = 20.0,
        compiled_loop: bool | None = None,
    ) -> None:
        # None: the compiled loop where libmujoco loads through ctypes, else the Python one
        self.compiled_loop = COMPILED_LOOP_AVAILABLE if compiled_loop is None else compiled_loop
        if self.compiled_loop and not COMPILED_LOOP_AVAILABLE:
            raise InputError(
                "plant",
                "compiled_loop",
                "libmujoco cannot be loaded here: use compiled_loop = false",
            )
        for name, value in (
            ("speed_loop_bandwidth_radps", speed_loop_bandwidth_radps),
            ("wheel_speed_bandwidth_radps", wheel_speed_bandwidth_radps),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError("plant", name, f"must be a finite number > 0, got {value!r}")
        self.vehicle = vehicle
        self.tyre = tyre or ty.TyreModel()
        sim_vehicle = vehicle if steer_lag else vehicle.replace(steer_lag_s=0.0)
        model, self.designs = compile_model(sim_vehicle, physics_dt_s)
        self._dt = float(physics_dt_s)
        # the plain bindings: dm-control (PyMJCF) is only needed to re-compose the MJCF files
        self.model: mujoco.MjModel = model
        self.data = mujoco.MjData(model)
        self._wheel_names = tuple(w.name for w in vehicle.wheels())
        self._signal_names = signal_names(self._wheel_names)
        self._build_tables(tyre_forces, speed_loop_bandwidth_radps, wheel_speed_bandwidth_radps)
        self._wout = np.zeros((len(self._wheel_names), ty.N_OCOLS))
        self._empty_out = np.zeros((1, len(self._signal_names)))
        self._row = np.empty(N_BODY_SIGNALS)
        self._spin_dofs = self._itab[:, ty.I_SPIN_DOF].copy()
        self._steps = 0
        self._bind_loop()
        self.reset(Pose2D(), 0.0)

    def _bind_loop(self) -> None:
        """What every step hands the step loop: live views of this plant's mjData and its
        address, and the loop with its fixed arguments checked once (jit.trusted); step()
        checks the one that changes, out."""
        # live views of mjData's warning counters (the bindings' strided arrays)
        self._warn = self.data.warning.number
        self._warn_info = self.data.warning.lastinfo
        self._python_args, self._run_args = self._loop_arguments()
        fixed = self._run_args
        self._run_fn = jit.trusted(run_steps, 1, *fixed, self._empty_out, False) if fixed else None

    # A copy or pickle gets its own mjData: the views, the addresses and the bound loop are
    # the original's, so they are bound again (a prebuilt loop function does not pickle).
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        for name in ("_warn", "_warn_info", "_python_args", "_run_args", "_run_fn"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_loop()

    def _loop_arguments(self) -> tuple[tuple, tuple]:
        """What every step hands the Python step loop and the compiled one (empty where it
        is not available), gathered once: the tables and the live views of mjData (the
        bindings build a new view object on every attribute read)."""
        d = self.data
        views = (
            d.qpos,
            d.qvel,
            d.ctrl,
            d.sensordata,
            d.xpos,
            d.xipos,
            d.xmat,
            d.cvel,
            d.subtree_com,
            d.xfrc_applied,
        )
        tables = (self._itab, self._ftab, self._scalars, self._btab, self._ctl, self._z)
        if not COMPILED_LOOP_AVAILABLE:
            return (tables, views), ()
        addresses = (MJ_STEP1_ADDRESS, MJ_STEP2_ADDRESS, self.model._address, d._address)
        return (tables, views), (*addresses, *tables, *views, self._warn, self._wout)

    # --- set-up ----------------------------------------------------------------
    def _build_tables(self, tyre_forces: bool, speed_bw: float, wheel_bw: float) -> None:
        v, m = self.vehicle, self.model
        n = len(self.designs)
        itab = np.zeros((n, ty.N_ICOLS), dtype=np.int64)
        ftab = np.zeros((n, ty.N_FCOLS))
        m_total = v.mass_kg
        t_max = max_drive_torque_nm(v)
        nominal = tl.nominal_loads_n(v)
        for i, wd in enumerate(self.designs):
            p, w = wd.parts, wd.spec
            wb = m.body(p.wheel_body).id
            dof = int(m.joint(p.spin_joint).dofadr[0])
            itab[i] = (
                wb,
                m.body(p.carrier_body).id,
                dof,
                int(m.sensor(p.load_sensor).adr[0]),
                m.actuator(p.spin_joint).id if w.driven else -1,
                int(m.body_rootid[wb]),
            )
            j_spin = float(m.body_inertia[wb][1] + m.dof_armature[dof])
            rho2 = wd.contact_x_m**2 + wd.contact_y_m**2
            inv_m = 1.0 / m_total + rho2 / v.yaw_inertia_kgm2
            if w.caster and v.caster_trail_m > 0:
                inv_m += v.caster_trail_m**2 / wd.swivel_inertia_kgm2
            ftab[i] = (
                w.radius_m,
                w.cornering_stiffness_n_per_rad,
                self.tyre.longitudinal_stiffness_ratio * w.cornering_stiffness_n_per_rad,
                j_spin,
                0.5 / inv_m,
                self.tyre.load_floor_fraction * v.weight_n,
                t_max if w.driven else 0.0,
                nominal[i],
            )
        self._itab, self._ftab = itab, ftab
        self._scalars = self.tyre.scalars(
            v.rolling_resistance, v.tyre_friction_coefficient, self._dt, v
        )

        def qadr(joint: str | None) -> int:
            return int(m.joint(joint).qposadr[0]) if joint else -1

        steer = {
            wd.spec.steered: wd.parts.steer_joint for wd in self.designs if wd.parts.steer_joint
        }
        btab = np.zeros(N_B, dtype=np.int64)
        btab[B_BASE] = m.body("base").id
        btab[B_QPOS_FREE] = qadr("base")
        btab[B_QVEL_FREE] = int(m.joint("base").dofadr[0])
        btab[B_ROLL_Q] = qadr("roll")
        btab[B_ROLL_V] = int(m.joint("roll").dofadr[0])
        btab[B_FSTEER_Q] = qadr(steer.get(Axle.FRONT))
        btab[B_RSTEER_Q] = qadr(steer.get(Axle.REAR))
        btab[B_ACCEL] = int(m.sensor("imu_accel").adr[0])
        btab[B_TYRES] = 1 if tyre_forces else 0
        self._btab = btab
        # every steering actuator of an axle (the car's two front units) follows its command
        self._steer_act: dict[Axle, list[int]] = {}
        for wd in self.designs:
            if wd.parts.steer_joint and wd.spec.steered is not None:
                actuator = m.actuator(wd.parts.steer_joint).id
                self._steer_act.setdefault(wd.spec.steered, []).append(actuator)
        self._front_act = tuple(self._steer_act.get(Axle.FRONT, ()))
        self._rear_act = tuple(self._steer_act.get(Axle.REAR, ()))
        # the same, as the compiled closed loop's kernels take them (steer_block)
        self._act_arrays = tuple(
            np.array(a, dtype=np.int64) for a in (self._front_act, self._rear_act)
        )
        self._driven = [i for i, wd in enumerate(self.designs) if wd.spec.driven]
        self._driven_names = tuple(self._wheel_names[i] for i in self._driven)
        ctl = np.zeros(N_C)
        ctl[C_KP] = 2.0 * speed_bw
        ctl[C_KI] = speed_bw**2
        ctl[C_FF] = v.rolling_resistance * v.weight_n
        ctl[C_FLIMIT] = v.tyre_friction_coefficient * v.weight_n
        ctl[C_MASS] = v.mass_kg
        # wheel loop: the inertia a drive wheel sees is about J + (M/2) r^2 (half the vehicle)
        j_seen = v.wheel_inertia_kgm2 + 0.5 * v.mass_kg * v.wheel_radius_m**2
        ctl[C_WKP] = 2.0 * wheel_bw * j_seen
        ctl[C_WKI] = wheel_bw**2 * j_seen
        ctl[C_SPEED_MAX] = 100.0 * v.max_speed_mps
        if not tyre_forces:
            ctl[C_MODE] = MODE_FREE
        self._ctl = ctl
        self._z = np.zeros(N_Z)
        self._tyre_forces = tyre_forces
        if not tyre_forces:
            # the bare model: nothing but the normal contact and the actuators
            self._scalars[ty.S_FR] = 0.0

    # --- Plant protocol ----------------------------------------------------------
    @property
    def physics_dt_s(self) -> float:
        return self._dt

    @property
    def wheel_names(self) -> tuple[str, ...]:
        return self._wheel_names

    @property
    def signal_names(self) -> tuple[str, ...]:
        return self._signal_names

    @property
    def time_s(self) -> float:
        return self._steps * self._dt

    def set_disturbance(self, lateral_force_n: float = 0.0, yaw_moment_nm: float = 0.0) -> None:
        self._ctl[C_DIST_FY] = float(lateral_force_n)
        self._ctl[C_DIST_MZ] = float(yaw_moment_nm)

    def reset(self, pose: Pose2D, speed_mps: float) -> VehicleState:
        """Settled ``home`` posture at ``pose``, rolling at ``speed_mps`` along its heading."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        speed = float(speed_mps)
        base = d.joint("base")
        base.qpos[0:2] = pose.x_m, pose.y_m
        # turn the settled posture (it keeps its static pitch and roll) to the pose's heading
        settled = base.qpos[3:7].copy()
        turned = np.zeros(4)
        mujoco.mju_mulQuat(turned, _yaw_quat(pose.yaw_rad), settled)
        base.qpos[3:7] = turned
        base.qvel[0:2] = speed * math.cos(pose.yaw_rad), speed * math.sin(pose.yaw_rad)
        for wd in self.designs:
            d.joint(wd.parts.spin_joint).qvel[0] = speed / wd.spec.radius_m
        d.ctrl[:] = 0.0
        d.act[:] = 0.0
        d.xfrc_applied[:] = 0.0
        self._z[:] = 0.0
        self._steps = 0
        if self._tyre_forces:
            if self.vehicle.layout is Layout.DIFFDRIVE:
                self._ctl[C_MODE] = MODE_WHEEL_SPEED
                w = speed / self.vehicle.wheel_radius_m
                self._ctl[C_WREF_L] = self._ctl[C_WREF_R] = w
            else:
                self._ctl[C_MODE] = MODE_SPEED
                self._ctl[C_SPEED_REF] = speed
        mujoco.mj_forward(m, d)
        self._wout[:] = 0.0
        self._wout[:, ty.O_LOAD] = [d.sensordata[i] for i in self._itab[:, ty.I_TOUCH_ADR]]
        return self._state()

    def step(
        self, command: Command, n_steps: int = 1, out: np.ndarray | None = None
    ) -> VehicleState:
        check_n_steps(n_steps)
        self._set_command(command)
        write = out is not None
        if write:
            check_signal_rows(out)
        if write and out.shape != (n_steps, len(self._signal_names)):
            raise InputError(
                "plant",
                "out",
                f"must have shape ({n_steps}, {len(self._signal_names)}), got {out.shape}",
            )
        t0 = self.time_s
        target = out if write else self._empty_out
        if self.compiled_loop:
            done, status = self._run_fn(int(n_steps), *self._run_args, target, write)
        else:
            tables, views = self._python_args
            done, status = _run_python(
                int(n_steps),
                self.model,
                self.data,
                tables,
                views,
                self._warn,
                self._wout,
                target,
                write,
            )
        self._steps += done + (1 if status != STATUS_OK else 0)
        if status != STATUS_OK:
            raise SimulationError(t0 + (done + 1) * self._dt, self._reason(status, done))
        if write:  # the last row holds the state's signals already
            return self._state_from_row(out[n_steps - 1].tolist())
        return self._state()

    # --- the compiled closed loop's side (concic.run.compiled_loop) ------------------
    def steer_block(self) -> tuple | None:
        """What the compiled closed loop needs to command and step this plant itself:
        (this module, whose kernels step it, the step loop's fixed arguments, front and
        rear steering actuators, steer limit, tyre forces on); None where it cannot (no
        compiled loop, a wheel-speed layout)."""
        if not self.compiled_loop or self.vehicle.layout is Layout.DIFFDRIVE:
            return None
        return (
            sys.modules[__name__],
            self._run_args,
            *self._act_arrays,
            float(self.vehicle.max_steer_rad),
            bool(self._tyre_forces),
        )

    def finish_block(self, physics_steps: int, command: Command | None, failed: bool) -> None:
        """After the compiled loop stepped ``physics_steps`` (one more if it ``failed`` in
        it, as ``step`` counts it): the clock, and the last command held as ``step`` holds
        it."""
        self._steps += physics_steps + (1 if failed else 0)
        if command is not None:
            self._set_command(command)

    def state_from_row(self, row: np.ndarray, time_s: float) -> VehicleState:
        """The state whose signal row (``signal_names``) is ``row``, at ``time_s``."""
        return self._state_from_row(row.tolist(), time_s)

    def block_failure(self, status: int, done: int) -> SimulationError:
        """The error ``step`` raises for a step loop status (after ``finish_block``)."""
        return SimulationError(self._steps * self._dt, self._reason(status, done))

    # --- internals ------------------------------------------------------------------
    def _reason(self, status: int, done: int) -> str:
        if status % 10 == STATUS_WARNING:
            j = status // 10
            info = int(self._warn_info[j])
            detail = f" at DOF {info}" if "BADQ" in WARNING_NAMES[j] else f" (info {info})"
            return f"MuJoCo warning {WARNING_NAMES[j]}{detail}"
        return {
            STATUS_NONFINITE: "non-finite state (qpos or qvel)",
            STATUS_SPEED: f"body speed beyond {self._ctl[C_SPEED_MAX]:g} m/s",
            STATUS_ROLL: "roll angle beyond 90 degrees: the body rolled over",
            STATUS_TIPPED: "base tilted beyond 60 degrees: the vehicle tipped over",
        }[status]

    def _set_command(self, command: Command) -> None:
        v = self.vehicle
        ctrl = self.data.ctrl
        if v.layout is Layout.DIFFDRIVE:
            if not isinstance(command, WheelSpeedCommand):
                raise InputError(
                    "command",
                    "type",
                    f"the diffdrive MuJoCo plant needs a WheelSpeedCommand, got "
                    f"{type(command).__name__}",
                )
            self._ctl[C_WREF_L] = float(command.left_wheel_radps)
            self._ctl[C_WREF_R] = float(command.right_wheel_radps)
            if self._tyre_forces:
                self._ctl[C_MODE] = MODE_WHEEL_SPEED
            return
        if not isinstance(command, SteerCommand):
            raise InputError(
                "command",
                "type",
                f"the MuJoCo plant for layout {v.layout} needs a SteerCommand, got "
                f"{type(command).__name__}",
            )
        lim = v.max_steer_rad
        if self._front_act:
            front = min(max(float(command.front_steer_rad), -lim), lim)
            for actuator in self._front_act:
                ctrl[actuator] = front
        if self._rear_act:
            rear = min(max(float(command.rear_steer_rad), -lim), lim)
            for actuator in self._rear_act:
                ctrl[actuator] = rear
        if command.drive_torque_nm is not None:
            torques = drive_torques(command.drive_torque_nm, self._driven_names)
            for i, t in zip(self._driven, torques, strict=True):
                ctrl[self._itab[i, ty.I_ACTUATOR]] = float(t)
            self._ctl[C_MODE] = MODE_TORQUE
        elif command.speed_mps is not None:
            self._ctl[C_SPEED_REF] = float(command.speed_mps)
            if self._tyre_forces:
                self._ctl[C_MODE] = MODE_SPEED
        # neither given: keep the previous speed reference or torques

    def _state_from_row(self, r: list[float], time_s: float | None = None) -> VehicleState:
        """The state whose ``signal_names`` row is r (positional, in VehicleState's order), at
        ``time_s`` (None: the plant's time)."""
        b, nw = N_BODY_SIGNALS, len(self._wheel_names)
        return make_vehicle_state(
            self.time_s if time_s is None else time_s,
            *r[:10],
            self._wheel_names,
            tuple(r[b : b + nw]),
            tuple(r[b + nw : b + 2 * nw]),
            tuple(r[b + 2 * nw : b + 3 * nw]),
            tuple(r[b + 3 * nw : b + 4 * nw]),
            r[10],
        )

    def _state(self) -> VehicleState:
        """The state read from mjData (where no step has left its signal row)."""
        row = self._row
        d = self.data
        _body_signals(self._btab, d.qpos, d.qvel, d.sensordata, row)
        w = self._wout
        # the signal row's layout: body signals, then per wheel spin, load, slip, force
        return self._state_from_row(
            row.tolist()
            + d.qvel[self._spin_dofs].tolist()
            + w[:, ty.O_LOAD].tolist()
            + w[:, ty.O_SLIP].tolist()
            + w[:, ty.O_FY].tolist()
        )


def make_mujoco_plant(vehicle: Vehicle, physics_dt_s: float = 0.001, **options: Any) -> MujocoPlant:
    """The MuJoCo testbed plant (see ``concic.plants.PLANT_KINDS``)."""
    return MujocoPlant(vehicle, physics_dt_s, **options)
