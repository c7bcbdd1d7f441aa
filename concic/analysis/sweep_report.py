"""The report of a sweep: figures of its results table and global sensitivity indices.

``write_report(DIR)`` reads ``DIR/sweep.json`` and ``DIR/results.parquet`` (a
finished or partial sweep) and writes to ``DIR/report/``:

- ``metric_<name>.png``: the metric against each swept parameter, one panel each
  (failed runs as red crosses on the axis floor, left_path runs hollow);
- ``histograms.png``: the distribution of each metric over the runs with metrics;
- ``failures.png``: where in parameter space runs failed (the first two
  parameters, or the one parameter against the run index);
- ``indices.csv``: global sensitivity indices of each metric to each parameter
  (SALib). ``sobol`` sampling (Saltelli's design) gives Sobol first-order S1
  and total-order ST, computed only when every run of the design has the metric;
  ``random`` and ``latin_hypercube`` give first-order S1 by RBD-FAST (SALib's
  ``rbd_fast``, which takes any sample). A grid gets no indices (its figures say
  it all). Failed runs have no metric and are left out (Sobol: no indices then).

These are global measures over the swept ranges; the thesis's sensitivity
(chapter 6, ``concic sensitivity``) is local: derivatives at the nominal point.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import ParameterError

REPORT_METRICS = (
    "rms_offset_m",
    "max_abs_offset_m",
    "rms_heading_error_rad",
    "settling_time_2cm_s",
    "overshoot_m",
    "max_abs_lateral_accel_mps2",
    "integral_steer_sq_rad2s",
    "path_completion",
)
GOOD_STATUSES = ("completed", "left_path")


@dataclass
class SweepReport:
    """What ``write_report`` found and wrote."""

    name: str
    method: str
    runs_total: int
    rows: int
    statuses: dict[str, int]
    metrics: dict[str, dict[str, float]]  # metric -> mean, p05, p50, p95 over good runs
    indices: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    written: list[Path] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "method": self.method,
            "runs_total": self.runs_total,
            "rows": self.rows,
            "statuses": self.statuses,
            "metrics": self.metrics,
            "indices": self.indices,
            "notes": self.notes,
            "written": [str(p) for p in self.written],
        }


def load(out_dir: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """``sweep.json`` and the results as columns (numpy arrays, NaN for null numbers)."""
    from concic.run.results_table import read_results

    out = Path(out_dir)
    meta_file = out / "sweep.json"
    if not meta_file.is_file():
        raise ParameterError("out_dir", f"{out} holds no sweep (no sweep.json)")
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, ValueError) as err:
        raise ParameterError("out_dir", f"{meta_file} is not readable: {err}") from None
    table = read_results(out)
    if table.num_rows == 0:
        raise ParameterError("out_dir", f"{out} has no finished runs yet")
    table = table.sort_by("index")
    cols: dict[str, np.ndarray] = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        if all(v is None or isinstance(v, int | float) for v in values):
            cols[name] = np.array([np.nan if v is None else v for v in values], dtype=float)
        else:
            cols[name] = np.array(values, dtype=object)
    return meta, cols


def summarize(meta: dict[str, Any], cols: dict[str, np.ndarray]) -> SweepReport:
    status = cols["status"]
    statuses = {str(s): int(np.sum(status == s)) for s in sorted(set(status.tolist()))}
    good = np.isin(status, GOOD_STATUSES)
    metrics = {}
    for m in REPORT_METRICS:
        y = cols[m][good]
        y = y[np.isfinite(y)]
        if len(y):
            p05, p50, p95 = np.percentile(y, [5, 50, 95])
            metrics[m] = {
                "mean": float(np.mean(y)),
                "p05": float(p05),
                "p50": float(p50),
                "p95": float(p95),
            }
    report = SweepReport(
        meta["name"], meta["method"], int(meta["runs_total"]), len(status), statuses, metrics
    )
    report.indices = sensitivity_indices(meta, cols, report.notes)
    return report


def _numeric_parameters(meta: dict[str, Any], cols: dict[str, np.ndarray]) -> list[str]:
    return [p["key"] for p in meta["parameters"] if cols[p["key"]].dtype != object]


def sensitivity_indices(
    meta: dict[str, Any], cols: dict[str, np.ndarray], notes: list[str]
) -> list[dict[str, Any]]:
    """SALib indices per metric and parameter (see the module docstring)."""
    method = meta["method"]
    if method == "grid":
        return []
    keys = _numeric_parameters(meta, cols)
    if len(keys) < len(meta["parameters"]):
        notes.append("parameters with text values are left out of the indices")
    if not keys:
        return []
    x = np.column_stack([cols[k] for k in keys])
    bounds = []
    for j in range(len(keys)):
        lo, hi = float(np.min(x[:, j])), float(np.max(x[:, j]))
        bounds.append([lo, hi if hi > lo else lo + 1.0])
    problem = {"num_vars": len(keys), "names": keys, "bounds": bounds}
    out = []
    for m in REPORT_METRICS:
        y = cols[m].copy()
        y[~np.isin(cols["status"], GOOD_STATUSES)] = np.nan
        if method == "sobol":
            out += _sobol(problem, cols["index"], y, int(meta["runs_total"]), m, notes)
        else:
            out += _rbd_fast(problem, x, y, m, notes, int(meta.get("seed") or 0))
    return out


def _sobol(problem: dict, index: np.ndarray, y: np.ndarray, total: int, metric: str, notes):
    from SALib.analyze import sobol

    if len(y) != total or not np.all(np.isfinite(y)):
        missing = total - int(np.sum(np.isfinite(y)))
        notes.append(f"{metric}: no Sobol indices, {missing} of {total} runs have no value")
        return []
    if np.ptp(y) == 0.0:
        notes.append(f"{metric}: the same in every run, no indices")
        return []
    order = np.argsort(index)
    res = sobol.analyze(problem, y[order], calc_second_order=False, seed=0)
    return [
        {
            "metric": metric,
            "parameter": name,
            "method": "sobol",
            "S1": float(res["S1"][j]),
            "S1_conf": float(res["S1_conf"][j]),
            "ST": float(res["ST"][j]),
            "ST_conf": float(res["ST_conf"][j]),
        }
        for j, name in enumerate(problem["names"])
    ]


def _rbd_fast(problem: dict, x: np.ndarray, y: np.ndarray, metric: str, notes, seed: int):
    from SALib.analyze import rbd_fast

    ok = np.isfinite(y)
    n = int(np.sum(ok))
    if n < 10:
        notes.append(f"{metric}: fewer than 10 runs with a value, no indices")
        return []
    if np.ptp(y[ok]) == 0.0:
        notes.append(f"{metric}: the same in every run, no indices")
        return []
    harmonics = 10 if n >= 64 else 4  # RBD-FAST needs well over 2 M samples
    res = rbd_fast.analyze(problem, x[ok], y[ok], M=harmonics, num_resamples=20, seed=seed)
    return [
        {
            "metric": metric,
            "parameter": name,
            "method": "rbd_fast",
            "S1": float(res["S1"][j]),
            "S1_conf": float(res["S1_conf"][j]),
        }
        for j, name in enumerate(problem["names"])
    ]


# --- writing ----------------------------------------------------------------------------


def write_report(out_dir: str | Path) -> SweepReport:
    meta, cols = load(out_dir)
    report = summarize(meta, cols)
    folder = Path(out_dir) / "report"
    folder.mkdir(parents=True, exist_ok=True)
    report.written += _metric_figures(meta, cols, folder)
    report.written.append(_histograms(cols, folder, meta["name"]))
    report.written.append(_failure_map(meta, cols, folder))
    if report.indices:
        report.written.append(_indices_csv(report.indices, folder))
    summary = folder / "report.json"
    summary.write_text(json.dumps(report.to_dict(), indent=2, default=str) + "\n")
    report.written.append(summary)
    return report


def _param_axis(cols: dict[str, np.ndarray], key: str) -> tuple[np.ndarray, list[str] | None]:
    """Numbers to plot a parameter on; text values as categories 0, 1, ..."""
    v = cols[key]
    if v.dtype != object:
        return v, None
    labels = sorted({str(s) for s in v})
    return np.array([labels.index(str(s)) for s in v], dtype=float), labels


def _metric_figures(meta: dict[str, Any], cols: dict[str, np.ndarray], folder: Path) -> list:
    from matplotlib.figure import Figure

    keys = [p["key"] for p in meta["parameters"]]
    status = cols["status"]
    completed = status == "completed"
    left = status == "left_path"
    failed = ~np.isin(status, GOOD_STATUSES)
    paths = []
    for m in REPORT_METRICS:
        y = cols[m]
        if not np.any(np.isfinite(y)):
            continue
        fig = Figure(figsize=(4.2 * len(keys), 3.4), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(keys)))
        floor = float(np.nanmin(y)) if np.any(np.isfinite(y)) else 0.0
        for ax, key in zip(axes, keys, strict=True):
            x, labels = _param_axis(cols, key)
            ax.plot(x[completed], y[completed], "o", ms=4, color="C0", label="completed")
            if np.any(left):
                ax.plot(x[left], y[left], "o", ms=5, mfc="none", color="C1", label="left_path")
            if np.any(failed):
                ax.plot(x[failed], np.full(int(failed.sum()), floor), "x", color="C3",
                        label="failed")  # fmt: skip
            if labels is not None:
                ax.set_xticks(range(len(labels)), labels)
            ax.set_xlabel(key)
            ax.set_ylabel(m)
        axes[0].legend(fontsize="x-small")
        fig.suptitle(f"{meta['name']}: {m}")
        path = folder / f"metric_{m}.png"
        fig.savefig(path, dpi=80)
        paths.append(path)
    return paths


def _histograms(cols: dict[str, np.ndarray], folder: Path, name: str) -> Path:
    from matplotlib.figure import Figure

    good = np.isin(cols["status"], GOOD_STATUSES)
    shown = [m for m in REPORT_METRICS if np.any(np.isfinite(cols[m][good]))]
    n = max(1, len(shown))
    ncols = min(4, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.6 * ncols, 2.8 * nrows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    for ax, m in zip(axes, shown, strict=False):
        y = cols[m][good]
        ax.hist(y[np.isfinite(y)], bins=20, color="C0")
        ax.set_xlabel(m)
    for ax in axes[len(shown) :]:
        ax.set_visible(False)
    fig.suptitle(f"{name}: distribution of the metrics over {int(good.sum())} runs")
    path = folder / "histograms.png"
    fig.savefig(path, dpi=80)
    return path


def _failure_map(meta: dict[str, Any], cols: dict[str, np.ndarray], folder: Path) -> Path:
    from matplotlib.figure import Figure

    keys = [p["key"] for p in meta["parameters"]]
    status = cols["status"]
    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    ax = fig.subplots()
    if len(keys) >= 2:
        x, xl = _param_axis(cols, keys[0])
        y, yl = _param_axis(cols, keys[1])
        ax.set_xlabel(keys[0])
        ax.set_ylabel(keys[1])
    else:
        x, xl = _param_axis(cols, keys[0])
        y, yl = cols["index"], None
        ax.set_xlabel(keys[0])
        ax.set_ylabel("run index")
    for k, s in enumerate(sorted(set(status.tolist()))):
        sel = status == s
        marker = "o" if s in GOOD_STATUSES else "x"
        ax.plot(x[sel], y[sel], marker, ms=5, color=f"C{k}", label=f"{s} ({int(sel.sum())})")
    if xl is not None:
        ax.set_xticks(range(len(xl)), xl)
    if yl is not None:
        ax.set_yticks(range(len(yl)), yl)
    ax.legend(fontsize="x-small")
    ax.set_title(f"{meta['name']}: run status over the swept parameters")
    path = folder / "failures.png"
    fig.savefig(path, dpi=80)
    return path


def _indices_csv(indices: list[dict[str, Any]], folder: Path) -> Path:
    import csv

    columns = ["metric", "parameter", "method", "S1", "S1_conf", "ST", "ST_conf"]
    path = folder / "indices.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, columns)
        w.writeheader()
        for row in indices:
            w.writerow(row)
    return path


def format_report(report: SweepReport) -> str:
    lines = [
        f"{report.name}: {report.rows} of {report.runs_total} runs in the table ({report.method})",
        "  status: " + ", ".join(f"{s} {n}" for s, n in report.statuses.items()),
    ]
    if report.metrics:
        lines.append(f"  {'metric':<28}{'mean':>11}{'p05':>11}{'p50':>11}{'p95':>11}")
        for m, q in report.metrics.items():
            cells = "".join(f"{q[k]:>11.4g}" for k in ("mean", "p05", "p50", "p95"))
            lines.append(f"  {m:<28}{cells}")
    if report.indices:
        first = report.indices[0]["method"]
        head = "S1, ST (Sobol)" if first == "sobol" else "S1 (RBD-FAST)"
        lines.append(f"  global sensitivity, {head}:")
        for row in report.indices:
            if row["method"] == "sobol":
                cell = f"S1 {row['S1']:6.3f}  ST {row['ST']:6.3f}"
            else:
                cell = f"S1 {row['S1']:6.3f} +- {row['S1_conf']:.3f}"
            lines.append(f"    {row['metric']:<28}{row['parameter']:<48}{cell}")
    lines += [f"  note: {n}" for n in report.notes]
    return "\n".join(lines)
