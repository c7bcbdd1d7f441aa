"""Analytical plants: the chapter-4 models behind the ``concic.core.types.Plant`` protocol.

Each ``step()`` call integrates one control interval (the command is
constant there, so no integrator steps across a discontinuity) and fills the
runner's signal buffer at the physics steps. The bicycle, kinematic and linear
plants do it in one compiled call (``rk4``, ``kinematic_rk4``, ``linear_zoh``:
fixed step, stiffness-aware, LSODA where RK4 would need too many substeps);
``integrator="solve_ivp"``, ``nonlinear4w`` and the cases the kernels do not
model use ``scipy.integrate.solve_ivp`` with ``t_eval`` at the physics steps.

Commands:

* ``SteerCommand``: each steering angle is clipped to +/- ``max_steer_rad``
  (the limit applies to the command, so the lagged angle never exceeds it
  either) and passes through the first-order lag ``tau = steer_lag_s``
  (option ``steer_lag=False`` removes it). An axle the layout does not steer
  ignores its command. ``speed_mps`` feeds a PI speed loop (with rolling
  resistance feed-forward, the force limited to ``mu M g``) whose tractive
  force is shared equally by the driven wheels; ``drive_torque_nm`` gives one
  torque per driven wheel (``Vehicle.wheels()`` order) and bypasses the loop.
* ``WheelSpeedCommand``: the differential-drive layout (kinematic plant, and
  nonlinear4w through per-wheel spin-rate servos).

Plant kinds here: nonlinear4w (``FourWheelPlant``, every contact, wheel spin
inertia), nonlinear3 / nonlinear2 (``BicyclePlant``), linear3 / linear2
(``LinearPlant``: linear lateral model at the reset speed, forward speed held
constant, world pose integrated), kinematic.

Per-wheel signals: bicycle-type plants (nonlinear3, nonlinear2, linear3,
linear2, steered kinematic) report one value per axle with
``wheel_names == ("front", "rear")``: the axle's load, slip angle and lateral
force, and its rolling speed ``v_long / r`` as the wheel speed. The kinematic
plants report zero slip and zero lateral force (their side forces are
constraint forces, not modelled). The differential-drive kinematic plant
reports ``("drive_left", "drive_right")``; nonlinear4w reports every contact of
``Vehicle.wheels()``.

Disturbances (``set_disturbance``) act on the dynamic plants; a kinematic
model cannot slip, so the kinematic plants ignore them.

A state that is not finite, or a body speed beyond ``100 * max_speed_mps``,
or a roll beyond 90 degrees raises ``SimulationError`` with the time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from concic.core import jit
from concic.core.errors import InputError, SimulationError
from concic.core.types import (
    BODY_SIGNALS,
    WHEEL_SIGNALS,
    Command,
    Pose2D,
    SteerCommand,
    VehicleState,
    WheelSpeedCommand,
    make_vehicle_state,
)
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import kinematic as kin
from concic.dynamics import linear as lin
from concic.dynamics import nonlinear as nl
from concic.plants.analytic import kinematic_rk4, linear_zoh, rk4
from concic.plants.commands import drive_torques
from concic.plants.step_arguments import check_n_steps, check_signal_rows
from concic.vehicles import Axle, Layout, Vehicle

AXLE_WHEELS = ("front", "rear")


def _solve_ivp() -> Callable:
    """scipy's solve_ivp, imported on first use: ~180 ms of imports a compiled run never pays.

    A plant that integrates with it imports it when built (``_load_solver``), so that its
    first step costs what every step costs."""
    from scipy.integrate import solve_ivp

    return solve_ivp


class _NonFinite(Exception):
    def __init__(self, time_s: float, names: str) -> None:
        super().__init__(names)
        self.time_s = float(time_s)
        self.names = names


class _SpeedLoop:
    """PI speed loop on V_u: F = f_r M g + M (k_p e + k_i I), |F| <= mu M g.

    Gains put both closed-loop poles of ``M V' = F - F_R`` at ``-bandwidth``.
    The integral stops while the force is saturated in the error's direction.
    """

    def __init__(self, vehicle: Vehicle, bandwidth_radps: float) -> None:
        if not bandwidth_radps > 0:
            raise InputError("plant", "speed_loop_bandwidth_radps", "must be > 0")
        self.mass_kg = vehicle.mass_kg
        self.k_p = 2.0 * bandwidth_radps
        self.k_i = bandwidth_radps**2
        self.feed_forward_n = vehicle.rolling_resistance * vehicle.weight_n
        self.limit_n = vehicle.tyre_friction_coefficient * vehicle.weight_n

    def force(self, error_mps: float, integral: float) -> tuple[float, float]:
        """(force, d integral / dt)."""
        raw = self.feed_forward_n + self.mass_kg * (self.k_p * error_mps + self.k_i * integral)
        if raw > self.limit_n:
            return self.limit_n, min(error_mps, 0.0)
        if raw < -self.limit_n:
            return -self.limit_n, max(error_mps, 0.0)
        return raw, error_mps


class AnalyticPlant:
    """Shared machinery: commands, speed loop, integration, divergence checks, signals.

    Subclasses give the model (``_rhs_model``), the initial state, and the
    signals of a state (``_signals``) for ``solve_ivp``; a subclass with a
    compiled scheme (``_scheme``: ``"rk4"`` or ``"zoh"``, the default
    ``integrator``) also gives its kernel module (``_kernel``, whose
    ``run_interval`` steps a whole control interval), its parameter vector
    (``_compiled_params``) and its work array (``_work_array``).

    Attributes of the compiled path: ``compiled`` (False: solve_ivp),
    ``substeps`` (per physics step), ``stiff_fallback`` (True while the model is
    too stiff for the fixed-step scheme and LSODA integrates it).
    """

    wheel_names_: tuple[str, ...] = AXLE_WHEELS
    _n_aux = 1  # controller states after the model's (speed-loop integral)
    _scheme: str | None = None  # the compiled integrator, if the plant has one
    _kernel: Any = None

    def __init__(
        self,
        vehicle: Vehicle,
        physics_dt_s: float,
        *,
        steer_lag: bool = True,
        speed_loop_bandwidth_radps: float = 4.0,
        integrator: str | None = None,
        method: str = "RK45",
        rtol: float = 1e-6,
        atol: float = 1e-8,
    ) -> None:
        if not (isinstance(physics_dt_s, int | float) and 0 < physics_dt_s <= 1.0):
            raise InputError("plant", "physics_dt_s", f"must be in (0, 1] s, got {physics_dt_s!r}")
        allowed = tuple(s for s in (self._scheme, "solve_ivp") if s is not None)
        integrator = allowed[0] if integrator is None else integrator
        if integrator not in allowed:
            raise InputError(
                "plant",
                "integrator",
                f"must be {' or '.join(repr(s) for s in allowed)}, got {integrator!r}",
            )
        self.vehicle = vehicle
        self._dt = float(physics_dt_s)
        self.steer_lag_s = vehicle.steer_lag_s if steer_lag else 0.0
        self._loop = _SpeedLoop(vehicle, speed_loop_bandwidth_radps)
        self._solver = {"method": method, "rtol": rtol, "atol": atol}
        self._driven = [w for w in vehicle.wheels() if w.driven]
        self._driven_names = tuple(w.name for w in self._driven)
        # looked up once: the vehicle is frozen and a command is set every control step
        self._steer_limit = vehicle.max_steer_rad
        self._steers_front = Axle.FRONT in vehicle.steered_axles
        self._steers_rear = Axle.REAR in vehicle.steered_axles
        self._disturbance = (0.0, 0.0)
        self._torque_cache: tuple = (None, (), (0.0, 0.0))  # (torques, wheel forces, axle forces)
        self._speed_limit = 100.0 * vehicle.max_speed_mps
        self._steps = 0
        self._z: np.ndarray | None = None
        self.compiled = integrator != "solve_ivp"  # a subclass may still turn it off
        self.substeps = 1
        self.stiff_fallback = False
        self._checked_speed = math.nan
        self._command: Command | None = None  # the last command loaded (commands are frozen)
        self._c = np.zeros(rk4.N_C)  # the command as the kernels read it
        self._cv = memoryview(self._c)  # scalar writes of a memoryview cost half numpy's
        self._p = np.zeros(0)
        self._work = np.zeros((0, 0))
        self._buf = self._sig = np.zeros(rk4.N_SIGNALS)
        self._no_out = np.zeros((0, rk4.N_SIGNALS))  # no rows: the kernel writes none
        self._set_defaults(0.0)
        self._load_solver()

    def _load_solver(self) -> None:
        if not self.compiled:
            _solve_ivp()

    # --- Plant protocol ------------------------------------------------------
    @property
    def physics_dt_s(self) -> float:
        return self._dt

    @property
    def wheel_names(self) -> tuple[str, ...]:
        return self.wheel_names_

    @property
    def time_s(self) -> float:
        return self._steps * self._dt

    def set_disturbance(self, lateral_force_n: float = 0.0, yaw_moment_nm: float = 0.0) -> None:
        self._disturbance = (float(lateral_force_n), float(yaw_moment_nm))
        self._c[rk4.C_FDIST], self._c[rk4.C_NDIST] = self._disturbance

    def reset(self, pose: Pose2D, speed_mps: float) -> VehicleState:
        self._steps = 0
        self._set_defaults(float(speed_mps))
        x0 = self._initial_state(pose, float(speed_mps))
        self._z = np.concatenate([x0, np.zeros(self._n_aux)])
        if not self.compiled:
            return self._state(0.0, self._z)
        self._bind_buffer(self._compiled_params())
        self._work = self._work_array()
        # checked once for these arrays (jit.trusted); step() checks the one that changes, out
        self._run = jit.trusted(self._kernel.run_interval, self._buf, self._work, self._no_out, 0)
        self._checked_speed = math.nan
        self._check_stiffness()
        # zero steps: the kernel only writes the signal row of the initial state
        self._run(self._buf, self._work, self._no_out, 0)
        return self._state_from_row()

    def step(
        self, command: Command, n_steps: int = 1, out: np.ndarray | None = None
    ) -> VehicleState:
        # The closed loop calls this once per control step: the compiled path keeps its
        # Python to a few attribute reads around one kernel call (issue 11: <= 2.5 us).
        check_n_steps(n_steps)
        if not self.compiled or self._z is None:
            return self._step_ivp(command, n_steps, out, self._solver)
        if command is not self._command:
            self._set_command(command)
            self._command = command
        checked = self._checked_speed
        # not (a <= b): a NaN (no check yet) also checks
        if not abs(abs(self._zv[nl.I_VU]) - checked) <= 0.2 * checked:
            self._check_stiffness()
        if self.stiff_fallback:
            return self._step_ivp(command, n_steps, out, {**self._solver, "method": "LSODA"})
        if out is None:
            rows = self._no_out
        else:
            check_signal_rows(out)
            rows = out
        done, status = self._run(self._buf, self._work, rows, n_steps)
        self._steps += done
        if status:
            raise self._failure(status, done, n_steps, out)
        return self._state_from_row()

    # --- the compiled closed loop's side (concic.run.compiled_loop) --------------
    def steer_block(self) -> tuple | None:
        """What the compiled closed loop needs to command and step this plant itself:
        (its kernel module, the kernel buffer and work array, the command's and the state's
        offsets in the buffer, front and rear steered, steer limit, the speed the RK4
        substeps were chosen for); None where it cannot (solve_ivp, the stiff fallback, a
        plant whose commands are not steer angles and a speed)."""
        if (
            not self.compiled
            or self._z is None
            or self.stiff_fallback
            or type(self)._set_command is not AnalyticPlant._set_command
        ):
            return None
        k = self._kernel
        return (
            k,
            self._buf,
            self._work,
            k.B_C,
            k.B_Z,
            self._steers_front,
            self._steers_rear,
            float(self._steer_limit),
            float(self._checked_speed),
        )

    def finish_block(self, physics_steps: int, command: Command | None, failed: bool) -> None:
        """After the compiled loop stepped ``physics_steps`` (the kernel keeps the state of
        the last good step): the clock, and the last command held as ``step`` holds it."""
        self._steps += physics_steps
        if command is not None:
            self._set_command(command)
            self._command = command

    def state_from_row(self, row: np.ndarray, time_s: float) -> VehicleState:
        """The state of the kernel's final signal row (``row`` is that row) at ``time_s``."""
        return self._state_from_row(time_s)

    def block_failure(self, status: int, done: int) -> SimulationError | InputError:
        """The error ``step`` raises for a kernel status (after ``finish_block``)."""
        return self._failure(status, done, done, None)

    # --- compiled path -------------------------------------------------------
    def stiffness_per_s(self) -> float:
        """Spectral radius of the model's Jacobian at the current state and command (1/s)."""
        jac = self._kernel.jacobian(self._z, self._p, self._c)
        return float(np.max(np.abs(np.linalg.eigvals(jac))))

    def _check_stiffness(self) -> None:
        """Substeps for the current speed; LSODA where RK4 would need too many."""
        self._checked_speed = abs(float(self._z[nl.I_VU]))
        rho = self.stiffness_per_s()
        n_sub = rk4.substeps_for(rho, self._dt) if math.isfinite(rho) else rk4.MAX_SUBSTEPS + 1
        self.stiff_fallback = n_sub > rk4.MAX_SUBSTEPS
        self.substeps = min(n_sub, rk4.MAX_SUBSTEPS)
        self._p[rk4.P_NSUB] = self.substeps

    def _compiled_params(self) -> np.ndarray:
        """The kernel's parameter vector (``rk4``'s layout): what every model shares."""
        v, loop = self.vehicle, self._loop
        p = np.zeros(rk4.N_P)
        p[rk4.P_M], p[rk4.P_A], p[rk4.P_B] = v.mass_kg, v.cg_to_front_m, v.cg_to_rear_m
        p[rk4.P_FR], p[rk4.P_H], p[rk4.P_G] = v.rolling_resistance, v.cg_height_m, GRAVITY_MPS2
        p[rk4.P_RADIUS], p[rk4.P_TAU] = v.wheel_radius_m, self.steer_lag_s
        p[rk4.P_KP], p[rk4.P_KI] = loop.k_p, loop.k_i
        p[rk4.P_FF], p[rk4.P_FLIM] = loop.feed_forward_n, loop.limit_n
        p[rk4.P_NDRIVEN] = max(len(self._driven), 1)
        p[rk4.P_NFRONT] = sum(1 for w in self._driven if w.x_m > 0)
        p[rk4.P_NREAR] = sum(1 for w in self._driven if w.x_m <= 0)
        p[rk4.P_DT], p[rk4.P_NSUB], p[rk4.P_VMAX] = self._dt, 1, self._speed_limit
        return p

    def _bind_buffer(self, params: np.ndarray) -> None:
        """One array for the kernel (its ``B_*`` layout); command, parameters and state
        become views of it."""
        k = self._kernel
        buf = np.zeros(k.B_Z + len(self._z))
        buf[k.B_C : k.B_C + rk4.N_C] = self._c
        buf[k.B_P : k.B_Z] = params
        buf[k.B_Z :] = self._z
        self._buf = buf
        self._bind_views()

    def _bind_views(self) -> None:
        k, buf = self._kernel, self._buf
        self._sig = buf[: rk4.N_SIGNALS]
        self._c = buf[k.B_C : k.B_C + rk4.N_C]
        self._p = buf[k.B_P : k.B_Z]
        self._z = buf[k.B_Z :]
        # scalar reads and writes of a memoryview cost half numpy's
        self._cv, self._zv = memoryview(self._c), memoryview(self._z)

    # A copy or pickle would make the views independent arrays: rebind them to the buffer.
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        for name in ("_cv", "_zv", "_sig", "_c", "_p", "_z"):
            state.pop(name, None)
        if "_run" in state:  # a prebuilt function is not picklable; its kernel is
            state["_run"] = self._kernel.run_interval
        if "_zv" not in self.__dict__:  # not bound to a kernel buffer (yet)
            state.update(_c=self._c, _z=self._z)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "_c" in state:
            self._sig = self._buf
            self._cv = memoryview(self._c)
        else:
            self._bind_views()

    def _work_array(self) -> np.ndarray:
        return np.zeros((rk4.N_WORK, len(self._z)))

    def _failure(
        self, status: int, done: int, n_steps: int, out: np.ndarray | None
    ) -> SimulationError | InputError:
        if status == rk4.STATUS_OUT:
            return InputError(
                "plant.step",
                "out",
                f"needs {n_steps} rows of {rk4.N_SIGNALS} signals, got shape {np.shape(out)}",
            )
        reason = {
            rk4.STATUS_NONFINITE: "non-finite state",
            rk4.STATUS_SPEED: f"speed beyond {self._speed_limit:g} m/s",
            rk4.STATUS_ROLL: "roll angle beyond 90 degrees: the body rolled over",
        }[status]
        return SimulationError((self._steps + 1) * self._dt, reason)

    def _state_from_row(self, time_s: float | None = None) -> VehicleState:
        """The state of the kernel's final signal row (two wheels: per axle or drive wheel),
        at ``time_s`` (None: the plant's time)."""
        r = self._sig.tolist()
        return make_vehicle_state(
            self._steps * self._dt if time_s is None else time_s,
            *r[:10],
            self.wheel_names_,
            (r[11], r[12]),
            (r[13], r[14]),
            (r[15], r[16]),
            (r[17], r[18]),
            r[10],
        )

    # --- solve_ivp path ------------------------------------------------------
    def _step_ivp(
        self, command: Command, n_steps: int, out: np.ndarray | None, solver: dict
    ) -> VehicleState:
        if self._z is None:
            raise RuntimeError("call reset() before step()")
        solve_ivp = _solve_ivp()
        self._set_command(command)
        self._command = command
        t0 = self.time_s
        t_eval = t0 + self._dt * np.arange(1, n_steps + 1)
        with np.errstate(all="ignore"):
            try:
                sol = solve_ivp(
                    self._guarded_rhs, (t0, t_eval[-1]), self._z, t_eval=t_eval, **solver
                )
            except _NonFinite as err:
                raise SimulationError(err.time_s, f"non-finite derivative ({err.names})") from None
            except (ValueError, ZeroDivisionError, OverflowError) as err:
                raise SimulationError(t0, f"integration failed: {err}") from None
        if sol.status < 0 or sol.y.shape[1] != n_steps:
            raise SimulationError(t0, f"integration failed: {sol.message}")
        for k in range(n_steps):
            self._check(t_eval[k], sol.y[:, k])
        if out is not None:
            for k in range(n_steps):
                out[k] = self._row(t_eval[k], sol.y[:, k])
        self._z[:] = sol.y[:, -1]  # in place: the compiled path holds a view of it
        self._steps += n_steps
        return self._state(self.time_s, self._z)

    def _guarded_rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        # Stop at the first non-finite rate: some solvers (LSODA) would otherwise
        # retry with ever smaller steps for a very long time before giving up.
        dz = self._rhs(t, z)
        if not np.all(np.isfinite(dz)):
            names = (*self._state_names(), *("controller",) * self._n_aux)
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(dz)) if i < len(names)]
            raise _NonFinite(t, ", ".join(bad))
        return dz

    # --- commands ------------------------------------------------------------
    def _set_defaults(self, speed_mps: float) -> None:
        self._steer_cmd = (0.0, 0.0)
        self._speed_ref: float | None = speed_mps
        self._wheel_force = None
        self._command = None
        c = self._c
        c[rk4.C_DF] = c[rk4.C_DR] = 0.0
        c[rk4.C_MODE], c[rk4.C_VREF] = rk4.MODE_SPEED, speed_mps

    def _set_command(self, command: Command) -> None:
        """Clip and hold the command, for solve_ivp (attributes) and the kernels (``_c``)."""
        if not isinstance(command, SteerCommand):
            raise InputError(
                "command",
                "type",
                f"{type(self).__name__} for layout {self.vehicle.layout} needs a SteerCommand, "
                f"got {type(command).__name__}",
            )
        lim = self._steer_limit
        front = rear = 0.0
        if self._steers_front:
            f = command.front_steer_rad
            front = -lim if f < -lim else (lim if f > lim else f)
        if self._steers_rear:
            r = command.rear_steer_rad
            rear = -lim if r < -lim else (lim if r > lim else r)
        self._steer_cmd = (front, rear)
        c = self._cv
        c[rk4.C_DF] = front
        c[rk4.C_DR] = rear
        torques = command.drive_torque_nm
        if torques is not None:
            torques = drive_torques(torques, self._driven_names)
            cached, forces, axle_forces = self._torque_cache
            if torques != cached:  # a held torque command skips the per-wheel arithmetic
                forces = tuple(t / w.radius_m for t, w in zip(torques, self._driven, strict=True))
                axle_forces = self._axle_forces(forces)
                self._torque_cache = (torques, forces, axle_forces)
            self._speed_ref = None
            self._wheel_force = forces
            c[rk4.C_MODE] = rk4.MODE_FORCE
            c[rk4.C_FF_FRONT], c[rk4.C_FF_REAR] = axle_forces
        elif command.speed_mps is not None:
            speed = float(command.speed_mps)
            self._speed_ref = speed
            self._wheel_force = None
            c[rk4.C_MODE] = rk4.MODE_SPEED
            c[rk4.C_VREF] = speed
        # Neither given: keep the previous speed reference or torques.

    def _drive(self, z: np.ndarray) -> tuple[tuple[float, ...], float]:
        """Tractive force per driven wheel and the speed-loop integral's derivative."""
        if self._wheel_force is not None:
            return self._wheel_force, 0.0
        force, d_int = self._loop.force(self._speed_ref - float(z[nl.I_VU]), float(z[-1]))
        share = force / len(self._driven)
        return (share,) * len(self._driven), d_int

    def _axle_forces(self, wheel_forces: tuple[float, ...]) -> tuple[float, float]:
        front = sum(f for f, w in zip(wheel_forces, self._driven, strict=True) if w.x_m > 0)
        rear = sum(f for f, w in zip(wheel_forces, self._driven, strict=True) if w.x_m <= 0)
        return front, rear

    # --- integration ---------------------------------------------------------
    def _rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        forces, d_int = self._drive(z)
        dx = self._rhs_model(t, z[:-1], forces)
        return np.append(dx, d_int)

    def _check(self, t: float, z: np.ndarray) -> None:
        if not np.all(np.isfinite(z)):
            model = z[: len(z) - self._n_aux]
            bad = [self._state_names()[i] for i in np.flatnonzero(~np.isfinite(model))]
            raise SimulationError(t, f"non-finite state ({', '.join(bad) or 'speed loop'})")
        speed = math.hypot(z[nl.I_VU], z[nl.I_VW]) if len(z) > nl.I_VW + 1 else abs(z[nl.I_VU])
        if speed > self._speed_limit:
            raise SimulationError(t, f"body speed {speed:.3g} m/s beyond {self._speed_limit:g} m/s")
        if self._has_roll() and abs(z[nl.I_PHI]) > math.pi / 2:
            raise SimulationError(t, f"roll angle {z[nl.I_PHI]:.3g} rad: the body rolled over")

    def _has_roll(self) -> bool:
        return False

    def _row(self, t: float, z: np.ndarray) -> np.ndarray:
        body, wheels = self._signals(t, z)
        return np.asarray(
            [body[s] for s in BODY_SIGNALS] + [v for s in WHEEL_SIGNALS for v in wheels[s]]
        )

    def _state(self, t: float, z: np.ndarray) -> VehicleState:
        body, wheels = self._signals(t, z)
        return VehicleState(
            time_s=t,
            wheel_names=self.wheel_names,
            **{k: float(v) for k, v in body.items()},
            **{k: tuple(float(x) for x in v) for k, v in wheels.items()},
        )

    # --- subclass hooks ------------------------------------------------------
    def _state_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        raise NotImplementedError

    def _rhs_model(self, t: float, x: np.ndarray, wheel_forces: tuple[float, ...]) -> np.ndarray:
        raise NotImplementedError

    def _signals(self, t: float, z: np.ndarray) -> tuple[dict[str, float], dict[str, tuple]]:
        raise NotImplementedError


def _require_steered(vehicle: Vehicle, kind: str) -> None:
    if vehicle.layout is Layout.DIFFDRIVE:
        raise InputError(
            "plant",
            "kind",
            f"{kind} is a steered bicycle model; the diffdrive layout needs 'kinematic' "
            "or 'nonlinear4w'",
        )


def _body_signals(x: np.ndarray, d_f: float, d_r: float, a_y: float, roll: bool) -> dict:
    return {
        "x_m": x[nl.I_X],
        "y_m": x[nl.I_Y],
        "yaw_rad": x[nl.I_PSI],
        "forward_speed_mps": x[nl.I_VU],
        "lateral_speed_mps": x[nl.I_VW],
        "yaw_rate_radps": x[nl.I_OMEGA],
        "roll_rad": x[nl.I_PHI] if roll else 0.0,
        "roll_rate_radps": x[nl.I_P] if roll else 0.0,
        "front_steer_rad": d_f,
        "rear_steer_rad": d_r,
        "lateral_accel_mps2": a_y,
    }


def _initial_body(pose: Pose2D, speed_mps: float, n_states: int) -> np.ndarray:
    x = np.zeros(n_states)
    x[[nl.I_X, nl.I_Y, nl.I_PSI, nl.I_VU]] = pose.x_m, pose.y_m, pose.yaw_rad, speed_mps
    return x


class BicyclePlant(AnalyticPlant):
    """Nonlinear bicycle plant: ``bicycle3`` (roll=True) or ``bicycle2`` (roll=False).

    ``integrator="rk4"`` (default): compiled fixed-step RK4 at the physics step
    over a whole control interval (``concic.plants.analytic.rk4``), substepped
    where the model is stiff at the current speed and handed to ``solve_ivp``
    with LSODA where it would need more than ``rk4.MAX_SUBSTEPS`` substeps.
    ``integrator="solve_ivp"``, a saturating tyre (``tyre.saturate_lateral``) or
    a vehicle whose ``tyre_model`` is not ``linear`` (neither compiled)
    integrates with ``solve_ivp`` (``method``, ``rtol``, ``atol``).
    """

    _scheme = "rk4"
    _kernel = rk4

    def __init__(
        self,
        vehicle: Vehicle,
        physics_dt_s: float,
        *,
        roll: bool = True,
        tyre: nl.TyreOptions | None = None,
        **options: Any,
    ) -> None:
        _require_steered(vehicle, "nonlinear3" if roll else "nonlinear2")
        self._roll = roll
        super().__init__(vehicle, physics_dt_s, **options)
        self.params = nl.BicycleParams(vehicle, self.steer_lag_s, tyre or nl.TyreOptions())
        self._f: Callable = nl.bicycle3 if roll else nl.bicycle2
        self._eval = nl._bicycle_eval
        self.compiled = (
            self.compiled
            and not self.params.tyre.saturate_lateral
            and vehicle.tyre_model == "linear"
        )
        self._load_solver()

    def _compiled_params(self) -> np.ndarray:
        v, t = self.vehicle, self.params.tyre
        p = super()._compiled_params()
        p[rk4.P_CF] = v.cornering_stiffness_front_n_per_rad
        p[rk4.P_CR] = v.cornering_stiffness_rear_n_per_rad
        p[rk4.P_MSH] = v.sprung_mass_kg * v.roll_arm_m
        p[rk4.P_IX], p[rk4.P_DPHI] = v.roll_inertia_kgm2, v.roll_damping_nms_per_rad
        p[rk4.P_KPHI], p[rk4.P_IZ] = v.roll_stiffness_nm_per_rad, v.yaw_inertia_kgm2
        p[rk4.P_FLOOR], p[rk4.P_VROLL] = t.slip_speed_floor_mps, t.rolling_speed_scale_mps
        p[rk4.P_ROLL] = 1.0 if self._roll else 0.0
        return p

    def _has_roll(self) -> bool:
        return self._roll

    def _state_names(self) -> tuple[str, ...]:
        return nl.bicycle_state_names(self.params, self._roll)

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        return _initial_body(pose, speed_mps, len(self._state_names()))

    def _input(self, wheel_forces: tuple[float, ...]) -> list[float]:
        f_front, f_rear = self._axle_forces(wheel_forces)
        return [*self._steer_cmd, f_front, f_rear, *self._disturbance]

    def _rhs_model(self, t, x, wheel_forces):
        return self._f(t, x, self._input(wheel_forces), self.params)

    def _signals(self, t, z):
        forces, _ = self._drive(z)
        _, aux = self._eval(z[:-1], self._input(forces), self.params, self._roll)
        body = _body_signals(
            z, aux["front_steer_rad"], aux["rear_steer_rad"], aux["lateral_accel_mps2"], self._roll
        )
        return body, {s: aux[s] for s in WHEEL_SIGNALS}


class KinematicPlant(AnalyticPlant):
    """Kinematic bicycle/tricycle/double-steer plant (no slip; disturbances ignored).

    ``integrator="rk4"`` (default): compiled fixed-step RK4 over a whole control
    interval (``concic.plants.analytic.kinematic_rk4``), stiffness-aware as the
    bicycle plants; ``integrator="solve_ivp"``: ``solve_ivp`` (``method``, ...).
    """

    _scheme = "rk4"
    _kernel = kinematic_rk4

    def __init__(self, vehicle: Vehicle, physics_dt_s: float, **options: Any) -> None:
        super().__init__(vehicle, physics_dt_s, **options)
        self.params = kin.KinematicParams(vehicle, self.steer_lag_s)
        double = Axle.REAR in vehicle.steered_axles
        self._f = kin.kinematic_double_steer if double else kin.kinematic_bicycle

    def _compiled_params(self) -> np.ndarray:
        p = np.zeros(kinematic_rk4.N_P)
        p[: rk4.N_P] = super()._compiled_params()
        p[rk4.P_VROLL] = self.params.rolling_speed_scale_mps
        double = self._f is kin.kinematic_double_steer
        kind = kinematic_rk4.KIND_DOUBLE if double else kinematic_rk4.KIND_BICYCLE
        p[kinematic_rk4.P_KIND] = kind
        return p

    def _state_names(self) -> tuple[str, ...]:
        return kin.kinematic_state_names(self.params)

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        return _initial_body(pose, speed_mps, len(self._state_names()))

    def _input(self, wheel_forces):
        return [*self._steer_cmd, sum(wheel_forces)]

    def _rhs_model(self, t, x, wheel_forces):
        return self._f(t, x, self._input(wheel_forces), self.params)

    def _check(self, t: float, z: np.ndarray) -> None:
        if not np.all(np.isfinite(z)):
            raise SimulationError(t, "non-finite state")
        if abs(z[nl.I_VU]) > self._speed_limit:
            raise SimulationError(t, f"speed {z[nl.I_VU]:.3g} m/s beyond {self._speed_limit:g} m/s")

    def _signals(self, t, z):
        v = self.vehicle
        if self.steer_lag_s > 0:
            d_f, d_r = float(z[4]), float(z[5])
        else:
            d_f, d_r = self._steer_cmd
        if self._f is kin.kinematic_bicycle:
            d_r = 0.0
        vu = float(z[nl.I_VU])
        vw, om = kin.body_velocities(v, vu, d_f, d_r)
        forces, _ = self._drive(z)
        dx = self._f(t, z[:-1], self._input(forces), self.params)
        a_u = dx[nl.I_VU] - vw * om
        # a_y = V_w' + V_u Omega; V_w' follows from differentiating the constraints.
        a, b, wb = v.cg_to_front_m, v.cg_to_rear_m, v.wheelbase_m
        tf, tr = math.tan(d_f), math.tan(d_r)
        dtf = (1 + tf * tf) * (dx[4] if self.steer_lag_s > 0 else 0.0)
        dtr = (1 + tr * tr) * (dx[5] if self.steer_lag_s > 0 else 0.0)
        vw_dot = (dx[nl.I_VU] * (b * tf + a * tr) + vu * (b * dtf + a * dtr)) / wb
        body = {
            "x_m": z[0],
            "y_m": z[1],
            "yaw_rad": z[2],
            "forward_speed_mps": vu,
            "lateral_speed_mps": vw,
            "yaw_rate_radps": om,
            "roll_rad": 0.0,
            "roll_rate_radps": 0.0,
            "front_steer_rad": d_f,
            "rear_steer_rad": d_r,
            "lateral_accel_mps2": vw_dot + vu * om,
        }
        n_f, n_r = _axle_loads(v, a_u)
        speed_f = math.hypot(vu, vw + a * om) / v.wheel_radius_m
        speed_r = math.hypot(vu, vw - b * om) / v.wheel_radius_m
        wheels = {
            "wheel_speed_radps": (speed_f, speed_r),
            "wheel_load_n": (n_f, n_r),
            "slip_angle_rad": (0.0, 0.0),
            "lateral_force_n": (0.0, 0.0),
        }
        return body, wheels


def _axle_loads(v: Vehicle, a_u: float) -> tuple[float, float]:
    """(4.12)-(4.13): static split plus longitudinal load transfer."""
    w, wb = v.weight_n, v.wheelbase_m
    transfer = v.mass_kg * a_u * v.cg_height_m / wb
    return max(w * v.cg_to_rear_m / wb - transfer, 0.0), max(
        w * v.cg_to_front_m / wb + transfer, 0.0
    )


class DiffDriveKinematicPlant(AnalyticPlant):
    """Kinematic differential drive (thesis 7.4): wheel spin rates are the command.

    Integrators as ``KinematicPlant`` (the compiled one: ``kinematic_rk4``).
    """

    wheel_names_ = ("drive_left", "drive_right")
    _scheme = "rk4"
    _kernel = kinematic_rk4

    def __init__(self, vehicle: Vehicle, physics_dt_s: float, **options: Any) -> None:
        super().__init__(vehicle, physics_dt_s, **options)
        self.params = kin.KinematicParams(vehicle, 0.0)

    def _compiled_params(self) -> np.ndarray:
        p = np.zeros(kinematic_rk4.N_P)
        p[: rk4.N_P] = super()._compiled_params()
        p[kinematic_rk4.P_KIND] = kinematic_rk4.KIND_DIFFDRIVE
        p[kinematic_rk4.P_HALF_TRACK] = self.vehicle.half_track_m
        p[kinematic_rk4.P_LOAD_LEFT], p[kinematic_rk4.P_LOAD_RIGHT] = _static_loads(self.vehicle)
        return p

    def _state_names(self) -> tuple[str, ...]:
        return kin.STATES_DIFFDRIVE

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        return np.array([pose.x_m, pose.y_m, pose.yaw_rad])

    def _set_defaults(self, speed_mps: float) -> None:
        super()._set_defaults(speed_mps)
        w = speed_mps / self.vehicle.wheel_radius_m
        self._wheel_cmd = (w, w)
        self._c[rk4.C_DF], self._c[rk4.C_DR] = self._wheel_cmd  # the kernel's wheel rates

    def _set_command(self, command: Command) -> None:
        if not isinstance(command, WheelSpeedCommand):
            raise InputError(
                "command",
                "type",
                "the diffdrive kinematic plant needs a WheelSpeedCommand, got "
                f"{type(command).__name__}",
            )
        self._wheel_cmd = (float(command.left_wheel_radps), float(command.right_wheel_radps))
        self._c[rk4.C_DF], self._c[rk4.C_DR] = self._wheel_cmd

    def _rhs(self, t, z):
        return np.append(kin.diffdrive(t, z[:-1], self._wheel_cmd, self.params), 0.0)

    def _check(self, t: float, z: np.ndarray) -> None:
        if not np.all(np.isfinite(z)):
            raise SimulationError(t, "non-finite state")

    def _signals(self, t, z):
        v = self.vehicle
        r, d = v.wheel_radius_m, v.half_track_m
        w_l, w_r = self._wheel_cmd
        vu, om = 0.5 * r * (w_r + w_l), 0.5 * r * (w_r - w_l) / d
        body = {
            "x_m": z[0],
            "y_m": z[1],
            "yaw_rad": z[2],
            "forward_speed_mps": vu,
            "lateral_speed_mps": 0.0,
            "yaw_rate_radps": om,
            "roll_rad": 0.0,
            "roll_rate_radps": 0.0,
            "front_steer_rad": 0.0,
            "rear_steer_rad": 0.0,
            "lateral_accel_mps2": vu * om,
        }
        n_drive = _static_loads(v)
        wheels = {
            "wheel_speed_radps": (w_l, w_r),
            "wheel_load_n": n_drive,
            "slip_angle_rad": (0.0, 0.0),
            "lateral_force_n": (0.0, 0.0),
        }
        return body, wheels


def _static_loads(v: Vehicle) -> tuple[float, float]:
    """Drive-wheel loads of the diffdrive layout: equal vertical compliance at all contacts."""
    wheels = v.wheels()
    g = np.array([[1.0] * len(wheels), [w.x_m for w in wheels], [w.y_m for w in wheels]])
    loads = np.linalg.pinv(g) @ np.array([v.weight_n, 0.0, 0.0])
    return float(loads[0]), float(loads[1])


class FourWheelPlant(AnalyticPlant):
    """Four-wheel model (4.1)-(4.25): every contact of ``Vehicle.wheels()``.

    ``wheel_inertia=True`` (default) integrates (4.1)-(4.21) with a spin state
    per non-caster wheel; ``False`` the reduced model (4.22)-(4.25). Per-wheel
    signals follow ``Vehicle.wheels()`` (casters included: load, zero slip and
    zero side force, their rolling speed).

    Steered layouts take a ``SteerCommand``: the speed loop's tractive force
    (or ``drive_torque_nm``) becomes an equal torque ``T = F r / n`` on each
    driven wheel. The diffdrive layout takes a ``WheelSpeedCommand``: each
    drive wheel has a PI spin-rate servo (both poles at
    ``-wheel_servo_bandwidth_radps`` for the wheel's share of the vehicle's
    inertia, the torque limited to what friction can pass, ``mu N r``), which
    needs the spin states, hence ``wheel_inertia=True``.

    The spin dynamics are stiff (``r^2 C_x / (J V)`` is about 3500 1/s on
    concic3 at 1 m/s), so the default integrator is LSODA, which switches to a
    stiff method when it has to.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        physics_dt_s: float,
        *,
        wheel_inertia: bool = True,
        tyre: nl.TyreOptions | None = None,
        wheel_servo_bandwidth_radps: float = 20.0,
        method: str = "LSODA",
        **options: Any,
    ) -> None:
        self._diff = vehicle.layout is Layout.DIFFDRIVE
        if self._diff and not wheel_inertia:
            raise InputError(
                "plant",
                "wheel_inertia",
                "the diffdrive layout is commanded by wheel spin rates, which needs "
                "wheel_inertia = true",
            )
        if not wheel_servo_bandwidth_radps > 0:
            raise InputError("plant", "wheel_servo_bandwidth_radps", "must be > 0")
        self._n_aux = 2 if self._diff else 1
        self._wheel_cmd = (0.0, 0.0)
        super().__init__(vehicle, physics_dt_s, method=method, **options)
        lag = 0.0 if self._diff else self.steer_lag_s
        self.params = nl.FourWheelParams(vehicle, wheel_inertia, lag, tyre or nl.TyreOptions())
        self.wheel_names_ = self.params.wheel_names
        self._names = nl.four_wheel_state_names(self.params)
        self._n_x = len(self._names)
        # State index of each driven wheel's spin (spin states follow the 8 body states).
        spinning = [int(i) for i in self.params.spinning]
        driven = [int(i) for i in self.params.driven]
        self._spin_index = [8 + spinning.index(i) for i in driven] if wheel_inertia else []
        n_drv = len(self.params.driven)
        r = vehicle.wheel_radius_m
        inertia = vehicle.wheel_inertia_kgm2 + vehicle.mass_kg * r * r / max(n_drv, 1)
        bw = wheel_servo_bandwidth_radps
        self._servo = (2.0 * bw * inertia, bw * bw * inertia)
        load = self.params.load_static_n[self.params.driven]
        self._torque_limit = vehicle.tyre_friction_coefficient * load * r

    def _set_defaults(self, speed_mps: float) -> None:
        super()._set_defaults(speed_mps)
        w = speed_mps / self.vehicle.wheel_radius_m
        self._wheel_cmd = (w, w)

    def _set_command(self, command: Command) -> None:
        if not self._diff:
            super()._set_command(command)
            return
        if not isinstance(command, WheelSpeedCommand):
            raise InputError(
                "command",
                "type",
                "the diffdrive nonlinear4w plant needs a WheelSpeedCommand, got "
                f"{type(command).__name__}",
            )
        self._wheel_cmd = (float(command.left_wheel_radps), float(command.right_wheel_radps))

    def _state_names(self) -> tuple[str, ...]:
        return self._names

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        x = _initial_body(pose, speed_mps, self._n_x)
        for k, i in enumerate(self.params.spinning):
            x[8 + k] = speed_mps / self.params.radius_m[i]
        return x

    def _torques(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drive torque per driven wheel, and the controller states' derivatives."""
        if not self._diff:
            forces, d_int = self._drive(z)
            radius = [w.radius_m for w in self._driven]
            return np.multiply(forces, radius), np.array([d_int])
        # Driven wheels of the diffdrive layout are (drive_left, drive_right).
        err = np.array(self._wheel_cmd) - z[self._spin_index]
        k_p, k_i = self._servo
        raw = k_p * err + k_i * z[self._n_x :]
        torque = np.clip(raw, -self._torque_limit, self._torque_limit)
        # Stop integrating while saturated in the error's direction (anti-windup).
        d_int = np.where((raw != torque) & (np.sign(err) == np.sign(raw)), 0.0, err)
        return torque, d_int

    def _input(self, torques: np.ndarray) -> np.ndarray:
        return np.concatenate([self._steer_cmd, torques, self._disturbance])

    def _rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        torques, d_aux = self._torques(z)
        dx = nl.four_wheel(t, z[: self._n_x], self._input(torques), self.params)
        return np.concatenate([dx, d_aux])

    def _has_roll(self) -> bool:
        return True

    def _signals(self, t, z):
        torques, _ = self._torques(z)
        _, aux = nl._four_wheel_eval(z[: self._n_x], self._input(torques), self.params)
        body = _body_signals(
            z, aux["front_steer_rad"], aux["rear_steer_rad"], aux["lateral_accel_mps2"], True
        )
        return body, {s: aux[s] for s in WHEEL_SIGNALS}


class LinearPlant(AnalyticPlant):
    """Linear 3-DOF (4.41)-(4.43) or 2-DOF (4.44)-(4.45) model plus world-pose kinematics.

    The lateral model is linearised at the speed given to ``reset`` (which
    must be > 0) and the forward speed stays there: ``V_u`` is kept in the
    state (layout as the nonlinear bicycles, ``V_u' = 0``) so that every plant
    reports the same signals, and ``speed_mps`` or ``drive_torque_nm`` in a
    command are ignored. The pose integrates
    ``X' = V cos psi - V_w sin psi``, ``Y' = V sin psi + V_w cos psi``,
    ``psi' = Omega`` without small-angle approximation. Per axle signals: the
    linearised slip angles (4.39)-(4.40), ``C beta``, static loads (no forward
    acceleration), rolling speed ``V / r``.

    ``integrator="zoh"`` (default): the exact zero-order-hold step of the
    lateral, steering and heading states with Simpson's rule for the position
    (``concic.plants.analytic.linear_zoh``), compiled, a whole control
    interval per call; ``integrator="solve_ivp"``: ``solve_ivp``.
    """

    _scheme = "zoh"
    _kernel = linear_zoh

    def __init__(self, vehicle: Vehicle, physics_dt_s: float, *, roll: bool, **options: Any):
        _require_steered(vehicle, "linear3" if roll else "linear2")
        self._roll = roll
        super().__init__(vehicle, physics_dt_s, **options)
        self.params = nl.BicycleParams(vehicle, self.steer_lag_s)
        self._lat = slice(nl.I_VW, nl.I_PHI + 1 if roll else nl.I_OMEGA + 1)
        self._i_steer = nl.I_PHI + 1 if roll else nl.I_OMEGA + 1
        self._dist = lin.disturbance_matrix(vehicle, roll)
        self._ab: tuple[np.ndarray, np.ndarray] | None = None
        self._rho = 0.0

    # --- compiled path: s = (psi, lateral states[, steer angles]), u = (commands, disturbance)
    def _lti(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, G) of ``s' = F s + G u`` at the reset speed (see ``linear_zoh``)."""
        a_mat, b_mat = self._ab
        n_lat = a_mat.shape[0]
        lag = self.steer_lag_s > 0
        ns = 1 + n_lat + (2 if lag else 0)
        f_mat = np.zeros((ns, ns))
        g_mat = np.zeros((ns, linear_zoh.N_U))
        f_mat[0, 2] = 1.0  # psi' = Omega
        lat = slice(1, 1 + n_lat)
        f_mat[lat, lat] = a_mat
        g_mat[lat, 2:] = self._dist
        if lag:
            steer = slice(1 + n_lat, ns)
            f_mat[lat, steer] = b_mat
            f_mat[steer, steer] = -np.eye(2) / self.steer_lag_s
            g_mat[steer, :2] = np.eye(2) / self.steer_lag_s
        else:
            g_mat[lat, :2] = b_mat
        return f_mat, g_mat

    def _output_map(self, f_mat: np.ndarray, g_mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C, r0): every signal but X and Y as ``C (s, u) + r0``, as ``_signals`` gives them."""
        v = self.vehicle
        speed = float(self._z[nl.I_VU])
        ns = f_mat.shape[0]
        n_lat = ns - 1 - (2 if self.steer_lag_s > 0 else 0)
        unit = np.eye(ns + linear_zoh.N_U)
        i_df = 1 + n_lat if self.steer_lag_s > 0 else ns
        d_f, d_r = unit[i_df], unit[i_df + 1]
        vw, om = unit[1], unit[2]
        c_out = np.zeros((rk4.N_SIGNALS, ns + linear_zoh.N_U))
        r0 = np.zeros(rk4.N_SIGNALS)
        c_out[2], r0[3], c_out[4], c_out[5] = unit[0], speed, vw, om
        if self._roll:
            c_out[6], c_out[7] = unit[4], unit[3]  # roll angle, roll rate
        c_out[8], c_out[9] = d_f, d_r
        c_out[10] = np.hstack([f_mat, g_mat])[1] + speed * om  # a_y = V_w' + V Omega
        r0[11] = r0[12] = speed / v.wheel_radius_m
        r0[13], r0[14] = _axle_loads(v, 0.0)
        a, b = v.cg_to_front_m, v.cg_to_rear_m
        beta_f = d_f - (vw + a * om) / speed
        beta_r = d_r - (vw - b * om) / speed
        c_out[15], c_out[16] = beta_f, beta_r
        c_out[17] = v.cornering_stiffness_front_n_per_rad * beta_f
        c_out[18] = v.cornering_stiffness_rear_n_per_rad * beta_r
        return c_out, r0

    def _compiled_params(self) -> np.ndarray:
        f_mat, g_mat = self._lti()
        n_pose = f_mat.shape[0] - (2 if self.steer_lag_s > 0 else 0)
        # the position integrand varies with the heading and lateral modes (not the lag's)
        self._rho = float(np.max(np.abs(np.linalg.eigvals(f_mat[:n_pose, :n_pose]))))
        self.substeps = min(
            max(1, math.ceil(self._rho * self._dt / linear_zoh.ACCURATE_H_LAMBDA)),
            rk4.MAX_SUBSTEPS,
        )
        c_out, r0 = self._output_map(f_mat, g_mat)
        self._lti_ops = (f_mat, g_mat, c_out)
        p = np.zeros(linear_zoh.N_P)
        p[linear_zoh.P_DT], p[linear_zoh.P_NSUB] = self._dt, self.substeps
        p[linear_zoh.P_VMAX], p[linear_zoh.P_SPEED] = self._speed_limit, self._z[nl.I_VU]
        p[linear_zoh.P_ROLL] = 1.0 if self._roll else 0.0
        p[linear_zoh.P_R0 :] = r0
        return p

    def _work_array(self) -> np.ndarray:
        return linear_zoh.work_array(*self._lti_ops, self._dt / self.substeps)

    def stiffness_per_s(self) -> float:
        """Spectral radius of the heading and lateral modes at the reset speed (1/s)."""
        return self._rho

    def _check_stiffness(self) -> None:
        # the ZOH step is exact at any step: substeps (set at reset) serve accuracy only
        self._checked_speed = abs(float(self._z[nl.I_VU]))

    def _has_roll(self) -> bool:
        return self._roll

    def _state_names(self) -> tuple[str, ...]:
        return nl.bicycle_state_names(self.params, self._roll)

    def _initial_state(self, pose: Pose2D, speed_mps: float) -> np.ndarray:
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            raise InputError(
                "plant",
                "speed_mps",
                f"a linear plant is linearised at the reset speed, which must be > 0, "
                f"got {speed_mps!r}",
            )
        self._ab = (lin.linear3 if self._roll else lin.linear2)(self.vehicle, speed_mps)
        return _initial_body(pose, speed_mps, len(self._state_names()))

    def _steer(self, z: np.ndarray) -> tuple[float, float]:
        if self.steer_lag_s > 0:
            return float(z[self._i_steer]), float(z[self._i_steer + 1])
        return self._steer_cmd

    def _lateral_rates(self, z: np.ndarray) -> np.ndarray:
        a_mat, b_mat = self._ab
        return a_mat @ z[self._lat] + b_mat @ self._steer(z) + self._dist @ self._disturbance

    def _rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        psi, speed, vw = z[nl.I_PSI], z[nl.I_VU], z[nl.I_VW]
        c, s = math.cos(psi), math.sin(psi)
        dz = np.zeros_like(z)
        dz[nl.I_X] = speed * c - vw * s
        dz[nl.I_Y] = speed * s + vw * c
        dz[nl.I_PSI] = z[nl.I_OMEGA]
        dz[self._lat] = self._lateral_rates(z)
        if self.steer_lag_s > 0:
            d_f, d_r = self._steer(z)
            tau = self.steer_lag_s
            dz[self._i_steer] = (self._steer_cmd[0] - d_f) / tau
            dz[self._i_steer + 1] = (self._steer_cmd[1] - d_r) / tau
        return dz  # V_u and the (unused) speed-loop integral stay constant

    def _signals(self, t, z):
        v = self.vehicle
        d_f, d_r = self._steer(z)
        speed, vw, om = float(z[nl.I_VU]), float(z[nl.I_VW]), float(z[nl.I_OMEGA])
        a_y = float(self._lateral_rates(z)[0]) + speed * om
        body = _body_signals(z, d_f, d_r, a_y, self._roll)
        a, b = v.cg_to_front_m, v.cg_to_rear_m
        beta_f = d_f - (vw + a * om) / speed
        beta_r = d_r - (vw - b * om) / speed
        wheels = {
            "wheel_speed_radps": (speed / v.wheel_radius_m,) * 2,
            "wheel_load_n": _axle_loads(v, 0.0),
            "slip_angle_rad": (beta_f, beta_r),
            "lateral_force_n": (
                v.cornering_stiffness_front_n_per_rad * beta_f,
                v.cornering_stiffness_rear_n_per_rad * beta_r,
            ),
        }
        return body, wheels


# --- factories (see concic.plants.PLANT_KINDS) ------------------------------------


def make_nonlinear3_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> BicyclePlant:
    """Nonlinear bicycle 3-DOF with roll (4.26)-(4.33)."""
    return BicyclePlant(vehicle, physics_dt_s, roll=True, **options)


def make_nonlinear2_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> BicyclePlant:
    """Nonlinear bicycle 2-DOF (4.34)-(4.36)."""
    return BicyclePlant(vehicle, physics_dt_s, roll=False, **options)


def make_nonlinear4w_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> FourWheelPlant:
    """Four-wheel model, with wheel inertia (4.1)-(4.21) unless ``wheel_inertia=False``."""
    return FourWheelPlant(vehicle, physics_dt_s, **options)


def make_linear3_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> LinearPlant:
    """Linear 3-DOF with roll (4.41)-(4.43) at the reset speed, plus world pose."""
    return LinearPlant(vehicle, physics_dt_s, roll=True, **options)


def make_linear2_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> LinearPlant:
    """Linear 2-DOF (4.44)-(4.45) at the reset speed, plus world pose."""
    return LinearPlant(vehicle, physics_dt_s, roll=False, **options)


def make_kinematic_plant(vehicle: Vehicle, physics_dt_s: float, **options: Any) -> AnalyticPlant:
    """Kinematic plant of the vehicle's layout (differential drive or steered)."""
    if vehicle.layout is Layout.DIFFDRIVE:
        return DiffDriveKinematicPlant(vehicle, physics_dt_s, **options)
    return KinematicPlant(vehicle, physics_dt_s, **options)
