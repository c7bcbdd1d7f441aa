"""Fresh interpreters for tests about what a new process imports, loads or compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path


def run_child(code: str, cwd: Path, extra_path: Path | None = None, **env_set: str) -> dict:
    """Run ``code`` (dedented) in a fresh interpreter in ``cwd``, with ``extra_path`` first on
    PYTHONPATH and ``env_set`` added to the environment; its last stdout line, as JSON."""
    env = {**os.environ, **env_set}
    if extra_path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(extra_path), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])
