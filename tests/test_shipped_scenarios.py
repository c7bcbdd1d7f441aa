"""Shipped scenarios by name: ``concic scenarios`` lists them, every command that reads a
scenario file takes a name, a path that exists wins over a name, an unknown one is refused.

The expected names and fields come from the repository's scenarios/ folder read here with
tomllib, not from the code under test.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from concic.cli import main
from concic.run.shipped import resolve_scenario

REPO_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SHORT = ["--set", "simulation.duration_s=0.5"]


def repo_scenarios() -> dict[str, dict]:
    """Name -> raw TOML of every scenario file in the checkout (posix path minus .toml);
    scenarios/sweeps/ holds sweep files (concic sweep), not scenarios."""
    out = {}
    for path in REPO_SCENARIOS.rglob("*.toml"):
        if path.relative_to(REPO_SCENARIOS).parts[0] == "sweeps":
            continue
        name = "/".join(path.relative_to(REPO_SCENARIOS).with_suffix("").parts)
        out[name] = tomllib.loads(path.read_text())
    return out


def vehicle_label(raw: dict) -> str:
    """The preset's name, marked when the scenario's overrides change the vehicle (issue 10:
    a changed vehicle never shows under its preset's name)."""
    vehicle = raw["vehicle"]
    changed = vehicle.get("overrides") and "name" not in vehicle["overrides"]
    return vehicle["preset"] + (" (modified)" if changed else "")


def test_listing_names_every_shipped_scenario_with_its_fields(capsys) -> None:
    expected = repo_scenarios()
    assert {"circle", "g_sweep/g0.6", "double_vs_front/front_steering"} <= set(expected)
    assert main(["scenarios", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in listed] == sorted(expected)
    for entry in listed:
        raw = expected[entry["name"]]
        assert entry["plant"] == raw["plant"]
        assert entry["controller"] == raw["controller"]["name"]
        assert entry["vehicle"] == vehicle_label(raw)
        assert entry["description"] == raw["description"]
        assert (
            Path(entry["file"]).read_text()
            == (REPO_SCENARIOS / f"{entry['name']}.toml").read_text()
        )
    assert main(["scenarios"]) == 0
    rows = capsys.readouterr().out.splitlines()
    for name, raw in expected.items():
        row = next(r for r in rows if r.split()[:1] == [name])
        assert row.split()[1:] == [
            *vehicle_label(raw).split(),
            raw["plant"],
            raw["controller"]["name"],
        ]


def test_run_takes_a_shipped_name(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # no file called "circle" here
    out = tmp_path / "out"
    argv = ["run", "circle", "--plant", "kinematic", *SHORT, "--out", str(out), "--json"]
    assert main([*argv, "--no-figures"]) == 0
    summary = json.loads(capsys.readouterr().out)
    raw = repo_scenarios()["circle"]
    assert summary["scenario"] == raw["name"]
    assert summary["vehicle"] == raw["vehicle"]["preset"]
    assert summary["end_time_s"] == pytest.approx(0.5)
    assert Path(summary["run_dir"]).parent.parent == out


def test_a_path_that_exists_wins_over_a_shipped_name(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    mine = (REPO_SCENARIOS / "circle.toml").read_text().replace('name = "circle"', 'name = "mine"')
    (tmp_path / "circle").write_text(mine)
    argv = ["run", "circle", "--plant", "kinematic", *SHORT, "--out", "out", "--json"]
    assert main([*argv, "--no-figures"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"] == "mine"
    assert resolve_scenario("circle") == Path("circle")


def test_a_shipped_name_may_carry_toml() -> None:
    path = resolve_scenario("g_sweep/g0.6.toml")
    assert path.read_text() == (REPO_SCENARIOS / "g_sweep" / "g0.6.toml").read_text()
    assert resolve_scenario("g_sweep/g0.6") == path


def test_unknown_name_is_refused_in_one_line_naming_the_listing(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    for argv in (
        ["run", "g_sweep/g9.9", "--out", "out"],
        ["batch", "circle", "no_such_scenario", "--out", "out"],
        ["sensitivity", "--scenario", "no_such_scenario", "--out", "out"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert "no such scenario file" in err and "concic scenarios" in err
        assert not (tmp_path / "out").exists()


def test_batch_takes_shipped_names(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["batch", "g_sweep/g0.3", "g_sweep/g0.6", *SHORT, "--jobs", "1", "--out", "out"]
    assert main([*argv, "--json", "--no-figures"]) == 0
    summaries = json.loads(capsys.readouterr().out)
    expected = repo_scenarios()
    names = [expected["g_sweep/g0.3"]["name"], expected["g_sweep/g0.6"]["name"]]
    assert [s["scenario"] for s in summaries] == names
    assert all(s["status"] == "completed" for s in summaries)


def test_sensitivity_takes_a_shipped_name(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["sensitivity", "--scenario", "g_sweep/g0.6", *SHORT, "--parameters", "a", "--json"]
    assert main(argv) == 0
    study = json.loads(capsys.readouterr().out)
    assert study["scenario"] == repo_scenarios()["g_sweep/g0.6"]["name"]
