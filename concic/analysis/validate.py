"""Validate the analytical models against a measured log, as ``compare`` does against MuJoCo.

Every model is replayed with the log's measured steering angles (the wheels' own,
so no steering lag is added) and speed: ``linear3`` and ``linear2`` at the log's mean
speed through ``concic.analysis.identify.simulate``; ``nonlinear3``, ``nonlinear2`` and
``nonlinear4w`` as plants (``concic.plants.make_plant``) with the logged speed as
their speed command. The error measures and the verdict are ``concic.analysis.compare``'s
(``output_metrics``, ``Tolerance``, ``reference_scales``) applied to the outputs the log
holds (yaw rate, roll; lateral acceleration is reported, not judged, as in ``compare``);
a log is not a step or a sine, so there is no steady-state value and only the transient
RMS bounds decide. Beside the verdict: what the vehicle's roll number (5.17) and yaw
numbers say it needs (``concic.analysis.characterize``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from concic.analysis import compare as cmp
from concic.analysis.identify import ModelSpec, nrmse, simulate
from concic.core.errors import ParameterError
from concic.core.types import BODY_SIGNALS, Pose2D, SteerCommand, signal_names
from concic.io.logs import VehicleLog
from concic.vehicles import Vehicle

MODELS = ("nonlinear4w", "nonlinear3", "nonlinear2", "linear3", "linear2")
OUTPUTS = ("yaw_rate_radps", "lateral_accel_mps2", "roll_rad")
_NO_ROLL = ("nonlinear2", "linear2")


def predict(v: Vehicle, kind: str, log: VehicleLog) -> dict[str, np.ndarray]:
    """The model's outputs on the log's time grid, driven by the log's steering and speed."""
    steer = np.column_stack([log["steer_front_rad"], log["steer_rear_rad"]])
    if kind in ("linear3", "linear2"):
        outs = ["yaw_rate_radps", "lateral_accel_mps2"] + (
            ["roll_rad"] if kind == "linear3" else []
        )
        speed = float(np.mean(log["speed_mps"]))
        y, _ = simulate(v, ModelSpec(kind, lag=False), speed, log.time_s, steer, outs)
        return {o: y[:, i] for i, o in enumerate(outs)}
    from concic.plants import make_plant

    plant = make_plant(kind, v, log.dt_s, steer_lag=False)
    speed = log["speed_mps"]
    rows = np.empty((len(log.time_s), len(BODY_SIGNALS)))
    state = plant.reset(Pose2D(), float(speed[0]))
    rows[0] = [float(getattr(state, s)) for s in BODY_SIGNALS]
    out = np.empty((1, len(signal_names(plant.wheel_names))))
    # the interval's mean steering (the logged angles are samples of a continuous signal)
    mid = 0.5 * (steer[:-1] + steer[1:])
    for k in range(len(log.time_s) - 1):
        cmd = SteerCommand(float(mid[k, 0]), float(mid[k, 1]), speed_mps=float(speed[k + 1]))
        plant.step(cmd, 1, out=out)
        rows[k + 1] = out[0, : len(BODY_SIGNALS)]
    names = ["yaw_rate_radps", "lateral_accel_mps2"] + ([] if kind in _NO_ROLL else ["roll_rad"])
    return {o: rows[:, BODY_SIGNALS.index(o)] for o in names}


@dataclass(frozen=True)
class Validation:
    vehicle: Vehicle
    log: VehicleLog
    predictions: dict[str, dict[str, np.ndarray]]
    metrics: dict[str, dict[str, dict[str, Any]]]  # model -> output -> compare's metrics
    adequate: dict[str, bool]
    failed: dict[str, tuple[str, ...]]
    tolerance: cmp.Tolerance
    characterisation: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle.name,
            "log": self.log.source,
            "samples": len(self.log.time_s),
            "tolerance_rms_over_peak": self.tolerance.rms_over_peak,
            "adequate_models": [m for m, ok in self.adequate.items() if ok],
            "models": {
                m: {"adequate": self.adequate[m], "failed": list(self.failed[m]), "outputs": per}
                for m, per in self.metrics.items()
            },
            "characterisation": self.characterisation,
        }


def validate(
    v: Vehicle,
    log: VehicleLog,
    models: tuple[str, ...] | None = None,
    tolerance: cmp.Tolerance | None = None,
) -> Validation:
    """Every model against the log: compare's error measures and verdict per model."""
    from concic.analysis.characterize import recommend

    tolerance = tolerance or cmp.Tolerance()
    models = tuple(models or MODELS)
    bad = [m for m in models if m not in MODELS]
    if bad:
        raise ParameterError("models", f"must be among {', '.join(MODELS)}, got {bad[0]!r}")
    speed = float(np.mean(log["speed_mps"]))
    if not speed > 0:
        raise ParameterError("data", "the log's mean speed must be > 0 (forward driving)")
    steer = np.column_stack([log["steer_front_rad"], log["steer_rear_rad"]])
    duration = float(log.time_s[-1] - log.time_s[0])
    # no steady state in a log: steady_from_s None leaves only the transient measures
    manoeuvre = cmp.Manoeuvre("log", "front", float(np.max(np.abs(steer))), speed, 0.0, duration)
    scales = cmp.reference_scales(v, manoeuvre)
    predictions, metrics, adequate, failed = {}, {}, {}, {}
    for kind in models:
        pred = predict(v, kind, log)
        predictions[kind] = pred
        per: dict[str, dict[str, Any]] = {}
        for o in OUTPUTS:
            if o not in pred or not log.has(o):
                continue
            measured = log[o]
            per[o] = cmp.output_metrics(manoeuvre, log.time_s, measured, pred[o], scales.get(o))
            fit = nrmse(measured, pred[o])
            per[o]["fit_percent"] = 100.0 * (1.0 - fit) if math.isfinite(fit) else None
        fails = []
        for output, metric, bound in tolerance.checks():
            value = per.get(output, {}).get(metric)
            if value is not None and not abs(value) <= bound:
                fails.append(f"{output}:{metric}")
        metrics[kind], failed[kind], adequate[kind] = per, tuple(fails), not fails
    rec = recommend(v, speed)
    characterisation = {
        "speed_mps": speed,
        "steer_class": v.steer_class,
        "stability_factor_s2_per_m2": v.stability_factor_s2_per_m2,
        **rec.to_dict(),
    }
    return Validation(v, log, predictions, metrics, adequate, failed, tolerance, characterisation)


def format_report(val: Validation) -> str:
    lines = [
        f"{val.vehicle.name} against {val.log.source} ({len(val.log.time_s)} samples): "
        f"RMS error over the logged peak, bound {100 * val.tolerance.rms_over_peak:g} %",
        f"  {'model':<13}{'yaw rate':>10}{'lat accel':>11}{'roll':>9}{'fit % yaw':>11}  verdict",
    ]
    for kind, per in val.metrics.items():

        def pct(o: str, per: dict = per) -> str:
            m = per.get(o)
            return (
                f"{100 * m['rms_over_peak']:.2f}%" if m and m["rms_over_peak"] is not None else "-"
            )

        fit = per.get("yaw_rate_radps", {}).get("fit_percent")
        verdict = (
            "adequate" if val.adequate[kind] else "not adequate: " + ", ".join(val.failed[kind])
        )
        lines.append(
            f"  {kind:<13}{pct('yaw_rate_radps'):>10}{pct('lateral_accel_mps2'):>11}"
            f"{pct('roll_rad'):>9}{(f'{fit:.2f}' if fit is not None else '-'):>11}  {verdict}"
        )
    c = val.characterisation
    lines.append(
        f"  the vehicle's numbers: roll number {c['roll_number']:.3g} (3-DOF above "
        f"{c['roll_number_limit']:g}), {c['steer_class']}, recommended: {c['model']}"
    )
    return "\n".join(lines)


def write_figures(val: Validation, out_dir: str | Path) -> list[Path]:
    from concic.io.figures import save_figure, time_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for o in OUTPUTS:
        if not val.log.has(o):
            continue
        fig, ax = time_figure(f"{val.vehicle.name}: models against the log", o)
        ax.plot(val.log.time_s, val.log[o], "k-", lw=1.2, label="log")
        for kind, pred in val.predictions.items():
            if o in pred:
                ax.plot(val.log.time_s, pred[o], lw=0.9, label=kind)
        ax.legend(loc="best")
        paths.append(save_figure(fig, out_dir / f"validate_{o}.png"))
    return paths
