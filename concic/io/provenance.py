"""Provenance of a run: which code produced it (the git revision of the checkout)."""

from __future__ import annotations

import subprocess
from pathlib import Path

GIT_TIMEOUT_S = 5.0

# the commit, and whether tracked files differ from it (any output: dirty)
_COMMANDS = (("rev-parse", "HEAD"), ("status", "--porcelain", "--untracked-files=no"))


class RevisionLookup:
    """``git_revision``'s answer, asked for when the object is made and read by ``result``.

    The two git commands (a few ms each, more on a busy machine) run as child processes in
    the meantime, so a caller that starts the lookup before a simulation and reads it after
    does not wait for git. The answer is kept by the object: ``result`` asks git once.
    """

    def __init__(self) -> None:
        here = Path(__file__).resolve().parent
        self._answer: str | None = None
        self._done = False
        self._children: list[subprocess.Popen] = []
        try:
            for args in _COMMANDS:
                self._children.append(
                    subprocess.Popen(
                        ["git", "-C", str(here), *args],
                        stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL,
                        stdin=subprocess.DEVNULL,
                        text=True,
                        # a Ctrl-C or SIGTERM to the terminal's process group is the run's to
                        # handle: it must not kill git and leave an interrupted run unnamed
                        start_new_session=True,
                    )
                )
        except OSError:  # no git on this machine
            self.close()
            self._done = True

    def result(self) -> str | None:
        """The checkout's commit (with ``-dirty`` when modified), or None outside a checkout."""
        if self._done:
            return self._answer
        outputs = []
        try:
            for child in self._children:
                out, _ = child.communicate(timeout=GIT_TIMEOUT_S)
                if child.returncode != 0:  # not a checkout, or git refused
                    outputs = None
                    break
                outputs.append(out.strip())
        except (OSError, subprocess.SubprocessError):
            outputs = None
        self.close()
        self._done = True
        if outputs is not None:
            rev, dirty = outputs
            self._answer = f"{rev}-dirty" if dirty else rev
        return self._answer

    def close(self) -> None:
        """Stop the commands still running (a run that ended without a summary) and reap them."""
        for child in self._children:
            if child.poll() is None:
                child.kill()
                child.wait()
            if child.stdout is not None:
                child.stdout.close()
        self._children = []
        self._done = True  # stopped: no answer (None) unless ``result`` had one


def git_revision() -> str | None:
    """The checkout's commit (with ``-dirty`` when modified), or None outside a checkout."""
    return RevisionLookup().result()
