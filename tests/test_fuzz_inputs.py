"""Fuzzed scenario and vehicle files never give a traceback, and a refusal writes nothing.

Seeded mutations of the shipped scenario files and of the preset vehicles written as files:
byte flips, truncations, insertions and deletions, and value mutations (wrong types, huge,
tiny, negative, NaN and infinite numbers, control characters, unknown keys, deleted keys).
Each case goes through the CLI in-process (``concic.cli.main``): it must succeed (exit 0),
end as a told simulation failure (exit 3), or be refused with exit 2, exactly one stderr
line and no output folder. Runs are kept short (kinematic plant, 0.05 s) so that the few
hundred cases take well under a minute.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from concic.cli import main
from concic.run.scenario import dumps_toml
from concic.vehicles import PRESETS, Layout, resolve_vehicle

ROOT = Path(__file__).resolve().parents[1]
SEED = 20261215
N_SCENARIO_CASES = 200
N_VEHICLE_CASES = 120

VALUES: tuple[Any, ...] = (
    "fast",
    "",
    "\x00",
    "x" * 300,
    "line",
    True,
    False,
    0,
    1,
    -1,
    2**63 - 1,
    -(2**63),
    0.0,
    -0.0,
    -1.0,
    3.5,
    1e308,
    -1e308,
    1e12,
    5e-324,
    1e-200,
    math.nan,
    math.inf,
    -math.inf,
    [],
    [1.0],
    [[0.0, 1.0], [1.0, 2.0]],
    {},
    {"shape": "circle"},
)
INSERTS = (b"\xff", b"\x00", b"[", b"]", b"=", b'"', b"'", b"{", b"\n[x]\n", b"\n\n[[a]]\n", b"1e9")


def _short(data: dict[str, Any]) -> dict[str, Any]:
    """A shipped scenario on the fastest plant for 0.05 s (the values still get mutated)."""
    data = dict(data)
    data["plant"] = "kinematic"
    simulation = dict(data.get("simulation", {}))
    simulation["duration_s"] = 0.05
    data["simulation"] = simulation
    return data


def _leaves(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Key paths of every value (tables and their items, list items) in a parsed file."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((*prefix, k))
            out.extend(_leaves(v, (*prefix, k)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((*prefix, i))
            out.extend(_leaves(v, (*prefix, i)))
    return out


def _parent(data: Any, key_path: tuple) -> Any:
    node = data
    for k in key_path[:-1]:
        node = node[k]
    return node


def _mutate_values(data: dict[str, Any], rng: np.random.Generator) -> tuple[bytes, str]:
    data = tomllib.loads(dumps_toml(data))  # a deep copy
    leaves = _leaves(data)
    op = rng.integers(4)
    key_path = leaves[rng.integers(len(leaves))]
    parent = _parent(data, key_path)
    if op == 0 or op == 1:
        value = VALUES[rng.integers(len(VALUES))]
        parent[key_path[-1]] = value
        what = f"set {key_path} = {value!r}"
    elif op == 2 and isinstance(parent, dict):
        del parent[key_path[-1]]
        what = f"delete {key_path}"
    else:
        table = parent if isinstance(parent, dict) else data
        table["unknown_key"] = 1.0
        what = f"unknown key beside {key_path}"
    try:
        text = dumps_toml(data)
    except (TypeError, ValueError):  # e.g. a value tomli-w cannot write where it was put
        text = dumps_toml({**data, "unknown_key": 1.0}) if isinstance(data, dict) else ""
    return text.encode("utf-8", "surrogatepass"), what


def _mutate_bytes(raw: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    raw = bytearray(raw)
    i = int(rng.integers(len(raw)))
    op = rng.integers(4)
    if op == 0:
        bit = int(rng.integers(8))
        raw[i] ^= 1 << bit
        return bytes(raw), f"flip bit {bit} of byte {i}"
    if op == 1:
        return bytes(raw[:i]), f"truncate at {i}"
    if op == 2:
        ins = INSERTS[rng.integers(len(INSERTS))]
        return bytes(raw[:i] + ins + raw[i:]), f"insert {ins!r} at {i}"
    j = min(len(raw), i + int(rng.integers(1, 12)))
    return bytes(raw[:i] + raw[j:]), f"delete bytes {i}:{j}"


def _mutate(data: dict[str, Any], rng: np.random.Generator) -> tuple[bytes, str]:
    if rng.random() < 0.5:
        return _mutate_bytes(dumps_toml(data).encode(), rng)
    return _mutate_values(data, rng)


def _check(capsys, argv: list[str], out: Path, what: str) -> int:
    code = main(argv)
    captured = capsys.readouterr()
    assert code in (0, 2, 3), (what, code, captured.err)
    assert "Traceback" not in captured.err, (what, captured.err)
    if code == 2:
        lines = captured.err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("concic: error: "), (what, captured.err)
        assert not out.exists(), (what, "wrote on refusal")
    elif code == 3:
        # a failed run is told: one stderr line, or (--json) the summary with its reason
        told = captured.err.count("\n") == 1 or '"reason"' in captured.out
        assert told, (what, captured.out, captured.err)
    return code


def _controller_for(vehicle_file: Path) -> str:
    # pure_pursuit on cars is issue 10's controller bug, not an input problem: steer with the
    # thesis's proportional law
    layout = resolve_vehicle(str(vehicle_file)).layout
    return "diffdrive" if layout is Layout.DIFFDRIVE else "proportional"


def _scenario_bases() -> list[dict[str, Any]]:
    files = sorted((ROOT / "scenarios").rglob("*.toml"))
    return [_short(tomllib.loads(f.read_text())) for f in files]


def _vehicle_bases() -> list[dict[str, Any]]:
    out = []
    for name, v in PRESETS.items():
        full = v.to_dict()
        out.append(full)
        out.append({"base": name, "mass_kg": v.mass_kg * 1.1, "note": "fuzz"})
    return out


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)


def test_fuzzed_scenario_files(tmp_path, capsys, rng):
    bases = _scenario_bases()
    assert bases
    codes = []
    for case in range(N_SCENARIO_CASES):
        raw, what = _mutate(bases[rng.integers(len(bases))], rng)
        path = tmp_path / f"case{case}.toml"
        path.write_bytes(raw)
        out = tmp_path / f"out{case}"
        argv = ["run", str(path), "--out", str(out), "--no-figures", "--json"]
        codes.append(_check(capsys, argv, out, f"case {case}: {what}"))
    # both outcomes are exercised: the mutations are not all refused, nor all harmless
    assert codes.count(2) > N_SCENARIO_CASES // 5 and codes.count(0) > N_SCENARIO_CASES // 10


def test_fuzzed_vehicle_files(tmp_path, capsys, rng):
    bases = _vehicle_bases()
    codes = []
    for case in range(N_VEHICLE_CASES):
        raw, what = _mutate(bases[rng.integers(len(bases))], rng)
        path = tmp_path / f"vehicle{case}.toml"
        path.write_bytes(raw)
        out = tmp_path / f"out{case}"
        code = _check(capsys, ["vehicle", "show", str(path), "--json"], out, f"{case}: {what}")
        codes.append(code)
        if code == 0 and case % 3 == 0:
            # the vehicle also drives: a short run with the mutated file as its vehicle
            scenario = {
                "plant": "kinematic",
                "vehicle": {"file": str(path)},
                "path": {"shape": "line", "length_m": 5.0},
                "speed": {"speed_mps": 0.5},
                "controller": {"name": _controller_for(path)},
                "simulation": {"duration_s": 0.05},
            }
            spath = tmp_path / f"drive{case}.toml"
            spath.write_text(dumps_toml(scenario))
            argv = ["run", str(spath), "--out", str(out), "--no-figures", "--json"]
            _check(capsys, argv, out, f"drive {case}: {what}")
    assert codes.count(2) > N_VEHICLE_CASES // 5 and codes.count(0) > N_VEHICLE_CASES // 10
