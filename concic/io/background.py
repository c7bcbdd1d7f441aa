"""Calls run in order on one worker thread, so the caller's thread can go on meanwhile.

The recorder hands rerun its blocks through one of these: building the arrow
columns and rerun's own ``send_columns`` work (a row id per row, the chunk)
release the GIL for most of their time, so on a machine with a free core they
run beside the simulation instead of inside it. The caller copies what it
hands over (the worker runs later, while the caller reuses its arrays).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

_STOP = None


class BackgroundCalls:
    """An ordered queue of calls and the one thread that makes them.

    ``submit`` returns at once; ``drain`` waits until every call submitted so far
    has run. A call that raises stops the worker from making later calls (they
    would build on a failed one); the first failure is raised again by the next
    ``submit`` or ``drain``, in the caller's thread.
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None

    def submit(self, call: Callable[..., Any], *args: Any) -> None:
        self._raise_failure()
        if self._thread is None:
            # a daemon: a process that exits without closing its recorder is not held up
            # (what was still queued is lost, as what rerun still buffered would be)
            self._thread = threading.Thread(target=self._work, name=self._name, daemon=True)
            self._thread.start()
        self._queue.put((call, args))

    def drain(self) -> None:
        """Wait for every call submitted so far; raise the first failure, if one failed."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._queue.put(_STOP)
            thread.join()
        self._raise_failure()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise self._failure

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._failure is not None:
                continue  # drop the calls after a failure, up to the stop
            call, args = item
            try:
                call(*args)
            except BaseException as err:  # re-raised in the caller's thread
                self._failure = err
