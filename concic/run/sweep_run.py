"""Run a sweep on the executor; one row per run in ``DIR/results.parquet``, resumable.

``run_sweep(sweep_file, out_dir)`` validates every run first (a bad sweep
writes nothing), skips runs whose scenario hash is already in the table, and
appends a row as each run finishes (short runs go to the workers in chunks, see
``concic.run.chunking``: a chunk's rows arrive together): the swept values, status and reason, seed,
wall time, worker, the metrics (null unless the run completed or left the path)
and the hash. A run that diverges, raises, times out or loses its worker is a
row, never a halted sweep. ``DIR/sweep.json`` describes the sweep for
``concic sweep-report``; a traceback goes to ``DIR/errors/<index>-<hash>.txt``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from concic.core.errors import InputError
from concic.run import results_table
from concic.run.chunking import Chunking
from concic.run.executor import Executor, Outcome, Task
from concic.run.sweep import RunSpec, Sweep, expand, load_sweep

# a run that fails to give tracking metrics (the rest are tracking results, even left_path)
FAILED_STATUSES = ("diverged", "error", "timeout", "invalid", "interrupted")


def run_one(spec: RunSpec, record_dir: str | None) -> dict[str, Any]:
    """Worker: rebuild the scenario and run it; the row's status, reason and metrics."""
    from concic.run.runner import run_scenario
    from concic.run.scenario import scenario_from_mapping

    # validated on the client already: skip the controller and path checks
    scenario = scenario_from_mapping(spec.scenario_data, spec.name, check_refs=False)
    try:
        if record_dir is None:
            result = run_scenario(scenario, record=False, figures=False)
            recording = None
        else:
            folder = Path(record_dir) / f"{spec.index:06d}-{spec.scenario_hash}"
            result = run_scenario(scenario, out_dir=folder, record=True, figures=False)
            recording = str(result.run_dir / "run.rrd")
    except InputError as err:  # refused when the run starts (the plant, say)
        return {"status": "invalid", "reason": str(err)}
    row = {"status": result.status, "reason": result.reason, "recording": recording}
    if result.status in results_table.METRIC_STATUSES:
        for metric in results_table.METRICS:
            value = result.summary.get(metric)
            ok = isinstance(value, int | float) and math.isfinite(value)
            row[metric] = float(value) if ok else None
    return row


def _describe(sweep: Sweep, runs: Sequence[RunSpec]) -> dict[str, Any]:
    return {
        "name": sweep.name,
        "source": sweep.source,
        "description": sweep.description,
        "scenario": str(sweep.base_file),
        "method": sweep.sampling.method,
        "samples": sweep.sampling.samples,
        "seed": sweep.sampling.seed,
        "runs_total": len(runs),
        "parameters": [
            {
                "key": p.key,
                "values": list(p.values),
                "low": p.low,
                "high": p.high,
                "distribution": p.distribution,
                "mean": p.mean,
                "std": p.std,
                "relative": p.relative,
            }
            for p in sweep.parameters
        ],
        "metrics": list(results_table.METRICS),
        "table": results_table.TABLE_NAME,
    }


def _check_same_sweep(out: Path, description: Mapping[str, Any]) -> None:
    meta = out / "sweep.json"
    if not meta.is_file():
        return
    try:
        old = json.loads(meta.read_text())
    except (OSError, ValueError):
        return
    old_keys = [p.get("key") for p in old.get("parameters", [])]
    new_keys = [p["key"] for p in description["parameters"]]
    if old_keys != new_keys:
        raise InputError(
            str(out),
            "results",
            f"holds a sweep of {', '.join(map(str, old_keys))}; this one sweeps "
            f"{', '.join(new_keys)}: give another --out",
        )


def run_sweep(
    sweep: Sweep | str | Path,
    out_dir: str | Path,
    *,
    overrides: Sequence[str] = (),
    workers: int | None = None,
    scheduler: str | None = None,
    record: bool = False,
    time_limit_s: float | None = None,
    progress: bool = False,
    on_start: Callable[[Executor], None] | None = None,
    on_row: Callable[[dict[str, Any], Executor], None] | None = None,
    chunking: Chunking | None = None,
) -> dict[str, Any]:
    """Run the sweep's missing runs; the counts ``runs_total``, ``runs_done``,
    ``runs_skipped``, ``runs_failed`` and ``results`` (the table's path).

    ``on_start(executor)`` (the dashboard is up) and ``on_row(row, executor)`` are hooks
    for the CLI and tests. ``chunking`` sets how many runs one Dask task carries (default:
    adaptive, see ``concic.run.chunking``); it changes no row but the wall times and
    workers. The local cluster's workers are spawned processes: a script that
    calls this must do so under ``if __name__ == "__main__":`` (a notebook need not).
    Ctrl-C raises KeyboardInterrupt once the finished rows are written (rerunning resumes).
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep, overrides)
    elif overrides:
        raise InputError(sweep.source, "set", "apply overrides when loading the sweep")
    runs = expand(sweep)  # every refusal happens here, before anything is written
    out = Path(out_dir)
    description = _describe(sweep, runs)
    _check_same_sweep(out, description)
    executor = Executor(
        workers,
        scheduler,
        time_limit_s,
        progress=progress,
        label="runs",
        warm_up=Task("warm-up", run_one, (_short(runs[0]), None)) if runs else None,
        chunking=chunking,
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(description, indent=2, default=str) + "\n")
    done = results_table.done_hashes(out)
    todo = [r for r in runs if r.scenario_hash not in done]
    types = {key: results_table.value_type([r.values[key] for r in runs]) for key in sweep.keys}
    writer = results_table.ResultsWriter(out, results_table.schema(types))
    by_key = {f"run-{r.index}-{r.scenario_hash}": r for r in todo}
    record_dir = str((out / "runs").resolve()) if record else None
    counts = {"done": 0, "failed": 0}

    def on_outcome(outcome: Outcome) -> bool:
        spec = by_key[outcome.key]
        row: dict[str, Any] = {
            "index": spec.index,
            "scenario_hash": spec.scenario_hash,
            "seed": spec.seed,
            "wall_time_s": outcome.wall_time_s,
            "worker": outcome.worker,
            **{k: _cell(spec.values[k]) for k in sweep.keys},
        }
        if outcome.status == "ok":
            row.update(outcome.value)
        elif outcome.status == "interrupted" and isinstance(outcome.value, dict):
            row.update(outcome.value)
        else:
            row.update(status=outcome.status, reason=str(outcome.value))
        if outcome.detail:
            errors = out / "errors"
            errors.mkdir(exist_ok=True)
            trace = errors / f"{spec.index:06d}-{spec.scenario_hash}.txt"
            trace.write_text(outcome.detail)
            row["reason"] = f"{row['reason']} (traceback: {trace})"
        if row["status"] == "interrupted":
            return True  # not a row: the rerun does it again
        writer.add(row)
        failed = row["status"] in FAILED_STATUSES
        counts["done"] += 1
        counts["failed"] += failed
        if on_row is not None:
            on_row(row, executor)
        return failed

    tasks = [Task(key, run_one, (spec, record_dir)) for key, spec in by_key.items()]
    try:
        if todo:
            with executor:
                if on_start is not None:
                    on_start(executor)
                executor.run(tasks, on_outcome)
    finally:
        writer.flush()
    results_table.compact(out)
    return {
        "runs_total": len(runs),
        "runs_done": counts["done"],
        "runs_skipped": len(runs) - len(todo),
        "runs_failed": counts["failed"],
        "results": str(out / results_table.TABLE_NAME),
    }


def _short(spec: RunSpec) -> RunSpec:
    """The run cut to two control steps: the same plant and controller, in no time."""
    import dataclasses

    data = dict(spec.scenario_data)
    sim = dict(data["simulation"])
    sim["duration_s"] = 2 * sim.get("control_dt_s", 0.01)
    data["simulation"] = sim
    return dataclasses.replace(spec, scenario_data=data)


def _cell(value: Any) -> Any:
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return float(value)
    return str(value)
