"""The git revision a run's summary names: asked of git directly here, compared with what the
runner looked up alongside its loop; a missing or failing git gives None, and a lookup that is
stopped does not wait for git."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

import concic
from concic.io.provenance import RevisionLookup, git_revision
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping

HERE = Path(concic.__file__).resolve().parent
SLEEP = shutil.which("sleep")  # the fake gits below run with PATH holding only themselves


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(HERE), *args], capture_output=True, text=True)


def _revision_from_git() -> str | None:
    """The independent answer: the two git commands run one after the other, by hand."""
    head = _git("rev-parse", "HEAD")
    if head.returncode != 0:
        return None
    dirty = _git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return head.stdout.strip() + ("-dirty" if dirty else "")


def _fake_git(folder: Path, body: str, monkeypatch) -> None:
    """A ``git`` on PATH that runs ``body`` (a shell script) instead of git."""
    script = folder / "git"
    script.write_text("#!/bin/sh\n" + body + "\n")
    script.chmod(0o755)
    monkeypatch.setenv("PATH", str(folder))


def test_lookup_and_git_revision_name_the_checkout_as_git_does() -> None:
    want = _revision_from_git()
    lookup = RevisionLookup()
    assert lookup.result() == want
    assert lookup.result() == want  # kept: read twice, asked once
    assert git_revision() == want


def test_a_runs_summary_names_the_revision_git_gives() -> None:
    scenario = scenario_from_mapping(
        {
            "name": "provenance",
            "plant": "kinematic",
            "vehicle": {"preset": "tricycle"},
            "path": {"shape": "line", "length_m": 10.0},
            "speed": {"speed_mps": 1.0},
            "controller": {"name": "proportional"},
            "simulation": {"duration_s": 0.2},
        },
        "test_provenance",
    )
    result = run_scenario(scenario)
    assert result.summary["git_revision"] == _revision_from_git()


def test_no_git_or_a_failing_git_gives_none(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    assert RevisionLookup().result() is None
    _fake_git(tmp_path, "echo fatal: not a git repository >&2; exit 128", monkeypatch)
    assert RevisionLookup().result() is None
    assert git_revision() is None


def test_a_stopped_lookup_does_not_wait_for_git(tmp_path: Path, monkeypatch) -> None:
    _fake_git(tmp_path, f"{SLEEP} 30; echo abc", monkeypatch)
    lookup = RevisionLookup()
    t0 = time.perf_counter()
    lookup.close()
    assert time.perf_counter() - t0 < 5.0
    assert lookup.result() is None


def test_git_runs_outside_the_callers_process_group(tmp_path: Path, monkeypatch) -> None:
    # a Ctrl-C on a terminal goes to the whole foreground group: an interrupted run still
    # names its revision only if git is not in that group. /proc/PID/stat's fifth field is
    # the process group; the fake git writes its own there (shell builtins only)
    body = (
        f"read line < /proc/$$/stat; echo \"$line\" > {tmp_path}/stat.$$; echo '# branch.oid abc'"
    )
    _fake_git(tmp_path, body, monkeypatch)
    assert RevisionLookup().result() == "abc"
    groups = {int(f.read_text().split(")")[-1].split()[2]) for f in tmp_path.glob("stat.*")}
    assert len(groups) == 1 and os.getpgid(0) not in groups


@pytest.mark.parametrize(
    ("output", "want"),
    [
        ("# branch.oid 1234abcd\n# branch.head main\n", "1234abcd"),
        ("# branch.oid 1234abcd\n# branch.head main\n1 .M N... 100644 x.py\n", "1234abcd-dirty"),
        ("# branch.oid 1234abcd\n# branch.head (detached)\nu UU N... a.py\n", "1234abcd-dirty"),
        ("# branch.oid (initial)\n# branch.head main\n", None),
        ("", None),
    ],
    ids=["clean", "modified", "detached_unmerged", "no_commit_yet", "nothing"],
)
def test_the_status_lines_give_commit_and_dirty_flag(tmp_path, monkeypatch, output, want):
    (tmp_path / "out.txt").write_text(output)
    _fake_git(tmp_path, f'while read -r l; do echo "$l"; done < {tmp_path}/out.txt', monkeypatch)
    assert RevisionLookup().result() == want


def test_a_package_installed_inside_another_repository_names_no_revision(tmp_path: Path):
    """A project's .venv inside its own git repository: the installed package must not take
    that repository's commit for concic's; a checkout laid out as concic's (the package at
    its top level) is named."""
    project = tmp_path / "project"
    installed = project / ".venv" / "lib" / "python3.11" / "site-packages" / "concic"
    checkout_package = project / "concic"
    for folder in (installed, checkout_package):
        folder.mkdir(parents=True)
        (folder / "__init__.py").write_text("")

    def git(*args: str) -> str:
        ident = ("-c", "user.name=t", "-c", "user.email=t@t")
        done = subprocess.run(
            ["git", "-C", str(project), *ident, *args], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    git("init", "-q")
    git("add", "concic/__init__.py")
    git("commit", "-q", "-m", "one")
    commit = git("rev-parse", "HEAD")
    assert RevisionLookup(installed).result() is None
    assert RevisionLookup(checkout_package).result() == commit
