"""Provenance of a run: which code produced it (the git revision of the checkout)."""

from __future__ import annotations

import subprocess
from pathlib import Path

GIT_TIMEOUT_S = 5.0

# one git process answers both questions: the commit ("# branch.oid <sha>", "(initial)"
# before the first commit) and whether tracked files differ from it (any entry line)
_STATUS = ("status", "--porcelain=v2", "--branch", "--untracked-files=no")


class RevisionLookup:
    """``git_revision``'s answer, asked for when the object is made and read by ``result``.

    git runs as a child process in the meantime (a few ms, more on a busy machine), so a
    caller that starts the lookup before a simulation and reads it after does not wait for
    it. The answer is kept by the object: ``result`` asks git once.
    """

    def __init__(self, package_dir: Path | None = None) -> None:
        package = Path(__file__).resolve().parents[1] if package_dir is None else package_dir
        self._answer: str | None = None
        self._done = False
        self._child: subprocess.Popen | None = None
        # only a checkout of concic itself has an answer: its top level holds the package
        # (and .git). An installed package sits in site-packages, which may well lie inside
        # some other repository (a project's .venv): git would name that one's commit.
        checkout = package.parent
        if not (checkout / ".git").exists():
            self._done = True
            return
        try:
            self._child = subprocess.Popen(
                ["git", "-C", str(checkout), *_STATUS],
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                stdin=subprocess.DEVNULL,
                text=True,
                # a Ctrl-C or SIGTERM to the terminal's process group is the run's to handle:
                # it must not kill git and leave an interrupted run unnamed
                start_new_session=True,
            )
        except OSError:  # no git on this machine
            self._done = True

    def result(self) -> str | None:
        """The checkout's commit (with ``-dirty`` when modified), or None outside a checkout."""
        if self._done or self._child is None:
            return self._answer
        try:
            out, _ = self._child.communicate(timeout=GIT_TIMEOUT_S)
        except (OSError, subprocess.SubprocessError):
            out = None
        ok = self._child.returncode == 0  # not a checkout, or git refused: no answer
        self.close()
        if ok and out is not None:
            self._answer = _revision(out.splitlines())
        return self._answer

    def close(self) -> None:
        """Stop git if it still runs (a run that ended without a summary) and reap it."""
        child, self._child = self._child, None
        if child is not None:
            if child.poll() is None:
                child.kill()
                child.wait()
            if child.stdout is not None:
                child.stdout.close()
        self._done = True  # stopped: no answer (None) unless ``result`` had one


def _revision(lines: list[str]) -> str | None:
    commit = None
    dirty = False
    for line in lines:
        if line.startswith("# branch.oid "):
            commit = line.removeprefix("# branch.oid ").strip()
        elif line and not line.startswith("#"):
            dirty = True
    if commit is None or commit == "(initial)":  # no commit yet: nothing to name
        return None
    return f"{commit}-dirty" if dirty else commit


def git_revision() -> str | None:
    """The checkout's commit (with ``-dirty`` when modified), or None outside a checkout."""
    return RevisionLookup().result()
