"""Chunked sweeps: how many runs one Dask task carries, and that chunking changes nothing a
run computes, nor how a failing run is reported: its chunk-mates run on."""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path

import pytest
from _scenarios import SWEEP_BASE

from concic.core.errors import InputError
from concic.run.chunking import Chunking

# --- chunk sizes (no cluster) ---------------------------------------------------------------


def test_chunk_size_fills_the_target_time_and_shrinks_towards_the_end() -> None:
    c = Chunking(target_s=0.25, max_runs=64)
    assert c.size(40, 2, None) == 1  # nothing measured yet: one run
    assert c.size(1000, 2, 0.04) == 6  # floor(0.25 / 0.04): 6 runs of 40 ms fit in 0.25 s
    assert c.size(1000, 2, 0.3) == 1  # a run longer than the target goes alone
    assert c.size(9, 2, 0.04) == 3  # ceil(9 / (2 x 2)): the end of the queue is spread out
    assert c.size(100_000, 2, 1e-5) == 64  # capped
    assert c.size(0, 2, 0.04) == 0
    assert Chunking(runs=5).size(12, 2, None) == 5
    assert Chunking(runs=5).size(3, 2, 0.04) == 3


@pytest.mark.parametrize(("total", "threads"), [(40, 1), (40, 2), (1000, 2), (7, 4)])
def test_chunks_cover_the_queue_once_and_end_in_single_runs(total: int, threads: int) -> None:
    """Submitting chunks until the queue is empty (runs of 40 ms): every run once, no chunk
    past the target time, and once no more than 2 x threads runs are left (as many as may be
    in flight) one run per chunk, so no worker is left with a long chunk while the others
    have finished."""
    c = Chunking(target_s=0.25)
    sizes, left = [], total
    while left:
        n = c.size(left, threads, 0.04 if sizes else None)
        assert 1 <= n <= left and n * 0.04 <= 0.25
        if left <= 2 * threads:
            assert n == 1
        sizes.append(n)
        left -= n
    assert sum(sizes) == total and sizes[-1] == 1
    assert all(a >= b for a, b in itertools.pairwise(sizes[1:]))  # non-increasing
    if total >= 40:
        assert max(sizes) == 6  # the target, not the guided bound, set the long chunks


def test_bad_chunking_is_refused() -> None:
    for bad in ({"target_s": 0.0}, {"target_s": math.inf}, {"max_runs": 0}, {"runs": 0}):
        with pytest.raises(InputError, match="chunking"):
            Chunking(**bad)


# --- the executor on a local cluster ---------------------------------------------------------


def test_a_failing_task_does_not_take_its_chunk_mates_down(tmp_path: Path) -> None:
    """Three tasks per chunk on two workers, a chunk holding a task that raises, one that
    hangs past the time limit, one that kills its worker: every task has exactly one
    outcome, its own (the squares are exact), whatever happened to its chunk-mates, and
    the chunk-mates of the raising and the hanging task ran once, in their chunk. The killer
    goes last, with no retries: its chunk fails at the first death and is split, and the
    killer alone fails at its next; its chunk-mates, run alone, are not taken down with it
    (a task queued behind a killer on its worker would be: the split-off tasks go one at a
    time)."""
    import dask
    import distributed  # noqa: F401  (its config defaults first: the set below adds to them)
    from _standin import kills_its_worker, raises, spins, square

    from concic.run.executor import Executor, Task

    log = str(tmp_path)
    tasks = [
        Task("sq1", square, (1.5, log)),
        Task("raises", raises),
        Task("sq2", square, (2.5, log)),
        Task("spins", spins),
        Task("sq3", square, (3.5, log)),
        Task("sq4", square, (4.5, log)),
    ]
    killer = [
        Task("sq5", square, (5.5, log)),
        Task("dies", kills_its_worker),
        Task("sq6", square, (6.5, log)),
    ]
    seen: list = []
    ex = Executor(2, time_limit_s=1.0, progress=False, chunking=Chunking(runs=3))
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), ex:
        counts = ex.run(tasks, lambda o: seen.append(o) and None)
        assert counts == {"ok": 4, "timeout": 1, "error": 1, "interrupted": 0}
        counts = ex.run(killer, lambda o: seen.append(o) and None)
        assert counts == {"ok": 2, "timeout": 0, "error": 1, "interrupted": 0}
    got = {o.key: o for o in seen}
    assert sorted(o.key for o in seen) == sorted(t.key for t in tasks + killer)  # once each
    for task in tasks + killer:
        if task.key.startswith("sq"):
            assert got[task.key].status == "ok"
            assert got[task.key].value == task.args[0] ** 2
    assert got["raises"].status == "error"
    assert got["raises"].value == "ValueError: bad value in a task"
    assert got["spins"].status == "timeout" and got["spins"].wall_time_s >= 1.0
    assert got["dies"].status == "error" and "worker died" in got["dies"].value
    # a chunk-mate's wall time is its own, not its chunk's (spins took >= 1 s next to them)
    assert all(got[k].wall_time_s < 0.5 for k in ("sq3", "sq4"))
    calls = [p.name.split("-")[0] for p in tmp_path.iterdir()]
    assert [calls.count(x) for x in ("1.5", "2.5", "3.5", "4.5")] == [1, 1, 1, 1]
    # sq5 ran in the chunk before the killer took it down, then alone; sq6 only alone
    assert [calls.count(x) for x in ("5.5", "6.5")] == [2, 1]


def test_one_worker_reports_outcomes_in_submission_order() -> None:
    """The documented order: tasks submitted as given, a chunk's outcomes in its order."""
    from _standin import square

    from concic.run.executor import Executor, Task

    tasks = [Task(f"t{i}", square, (float(i),)) for i in range(7)]
    seen: list = []
    with Executor(1, progress=False, chunking=Chunking(runs=3)) as ex:
        ex.run(tasks, lambda o: seen.append(o) and None)
    assert [o.key for o in seen] == [t.key for t in tasks]
    assert [o.value for o in seen] == [float(i) ** 2 for i in range(7)]


# --- a sweep: the table does not depend on the chunking -------------------------------------


def test_chunked_sweep_rows_are_the_runs_own_whatever_the_chunking(tmp_path: Path) -> None:
    """Eight runs in chunks of three on two workers, the chunk of runs 3-5 holding a completed
    run and two that diverge (a NaN steering command at 1 s): each row is what running its
    scenario alone in this process gives, every run has its row, and the diverged runs are
    rows with their reason."""
    from concic.run.results_table import METRICS, read_results
    from concic.run.sweep import expand, load_sweep
    from concic.run.sweep_run import run_one, run_sweep

    (tmp_path / "base.toml").write_text(SWEEP_BASE.format(duration=1.5))
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(
        'scenario = "base.toml"\n[parameters]\n'
        '"controller.name" = ["proportional", "_standin:NanController"]\n'
        '"initial.offset_m" = [0.05, 0.1, 0.15, 0.2]\n'
    )
    out = tmp_path / "out"
    report = run_sweep(sweep_file, out, workers=2, chunking=Chunking(runs=3))
    assert (report["runs_done"], report["runs_failed"]) == (8, 4)
    rows = {r["index"]: r for r in read_results(out).to_pylist()}
    assert sorted(rows) == list(range(8))
    for spec in expand(load_sweep(sweep_file)):
        alone = run_one(spec, None)
        row = rows[spec.index]
        assert row["scenario_hash"] == spec.scenario_hash
        assert (row["status"], row["reason"]) == (alone["status"], alone["reason"])
        for metric in METRICS:
            assert row[metric] == alone.get(metric)
    statuses = [rows[i]["status"] for i in range(8)]
    assert statuses == ["completed"] * 4 + ["diverged"] * 4
    for i in range(4, 8):  # the NaN command comes at 1 s: the state is lost within a step
        when = re.search(r"at t = ([0-9.]+) s", rows[i]["reason"])
        assert when and 1.0 <= float(when.group(1)) <= 1.0 + 0.02, rows[i]["reason"]
