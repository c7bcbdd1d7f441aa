"""Run a helper process (a viewer, a server) that lives exactly as long as concic does.

``subprocess.call`` leaves the child behind when concic is stopped by anything
but Ctrl-C at a terminal: SIGTERM from ``timeout``, a scheduler or ``docker
stop``, SIGHUP when the terminal closes, SIGKILL. ``run_owned`` stops the child
on SIGINT, SIGTERM and SIGHUP (terminate, then kill after a grace period), and
on Linux asks the kernel to send it SIGTERM when concic dies without running any
handler (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Sequence

GRACE_S = 5.0
_PR_SET_PDEATHSIG = 1


class Stopped(Exception):
    """concic received a stopping signal while it waited on its child."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _die_with_parent(parent_pid: int):
    def setup() -> None:  # runs in the child between fork and exec
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)

    return setup


def stop(proc: subprocess.Popen, grace_s: float = GRACE_S) -> None:
    """Terminate ``proc`` and reap it, killing it if it outlives ``grace_s``."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run_owned(cmd: Sequence[str]) -> int:
    """Run ``cmd`` until it exits or concic is stopped; never leave it running.

    Returns the child's exit status, 0 after Ctrl-C (the usual way to close a viewer),
    or 128 + the signal number after SIGTERM / SIGHUP.
    """
    preexec = _die_with_parent(os.getpid()) if sys.platform.startswith("linux") else None
    proc = subprocess.Popen(list(cmd), preexec_fn=preexec)

    def handler(signum: int, frame) -> None:
        raise Stopped(signum)

    stopping = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    saved = {s: signal.signal(s, handler) for s in stopping}
    try:
        return proc.wait()
    except KeyboardInterrupt:
        return 0
    except Stopped as why:
        return 128 + why.signum
    finally:
        for s, old in saved.items():
            signal.signal(s, old)
        stop(proc)
