"""Pole-zero and eigenvalue loci against forward speed (thesis section 5.3-5.4).

- Pole-zero loci of the 2-DOF (5.19)-(5.22) and 3-DOF (4.41)-(4.43) models for
  every steer input -> {lateral speed, yaw rate, roll} pair (figures 5.1-5.4);
  with a small roll number (5.17) a complex zero pair sits on the roll pole
  pair, both near the roots of F(s) = I_x s^2 + D_phi s + (K_phi - M_s g h)
  (5.18).
- Eigenvalue loci with the velocity constant and yaw eigenvalue (5.24)-(5.26)
  overlaid (figures 5.5-5.17).
- Closed forms the loci are checked against: the speed where the 2-DOF real
  poles split into a complex pair (discriminant of (5.16)) and the critical
  speed sqrt(-1/A_s) of an oversteering vehicle.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from concic.analysis.characterize import (
    TF_OUTPUTS,
    check_layout,
    steer_inputs,
    tf_entry,
    velocity_constant_per_s,
    yaw_eigenvalue_per_s,
)
from concic.core.errors import ParameterError
from concic.core.units import GRAVITY_MPS2
from concic.dynamics.linear import INPUTS_2, linear2, linear3
from concic.vehicles import Vehicle

MAX_SPEED_POINTS = 2000

_SPEEDS_RE = re.compile(r"^\s*([^:]+):([^:]+):([^:]+)\s*$")


def parse_speeds(spec: str, parameter: str = "speeds") -> np.ndarray:
    """START:STOP:N -> N speeds from START to STOP inclusive, 0 < START < STOP, 2 <= N."""
    allowed = (
        f"must be START:STOP:N with 0 < START < STOP (m/s) and an integer "
        f"2 <= N <= {MAX_SPEED_POINTS}, got {spec!r}"
    )
    match = _SPEEDS_RE.match(spec or "")
    if not match:
        raise ParameterError(parameter, allowed)
    try:
        start, stop = float(match[1]), float(match[2])
        n = int(match[3])
    except ValueError:
        raise ParameterError(parameter, allowed) from None
    if not (math.isfinite(start) and math.isfinite(stop) and 0 < start < stop):
        raise ParameterError(parameter, allowed)
    if not 2 <= n <= MAX_SPEED_POINTS:
        raise ParameterError(parameter, allowed)
    return np.linspace(start, stop, n)


def default_speeds(v: Vehicle, n: int = 60) -> np.ndarray:
    """From a tenth of the nominal speed to beyond the critical speed (or to the maximum)."""
    stop = v.max_speed_mps
    if v.critical_speed_mps is not None:
        stop = max(stop, 1.3 * v.critical_speed_mps)
    return np.linspace(0.1 * v.nominal_speed_mps, stop, n)


# --- loci -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairLocus:
    """Poles and zeros of one input-output pair of one model at each speed."""

    model: str  # "2dof" | "3dof"
    input: str
    output: str
    speeds_mps: np.ndarray
    poles: tuple[np.ndarray, ...]  # complex roots per speed
    zeros: tuple[np.ndarray, ...]


def pole_zero_loci(v: Vehicle, speeds_mps: np.ndarray) -> list[PairLocus]:
    """Every model x steer input x output pair (roll only in the 3-DOF model)."""
    check_layout(v)
    loci = []
    for model, builder in (("2dof", linear2), ("3dof", linear3)):
        mats = [builder(v, float(s)) for s in speeds_mps]
        for inp in steer_inputs(v):
            col = INPUTS_2.index(inp)
            for out_name, idx in TF_OUTPUTS.items():
                if idx >= mats[0][0].shape[0]:
                    continue
                entries = [tf_entry(a, b[:, col], idx) for a, b in mats]
                loci.append(
                    PairLocus(
                        model=model,
                        input=inp,
                        output=out_name,
                        speeds_mps=np.asarray(speeds_mps, dtype=float),
                        poles=tuple(_complex(e["poles"]) for e in entries),
                        zeros=tuple(_complex(e["zeros"]) for e in entries),
                    )
                )
    return loci


def _complex(pairs) -> np.ndarray:
    return np.array([complex(re_, im) for re_, im in pairs], dtype=complex)


@dataclass(frozen=True)
class EigenLoci:
    speeds_mps: np.ndarray
    eig_2dof: np.ndarray  # (n_speeds, 2) complex, each row sorted by (real, imag)
    eig_3dof: np.ndarray  # (n_speeds, 4)
    velocity_constant_per_s: np.ndarray
    yaw_eigenvalue_per_s: np.ndarray


def eigen_loci(v: Vehicle, speeds_mps: np.ndarray) -> EigenLoci:
    check_layout(v)
    speeds = np.asarray(speeds_mps, dtype=float)

    def eig(builder):
        rows = [np.linalg.eigvals(builder(v, float(s))[0]) for s in speeds]
        return np.array([sorted(r, key=lambda z: (z.real, z.imag)) for r in rows])

    return EigenLoci(
        speeds_mps=speeds,
        eig_2dof=eig(linear2),
        eig_3dof=eig(linear3),
        velocity_constant_per_s=np.array([velocity_constant_per_s(v, s) for s in speeds]),
        yaw_eigenvalue_per_s=np.array([yaw_eigenvalue_per_s(v, s) for s in speeds]),
    )


# --- closed forms and what the loci show ----------------------------------------------------


def split_speed_mps(v: Vehicle) -> float | None:
    """Speed where the 2-DOF real poles meet and split into a complex pair, or None.

    The discriminant of (5.16) (times M I_z V^2) is
    V^2 [beta_0^2 - 4 M I_z C_f C_r L^2 - 4 M^2 I_z (b C_r - a C_f) V^2]
    with beta_0 = I_z (C_f + C_r) + M (a^2 C_f + b^2 C_r); it changes sign once,
    for an understeering vehicle whose poles are real at low speed.
    """
    m, i_z = v.mass_kg, v.yaw_inertia_kgm2
    a, b = v.cg_to_front_m, v.cg_to_rear_m
    c_f, c_r = v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad
    beta0 = i_z * (c_f + c_r) + m * (a * a * c_f + b * b * c_r)
    low_speed = beta0**2 - 4 * m * i_z * c_f * c_r * v.wheelbase_m**2
    k = v.understeer_moment_n_per_rad
    if low_speed <= 0 or k <= 0:
        return None
    return math.sqrt(low_speed / (4 * m * m * i_z * k))


def first_complex_speed(speeds_mps: np.ndarray, eig: np.ndarray, tol: float = 1e-9) -> float | None:
    """First speed of the grid at which the eigenvalues include a complex pair."""
    scale = np.max(np.abs(eig), axis=1)
    complex_rows = np.max(np.abs(eig.imag), axis=1) > tol * scale
    idx = np.flatnonzero(complex_rows)
    return float(speeds_mps[idx[0]]) if idx.size else None


def rhp_crossing_speed(speeds_mps: np.ndarray, eig: np.ndarray) -> float | None:
    """Speed where the rightmost eigenvalue crosses into the RHP, interpolated linearly."""
    top = np.max(eig.real, axis=1)
    idx = np.flatnonzero((top[:-1] < 0) & (top[1:] >= 0))
    if not idx.size:
        return None
    i = idx[0]
    s0, s1, y0, y1 = speeds_mps[i], speeds_mps[i + 1], top[i], top[i + 1]
    return float(s0 - y0 * (s1 - s0) / (y1 - y0))


def roll_factor_roots(v: Vehicle) -> np.ndarray:
    """Roots of F(s) = I_x s^2 + D_phi s + (K_phi - M_s g h) (5.18)."""
    k_eff = v.roll_stiffness_nm_per_rad - v.sprung_mass_kg * GRAVITY_MPS2 * v.roll_arm_m
    return np.roots([v.roll_inertia_kgm2, v.roll_damping_nms_per_rad, k_eff])


def roll_cancellation(v: Vehicle, speed_mps: float) -> dict[str, dict[str, float]]:
    """Per 3-DOF pair: |roll pole - nearest zero| / |roll pole| (0 = exact cancellation).

    The roll pole is the upper-half-plane 3-DOF pole nearest the root of F(s)
    (5.18). Only lateral speed and yaw rate are listed: the roll output's own
    transfer function keeps its roll poles (nothing to cancel them).
    """
    check_layout(v)
    a3, b3 = linear3(v, speed_mps)
    f_root = next(r for r in roll_factor_roots(v) if r.imag >= 0)
    out: dict[str, dict[str, float]] = {}
    for inp in steer_inputs(v):
        col = INPUTS_2.index(inp)
        per: dict[str, float] = {}
        for out_name in ("lateral_speed_mps", "yaw_rate_radps"):
            e = tf_entry(a3, b3[:, col], TF_OUTPUTS[out_name])
            poles, zeros = _complex(e["poles"]), _complex(e["zeros"])
            pole = poles[np.argmin(np.abs(poles - f_root))]
            per[out_name] = (
                float(np.min(np.abs(zeros - pole)) / abs(pole)) if zeros.size else math.inf
            )
        out[inp] = per
    return out


# --- output ---------------------------------------------------------------------------------


def write_csv(out_dir: Path, pz: list[PairLocus], eig: EigenLoci) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    pz_path = out_dir / "pole_zero_loci.csv"
    with pz_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["model", "input", "output", "speed_mps", "kind", "real", "imag"])
        for locus in pz:
            for s, poles, zeros in zip(locus.speeds_mps, locus.poles, locus.zeros, strict=True):
                for kind, roots in (("pole", poles), ("zero", zeros)):
                    for z in roots:
                        head = [locus.model, locus.input, locus.output, f"{s:.6g}", kind]
                        w.writerow([*head, repr(float(z.real)), repr(float(z.imag))])
    eig_path = out_dir / "eigen_loci.csv"
    with eig_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        head = ["speed_mps", "velocity_constant_per_s", "yaw_eigenvalue_per_s"]
        for model, arr in (("2dof", eig.eig_2dof), ("3dof", eig.eig_3dof)):
            for k in range(arr.shape[1]):
                head += [f"eig_{model}_{k + 1}_real", f"eig_{model}_{k + 1}_imag"]
        w.writerow(head)
        for i, s in enumerate(eig.speeds_mps):
            row = [s, eig.velocity_constant_per_s[i], eig.yaw_eigenvalue_per_s[i]]
            for arr in (eig.eig_2dof, eig.eig_3dof):
                for z in arr[i]:
                    row += [z.real, z.imag]
            w.writerow([repr(float(x)) for x in row])
    return [pz_path, eig_path]


def write_figures(out_dir: Path, v: Vehicle, pz: list[PairLocus], eig: EigenLoci) -> list[Path]:
    """PNG figures: one pole-zero figure per pair (2-DOF | 3-DOF), one eigenvalue figure."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    speeds = eig.speeds_mps
    norm = Normalize(vmin=float(speeds[0]), vmax=float(speeds[-1]))
    by_pair: dict[tuple[str, str], dict[str, PairLocus]] = {}
    for locus in pz:
        by_pair.setdefault((locus.input, locus.output), {})[locus.model] = locus
    for (inp, out_name), models in by_pair.items():
        fig = Figure(figsize=(5.5 * len(models) + 1.0, 4.5), layout="constrained")
        axes = fig.subplots(
            1,
            len(models),
            squeeze=False,
            sharex=True,
            sharey=True,
        )
        for ax, model in zip(axes[0], ("2dof", "3dof")[-len(models) :], strict=True):
            locus = models[model]
            for s, poles, zeros in zip(locus.speeds_mps, locus.poles, locus.zeros, strict=True):
                c = colormaps["viridis"](norm(s))
                ax.scatter(poles.real, poles.imag, marker="x", s=18, color=c)
                ax.scatter(zeros.real, zeros.imag, marker="o", s=18, facecolors="none", color=c)
            ax.axvline(0, color="0.6", lw=0.8)
            ax.axhline(0, color="0.6", lw=0.8)
            ax.set_title(f"{model.upper()}: {inp} -> {out_name}")
            ax.set_xlabel("real [1/s]")
            ax.set_ylabel("imag [rad/s]")
        sm = ScalarMappable(norm=norm, cmap="viridis")
        fig.colorbar(sm, ax=axes[0].tolist(), label="speed [m/s]  (x pole, o zero)")
        fig.suptitle(f"{v.name}: pole-zero loci (thesis figs 5.1-5.4)")
        path = out_dir / f"pz_{inp.removesuffix('_rad')}_{out_name}.png"
        fig.savefig(path, dpi=90)
        paths.append(path)

    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax_c, ax_r = fig.subplots(1, 2)
    for arr, marker, label in ((eig.eig_2dof, "x", "2-DOF"), (eig.eig_3dof, "+", "3-DOF")):
        for k in range(arr.shape[1]):
            ax_c.scatter(
                arr[:, k].real,
                arr[:, k].imag,
                c=speeds,
                cmap="viridis",
                norm=norm,
                marker=marker,
                s=16,
                label=label if k == 0 else None,
            )
            ax_r.plot(
                speeds, arr[:, k].real, marker, ms=3, color="C0" if label == "2-DOF" else "C2"
            )
    ax_c.axvline(0, color="0.6", lw=0.8)
    ax_c.set_xlabel("real [1/s]")
    ax_c.set_ylabel("imag [rad/s]")
    ax_c.set_title("eigenvalue loci (colour: speed)")
    ax_c.legend()
    ax_r.plot(speeds, eig.velocity_constant_per_s, "-", color="C3", label="velocity constant λ_v")
    ax_r.plot(speeds, eig.yaw_eigenvalue_per_s, "--", color="C1", label="yaw eigenvalue λ_y")
    ax_r.plot([], [], "x", color="C0", label="2-DOF eigenvalues (real part)")
    ax_r.plot([], [], "+", color="C2", label="3-DOF eigenvalues (real part)")
    ax_r.axhline(0, color="0.6", lw=0.8)
    lo = min(float(np.min(eig.velocity_constant_per_s[len(speeds) // 10 :])), -1.0)
    ax_r.set_ylim(3 * lo, max(1.0, 1.2 * float(np.max(eig.eig_2dof.real))))
    ax_r.set_xlabel("speed [m/s]")
    ax_r.set_ylabel("real part [1/s]")
    ax_r.set_title("real parts vs speed with λ_v, λ_y (figs 5.5-5.17)")
    ax_r.legend(fontsize=8)
    fig.suptitle(f"{v.name} ({v.steer_class})")
    path = out_dir / "eigen_loci.png"
    fig.savefig(path, dpi=90)
    paths.append(path)
    return paths
