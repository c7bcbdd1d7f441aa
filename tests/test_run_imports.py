"""What a fresh process imports: a run pays only for what it uses (issue 11, fixed cost).

Fresh interpreters, since this test process has imported everything already.
"""

from __future__ import annotations

from importlib.metadata import version

import pytest
from _processes import run_child


def test_import_concic_looks_the_version_up_only_when_asked(tmp_path):
    seen = run_child(
        """
        import json, sys
        import concic
        before = "importlib.metadata" in sys.modules
        value = concic.__version__
        try:
            concic.no_such_name
            missing = "no error"
        except AttributeError as err:
            missing = str(err)
        print(json.dumps({"before": before, "version": value, "missing": missing}))
        """,
        tmp_path,
    )
    assert seen["before"] is False
    assert seen["version"] == version("concic")
    assert "no_such_name" in seen["missing"]


def test_a_run_without_recording_or_figures_imports_no_plotting_recording_or_control(tmp_path):
    """python-control, matplotlib, rerun and dm-control only where used (not by a plain run)."""
    seen = run_child(
        """
        import json, sys
        from concic.core.resources import scenarios_dir
        from concic.run.runner import run_scenario
        for plant in ("kinematic", "mujoco"):
            run_scenario(scenarios_dir() / "circle.toml",
                         overrides=(f"plant={plant}", "simulation.duration_s=0.1"),
                         record=False, figures=False)
        print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
        """,
        tmp_path,
    )
    assert "concic" in seen and "mujoco" in seen  # both runs happened in that process
    assert {"control", "matplotlib", "rerun", "dm_control"}.isdisjoint(seen)


def test_cli_version_flag_prints_the_installed_version(capsys):
    from concic.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"concic {version('concic')}"
