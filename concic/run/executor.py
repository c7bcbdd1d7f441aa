"""Run many independent tasks on dask.distributed: a local cluster or an existing scheduler.

``Executor(workers=N)`` starts an embedded ``LocalCluster`` of N single-threaded
worker processes (default: the core count); ``Executor(scheduler="tcp://host:8786")``
submits to a running cluster instead (``dask scheduler`` on one machine, ``dask
worker tcp://host:8786`` on each of the others, the same concic installed on
all). ``Executor(in_process=True)`` runs the tasks here, one after another, with
the same outcomes, time limit and Ctrl-C: for a few short runs, where starting a
cluster costs more than it saves. ``run(tasks, on_outcome)`` hands each task's
``Outcome`` to the callback as it finishes, in completion order. ``warm_up`` is a
task every worker runs once before (a short version of the first run), so the
one-time costs of a fresh process (numba kernels, caches) stay out of the runs'
own times.

Robustness, each a property of this module:

Short tasks travel in chunks (``concic.run.chunking``): one Dask task runs several
consecutive tasks one after another on its worker and returns their outcomes
together, so Dask's cost per task (~2.5 ms of scheduling and result transfer, a
large share of a 40 ms run) is paid per chunk. Each task in a chunk is still
timed, limited and isolated on its own (``call_chunk``): its wall time is its
own, an exception or a timeout is its outcome only, and the next task of the
chunk runs. Ordering: tasks are submitted in the order given (a chunk is a run
of consecutive tasks); outcomes arrive in completion order, a chunk's in its
order; a task re-run after a failure of its whole chunk reports later.

Robustness, each a property of this module:

- A worker that dies loses only the chunks it had in flight; the scheduler
  re-runs them on another worker (up to its ``allowed-failures``). A chunk that
  still fails (a task in it kills its worker each time) is split: each of its
  tasks is submitted again alone and isolated (once the tasks in flight have
  finished, with nothing else in flight beside it, so no other task is queued
  on the worker it may kill), and only the culprit's outcome is ``error``.
  At most two chunks per worker thread are submitted at a time, so a kill loses
  little and the rest waits client-side.
- ``time_limit_s``: a task that runs longer gets a ``timeout`` outcome. Inside
  the worker a timer raises ``RunTimeout`` in the task's thread (between two
  Python bytecodes, so a pure-Python hang stops too); a chunk stuck in native
  code past its tasks' limits (+ one limit per task queued before it, + one
  more, + 30 s) is given up on, its worker restarted, and its tasks submitted
  again alone (a single task: its outcome is ``timeout``).
- Ctrl-C: the workers ignore SIGINT (no traceback of theirs reaches the
  terminal); the client interrupts the tasks in flight (each sees a
  KeyboardInterrupt, as a run under Ctrl-C does, and its chunk stops there),
  collects what they return for a few seconds, cancels the rest and raises
  KeyboardInterrupt. Tasks of a chunk that never started get no outcome, as
  tasks still queued do not.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import socket
import sys
import threading
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from concic.core.errors import InputError
from concic.run.chunking import Chunking

OUTCOMES = ("ok", "timeout", "error", "interrupted")
# how a queued task may be submitted: in a chunk; alone (its chunk failed as a whole);
# alone with nothing else in flight (its chunk's worker died: it may be the killer)
CHUNKED, ALONE, ISOLATED = 0, 1, 2
INTERRUPT_GRACE_S = 5.0


# a BaseException: the runner reports any Exception inside a run as the run failing
class RunTimeout(BaseException):
    """Raised inside a task's thread when it passes its wall-time limit."""


@dataclass(frozen=True)
class Task:
    """A picklable call: ``fn(*args)`` run on a worker; ``key`` names it in outcomes."""

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Outcome:
    """What became of a task: ``status`` in ``OUTCOMES``; ``value`` is the function's result
    (ok, interrupted when it returned one), or a message (timeout, error) with the traceback
    in ``detail``."""

    key: str
    status: str
    value: Any
    wall_time_s: float
    worker: str = ""
    detail: str = ""


# --- the worker side --------------------------------------------------------------------

# threads running a task in this worker process: Ctrl-C on the client interrupts them
_RUNNING: set[int] = set()
_RUNNING_LOCK = threading.Lock()


def _raise_in(thread_id: int, exc: type[BaseException]) -> None:
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc))


def call_with_limit(fn: Callable[..., Any], args: tuple, time_limit_s: float | None) -> tuple:
    """Run ``fn(*args)`` here; ``(status, value, wall_s, worker, detail)``."""
    worker = ""
    with contextlib.suppress(Exception):
        from distributed import get_worker

        worker = get_worker().address
    tid = threading.get_ident()
    lock = threading.Lock()
    done = [False]

    def expire() -> None:
        with lock:
            if not done[0]:
                _raise_in(tid, RunTimeout)

    timer = None
    if time_limit_s is not None:
        timer = threading.Timer(time_limit_s, expire)
        timer.daemon = True
    t0 = time.perf_counter()
    with _RUNNING_LOCK:
        _RUNNING.add(tid)
    try:
        try:
            if timer is not None:
                timer.start()
            value = fn(*args)
            status, detail = "ok", ""
        finally:
            # no exception can be scheduled in this thread once done is set
            with lock:
                done[0] = True
            if timer is not None:
                timer.cancel()
            with _RUNNING_LOCK:
                _RUNNING.discard(tid)
    except RunTimeout:
        wall = time.perf_counter() - t0
        return "timeout", f"exceeded the wall-time limit of {time_limit_s:g} s", wall, worker, ""
    except KeyboardInterrupt:
        return "interrupted", "interrupted before it returned", time.perf_counter() - t0, worker, ""
    except Exception as err:
        wall = time.perf_counter() - t0
        first = (str(err).splitlines() or [""])[0]
        return "error", f"{type(err).__name__}: {first}", wall, worker, traceback.format_exc()
    return status, value, time.perf_counter() - t0, worker, detail


def call_chunk(calls: list[tuple[Callable[..., Any], tuple]], time_limit_s: float | None) -> list:
    """Run the calls one after another here, each with ``call_with_limit`` (its own time,
    limit and failure); their results in order. An interrupted call ends the chunk: the
    calls after it are not started (the client is stopping)."""
    results = []
    try:
        for fn, args in calls:
            results.append(call_with_limit(fn, args, time_limit_s))
            if results[-1][0] == "interrupted":
                break
    except KeyboardInterrupt:  # Ctrl-C landed between two calls: stop all the same
        pass
    return results


def interrupt_running() -> int:
    """In a worker: a KeyboardInterrupt in every thread running a task; how many."""
    with _RUNNING_LOCK:
        threads = list(_RUNNING)
    for tid in threads:
        _raise_in(tid, KeyboardInterrupt)
    return len(threads)


def _warm_up() -> int:
    """Import concic on a worker; its process id (tests kill workers by it)."""
    # the first run on a fresh worker would otherwise pay these imports inside its wall time
    import concic.plants.analytic
    import concic.run.runner  # noqa: F401

    return os.getpid()


# --- the client side --------------------------------------------------------------------


def _free_port(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored for a while. Worker processes started inside inherit it (an ignored
    signal stays ignored across exec, and Python then installs no KeyboardInterrupt
    handler): a Ctrl-C at the terminal reaches the whole process group, and only the client
    should act on it. The price: a Ctrl-C while the cluster starts is lost (press again).
    Also used while wrapping up after a Ctrl-C, so a second press cannot cut that short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class Executor:
    """A dask.distributed client for concic's runs (a context manager)."""

    def __init__(
        self,
        workers: int | None = None,
        scheduler: str | None = None,
        time_limit_s: float | None = None,
        progress: bool = True,
        label: str = "runs",
        warm_up: Task | None = None,
        in_process: bool = False,
        chunking: Chunking | None = None,
    ) -> None:
        if workers is not None and (isinstance(workers, bool) or workers < 1):
            raise InputError("workers", "workers", f"must be an integer >= 1, got {workers!r}")
        if scheduler is not None and workers is not None:
            raise InputError("workers", "workers", "set by the cluster when a scheduler is given")
        if time_limit_s is not None and not (time_limit_s > 0):
            raise InputError("time_limit_s", "time_limit_s", f"must be > 0 s, got {time_limit_s}")
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.time_limit_s = time_limit_s
        self.progress = progress
        self.label = label
        self.warm_up = warm_up
        self.in_process = in_process
        self.chunking = chunking if chunking is not None else Chunking()
        if in_process and (workers not in (None, 1) or scheduler is not None):
            raise InputError("workers", "workers", "in_process runs in this one process")
        self.client: Any = None
        self.cluster: Any = None
        self.worker_pids: dict[str, int] = {}

    # lifetime
    def __enter__(self) -> Executor:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def start(self) -> None:
        if self.in_process:
            self.workers = 1
            return
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError) as err:
                raise InputError(
                    "scheduler", "scheduler", f"cannot reach {self.scheduler}: {err}"
                ) from None
        else:
            dashboard = ":8787" if _free_port(8787) else ":0"
            with _sigint_ignored(), warnings.catch_warnings():
                # another cluster took 8787 since the check: the dashboard moves, as printed
                warnings.filterwarnings("ignore", "Port 8787 is already in use")
                self.cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=dashboard,
                    silence_logs=logging.ERROR,
                )
                self.client = Client(self.cluster)
        self.worker_pids = self.client.run(_warm_up)
        if self.warm_up is not None:
            # one-time costs of a process (compiled kernels, caches) out of the first run's time
            self.client.run(call_with_limit, self.warm_up.fn, self.warm_up.args, None)
        self.threads()  # asked now: the first submission need not wait on the scheduler

    def close(self) -> None:
        # a worker torn down mid-task logs its complaint: nobody is listening any more
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        with contextlib.suppress(Exception):
            if self.client is not None:
                self.client.close(timeout=5)
        with contextlib.suppress(Exception):
            if self.cluster is not None:
                self.cluster.close(timeout=5)
        self.client = self.cluster = None

    @property
    def dashboard_link(self) -> str:
        if self.client is None:
            return ""
        with contextlib.suppress(Exception):
            return str(self.client.dashboard_link)
        return ""

    def threads(self) -> int:
        """The cluster's worker threads, asked of the scheduler at most once a second."""
        now = time.monotonic()
        cached = getattr(self, "_threads", None)
        if cached is None or now - cached[1] > 1.0:
            cached = (max(1, sum(self.client.nthreads().values())), now)
            self._threads = cached
        return cached[0]

    # running
    def run(
        self,
        tasks: Iterable[Task],
        on_outcome: Callable[[Outcome], bool | None],
    ) -> dict[str, int]:
        """Run every task; counts of outcomes by status. ``on_outcome`` may return True for
        a failure the progress line should count (a run that diverged is an ``ok`` task).
        Raises KeyboardInterrupt on Ctrl-C, after ``on_outcome`` got what the interrupted
        tasks returned."""
        if self.in_process:
            return self._run_here(list(tasks), on_outcome)
        # (task, how): CHUNKED, or ALONE / ISOLATED after its chunk failed as a whole
        pending: deque[tuple[Task, int]] = deque((t, CHUNKED) for t in tasks)
        isolated: set[Any] = set()  # the futures of isolated tasks in flight
        total = len(pending)
        counts = dict.fromkeys(OUTCOMES, 0)
        started: dict[Any, tuple[tuple[Task, ...], float]] = {}
        bar = self._bar = _ProgressLine(total, self.progress, self.label)
        walls = [0.0, 0]  # sum and count of the finished tasks' wall times: chunk sizes

        def next_chunk() -> tuple[Task, ...]:
            task, how = pending.popleft()
            if how != CHUNKED:
                return (task,)
            mean = walls[0] / walls[1] if walls[1] else None
            n = self.chunking.size(len(pending) + 1, self.threads(), mean)
            chunk = [task]
            while len(chunk) < n and pending and pending[0][1] == CHUNKED:
                chunk.append(pending.popleft()[0])
            return tuple(chunk)

        def top_up() -> None:
            room = 2 * self.threads() - len(started)
            while pending and room > 0 and not isolated:
                if pending[0][1] == ISOLATED and started:
                    break  # it may kill its worker: nothing else in flight beside it
                how = pending[0][1]
                chunk = next_chunk()
                # a chunk is named by its first task, so the dashboard shows where it is
                key = chunk[0].key if len(chunk) == 1 else f"{chunk[0].key}+{len(chunk) - 1}"
                calls = [(t.fn, t.args) for t in chunk]
                fut = self.client.submit(call_chunk, calls, self.time_limit_s, key=key, pure=False)
                started[fut] = (chunk, time.monotonic())
                if how == ISOLATED:
                    isolated.add(fut)
                room -= 1

        def report(outcome: Outcome) -> None:
            counts[outcome.status] += 1
            if outcome.status in ("ok", "timeout"):
                walls[0] += outcome.wall_time_s
                walls[1] += 1
            if on_outcome(outcome) or outcome.status != "ok":
                bar.failed += 1
            bar.update(counts)

        def finish(fut: Any) -> None:
            chunk, _ = started.pop(fut)
            isolated.discard(fut)
            outcomes, cause = self._outcomes(chunk, fut)
            # the result is here: free it on the worker now, not when this Future is
            # collected (a reference may outlive this call), so a worker that dies later
            # does not make the scheduler compute a finished chunk again
            fut.release()
            if outcomes is None:  # the chunk failed as a whole: each task again, alone
                pending.extendleft((t, cause) for t in reversed(chunk))
                return
            for outcome in outcomes:
                report(outcome)
            # not started because the chunk was interrupted: back in the queue (dropped, as
            # the queue is, when the interrupt is the client's Ctrl-C)
            pending.extendleft((t, CHUNKED) for t in reversed(chunk[len(outcomes) :]))

        try:
            top_up()
            while started:
                for fut in _next_batch(list(started), timeout_s=1.0):
                    finish(fut)
                self._give_up_on_hung(started, pending, report)
                isolated.intersection_update(started)
                top_up()
                bar.update(counts)
        except KeyboardInterrupt:
            self._interrupt(started, finish)
            bar.close(counts)
            raise
        bar.close(counts)
        return counts

    def _run_here(self, tasks: list[Task], on_outcome: Callable) -> dict[str, int]:
        """The tasks one after another in this process: same outcomes, limits and Ctrl-C."""
        counts = dict.fromkeys(OUTCOMES, 0)
        bar = self._bar = _ProgressLine(len(tasks), self.progress, self.label)
        for task in tasks:
            outcome = Outcome(task.key, *call_with_limit(task.fn, task.args, self.time_limit_s))
            counts[outcome.status] += 1
            if on_outcome(outcome) or outcome.status != "ok":
                bar.failed += 1
            bar.update(counts)
            if outcome.status == "interrupted":
                bar.close(counts)
                raise KeyboardInterrupt
        bar.close(counts)
        return counts

    def _outcomes(self, chunk: tuple[Task, ...], fut: Any) -> tuple[list[Outcome] | None, int]:
        """The chunk's outcomes, in its order; None when it failed as a whole and has more
        than one task (which of them was to blame is found by running each alone), with how
        to run them: ISOLATED when a task of it may kill its worker, else ALONE."""
        from distributed import KilledWorker

        try:
            results = fut.result()
        except KilledWorker:
            if len(chunk) > 1:
                return None, ISOLATED
            msg = "its worker died each time it ran it (killed, out of memory or a crash)"
            return [Outcome(chunk[0].key, "error", msg, 0.0)], CHUNKED
        except Exception as err:  # the task never ran: cancelled or not deserializable
            if len(chunk) > 1:
                return None, ALONE
            first = (str(err).splitlines() or [""])[0]
            return [Outcome(chunk[0].key, "error", f"{type(err).__name__}: {first}", 0.0)], CHUNKED
        return [Outcome(t.key, *r) for t, r in zip(chunk, results, strict=False)], CHUNKED

    def _give_up_on_hung(self, started: dict, pending: deque, report: Callable) -> None:
        """A chunk past its budget is stuck in native code: restart the worker holding it so
        its thread is freed; a single task's outcome is ``timeout``, a chunk's tasks go
        again, alone. The budget, from submission: the limit of each of its tasks, of each
        task of the largest chunk it may have queued behind, one more, and 30 s."""
        if self.time_limit_s is None:
            return
        now = time.monotonic()
        ahead = max((len(chunk) for chunk, _ in started.values()), default=0)
        hung = [
            f
            for f, (chunk, t0) in started.items()
            if now - t0 > (len(chunk) + ahead + 1) * self.time_limit_s + 30.0
        ]
        if not hung:
            return
        processing = self.client.processing()
        for fut in hung:
            chunk, t0 = started.pop(fut)
            holders = [w for w, keys in processing.items() if fut.key in keys]
            fut.cancel()
            if holders:
                with contextlib.suppress(Exception):
                    self.client.restart_workers(holders, raise_for_error=False)
            if len(chunk) > 1:
                pending.extendleft((t, ALONE) for t in reversed(chunk))
                continue
            msg = f"exceeded the wall-time limit of {self.time_limit_s:g} s and did not stop"
            report(Outcome(chunk[0].key, "timeout", msg, now - t0, ",".join(holders)))

    def _interrupt(self, started: dict, finish: Callable) -> None:
        """Ctrl-C: interrupt the tasks in flight, keep what they return, cancel the rest."""
        from distributed import wait

        with contextlib.suppress(Exception), _sigint_ignored():
            self.client.run(interrupt_running)
            wait(list(started), timeout=INTERRUPT_GRACE_S)
        with _sigint_ignored():
            for fut in list(started):
                if fut.done():
                    with contextlib.suppress(Exception):
                        finish(fut)
            with contextlib.suppress(Exception):
                self.client.cancel(list(started))


def _next_batch(futures: list, timeout_s: float) -> list:
    """The futures finished within ``timeout_s`` (returns at the first), else none."""
    from distributed import TimeoutError as DaskTimeout
    from distributed import wait

    try:
        return list(wait(futures, timeout=timeout_s, return_when="FIRST_COMPLETED").done)
    except (DaskTimeout, TimeoutError):
        return []


class _ProgressLine:
    """``runs: 12 done, 1 failed, 27 left`` on stderr; rewritten in place on a terminal."""

    def __init__(self, total: int, enabled: bool, label: str) -> None:
        self.total = total
        self.enabled = enabled and sys.stderr.isatty()
        self.label = label
        self._last = 0.0
        self.failed = 0

    def text(self, counts: dict[str, int]) -> str:
        finished = sum(counts.values())
        done = finished - self.failed
        return f"  {self.label}: {done} done, {self.failed} failed, {self.total - finished} left"

    def update(self, counts: dict[str, int]) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < 0.2:
            return
        self._last = now
        sys.stderr.write("\r" + self.text(counts))
        sys.stderr.flush()

    def close(self, counts: dict[str, int]) -> None:
        if self.enabled:
            sys.stderr.write("\r" + self.text(counts) + "\n")
            sys.stderr.flush()
