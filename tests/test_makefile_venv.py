"""``make`` rebuilds a virtual environment made by another Python instead of keeping it.

``make -n`` evaluates the Makefile's check (and its removal of a stale environment) without
running any recipe, so this needs no network and no second interpreter: a stand-in
``bin/python`` that reports another version plays the stale environment.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BASE_PYTHON = str(Path(sys.base_prefix) / "bin" / "python3")


def make_dry(venv_dir: Path) -> str:
    done = subprocess.run(
        ["make", "-n", f"VENV={venv_dir}", f"PYTHON={BASE_PYTHON}", "lint"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return done.stdout


def test_a_venv_of_another_python_is_rebuilt(tmp_path: Path) -> None:
    assert shutil.which("make"), "make is needed to build the environments"
    stale = tmp_path / "stale"
    (stale / "bin").mkdir(parents=True)
    fake = stale / "bin" / "python"
    fake.write_text("#!/bin/sh\necho '3.10.13 (main) [GCC] /root/.pyenv/versions/3.10.13'\n")
    fake.chmod(0o755)
    (stale / ".installed").touch()
    out = make_dry(stale)
    assert "made by another Python" in out
    assert f"{BASE_PYTHON} -m venv {stale}" in out
    assert not stale.exists()


def test_a_venv_of_the_same_python_is_kept(tmp_path: Path) -> None:
    same = tmp_path / "same"
    venv.EnvBuilder(with_pip=False).create(same)
    (same / ".installed").touch()
    os.utime(same / ".installed")  # newer than pyproject.toml: nothing to reinstall
    out = make_dry(same)
    assert "made by another Python" not in out and "-m venv" not in out
    assert (same / "bin" / "python").exists()
