"""Sweep files: many scenarios from one base scenario, a table of parameters and a sampling plan.

A sweep is a TOML file (``scenarios/sweeps/*.toml``)::

    name = "speed_gain"
    scenario = "fig7_7_nonlinear"        # a shipped scenario's name, or a file (relative
                                         # to the sweep file)
    set = ["simulation.duration_s=8"]    # optional fixed overrides, as ``--set``

    [parameters]                         # dotted scenario fields, as in ``--set``
    "speed.speed_mps" = [0.5, 1.0, 1.5]  # a list of values
    "controller.params.g" = { low = 0.3, high = 1.5, levels = 4 }
    "vehicle.overrides.mass_kg" = { low = 0.8, high = 1.2, relative = true }
    "disturbances.side_wind_n" = { distribution = "normal", mean = 0, std = 5 }

    [sampling]
    method = "grid"                      # grid | random | latin_hypercube | sobol
    samples = 64                         # random / latin_hypercube: runs; sobol: base N
    seed = 1
    per_run_seed = false                 # true: run i gets the scenario's seed + i

A range is ``{ low, high }`` with ``distribution = "uniform"`` (default),
``"log_uniform"`` (low > 0) or ``"normal"`` (``mean``, ``std``; with ``low`` /
``high`` it is truncated to them). ``relative = true`` reads every number as a
factor of the base scenario's resolved value (``+-20 %`` of a preset's cornering
stiffness without copying it). A grid takes lists and ranges with ``levels``
(evenly spaced, geometrically for log_uniform; a normal has no grid). The
random methods draw lists uniformly among their entries. ``sobol`` is SALib's
Saltelli design (first and total order, no second order): ``samples`` = N
gives N (d + 2) runs for d parameters, N a power of 2.

Mass: a run that sets ``vehicle.overrides.mass_kg`` and not ``sprung_mass_kg``
gets the sprung mass scaled by the same factor (the unsprung share stays), so a
-20 % mass stays a valid vehicle (sprung mass <= mass) instead of a refusal.

Every generated scenario is validated by ``concic.run.scenario`` before anything
runs; a refusal names the sweep file, the run and its values, and the field.
Each run carries a content hash of its resolved scenario (``scenario_hash``): a
rerun skips runs whose hash is already in the results table.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from concic.core.errors import InputError
from concic.run.scenario import (
    Scenario,
    apply_overrides,
    read_scenario_file,
    scenario_from_mapping,
)

METHODS = ("grid", "random", "latin_hypercube", "sobol")
DISTRIBUTIONS = ("uniform", "log_uniform", "normal")
_RANGE_KEYS = frozenset(("low", "high", "distribution", "mean", "std", "relative", "levels"))
_TOP = ("name", "description", "scenario", "set", "parameters", "sampling")
_SAMPLING = ("method", "samples", "seed", "per_run_seed")
MAX_RUNS = 1_000_000
# naming fields do not change what a run computes: leave them out of the content hash
_UNHASHED = ("name", "description", "output_dir")


@dataclass(frozen=True)
class Parameter:
    """One swept field: a list of ``values`` or a range with its distribution."""

    key: str
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    distribution: str = "uniform"
    mean: float | None = None
    std: float | None = None
    relative: bool = False
    levels: int | None = None

    @property
    def is_list(self) -> bool:
        return bool(self.values)

    def from_unit(self, u: np.ndarray) -> list[Any]:
        """Values for points u in [0, 1): the inverse CDF of the distribution (or list index)."""
        if self.is_list:
            idx = np.minimum((u * len(self.values)).astype(int), len(self.values) - 1)
            return [self.values[i] for i in idx]
        u = np.clip(u, 1e-12, 1.0 - 1e-12)
        if self.distribution == "uniform":
            out = self.low + u * (self.high - self.low)
        elif self.distribution == "log_uniform":
            out = np.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            from scipy.stats import norm

            lo = 0.0 if self.low is None else norm.cdf(self.low, self.mean, self.std)
            hi = 1.0 if self.high is None else norm.cdf(self.high, self.mean, self.std)
            out = norm.ppf(lo + u * (hi - lo), self.mean, self.std)
        return [float(v) for v in out]

    def grid(self) -> list[Any]:
        if self.is_list:
            return list(self.values)
        n = self.levels or 1
        if self.distribution == "log_uniform":
            return [float(v) for v in np.geomspace(self.low, self.high, n)]
        return [float(v) for v in np.linspace(self.low, self.high, n)]


@dataclass(frozen=True)
class Sampling:
    method: str = "grid"
    samples: int | None = None
    seed: int = 0
    per_run_seed: bool = False


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file (the base scenario is read, not yet validated per run)."""

    name: str
    source: str
    description: str
    base_file: Path
    base_data: Mapping[str, Any]  # the base scenario's file form, fixed overrides applied
    parameters: tuple[Parameter, ...]
    sampling: Sampling

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its swept values and its validated scenario in file form."""

    index: int
    values: Mapping[str, Any]
    scenario_data: Mapping[str, Any]  # Scenario.to_dict(): what a worker rebuilds it from
    scenario_hash: str
    seed: int
    name: str


def scenario_hash(scenario: Scenario) -> str:
    """A content hash of the resolved scenario (naming fields left out), 16 hex digits."""
    data = {k: v for k, v in scenario.to_dict().items() if k not in _UNHASHED}
    text = json.dumps(data, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# --- reading ----------------------------------------------------------------------------


def resolve_scenario_ref(ref: str, base_dir: Path) -> Path:
    """A scenario file: a path (relative to ``base_dir``, then the working folder) or the
    name of a shipped scenario (``fig7_7_nonlinear``, ``g_sweep/g0.6``)."""
    from concic.core.resources import scenarios_dir

    candidates = [base_dir / ref, Path(ref)]
    shipped = scenarios_dir()
    candidates += [shipped / ref, shipped / f"{ref}.toml"]
    for path in candidates:
        if path.is_file():
            return path.resolve()
    return Path()


def load_sweep(path: str | Path, overrides: Sequence[str] = ()) -> Sweep:
    """Read and check a sweep file; ``overrides`` (``--set``) apply to the base scenario."""
    path = Path(path)
    source = str(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(source, "file", "no such sweep file") from None
    except IsADirectoryError:
        raise InputError(source, "file", "is a folder, not a sweep file") from None
    except UnicodeDecodeError:
        raise InputError(source, "file", "is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(source, "toml", f"not valid TOML ({err})") from None
    unknown = sorted(set(data) - set(_TOP))
    if unknown:
        raise InputError(source, unknown[0], "unknown field; allowed: " + ", ".join(_TOP))
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name or any(c in name for c in "/\\\0"):
        raise InputError(source, "name", f"must be a non-empty name without slashes, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(source, "description", "must be a string")
    ref = data.get("scenario")
    if not isinstance(ref, str) or not ref:
        raise InputError(source, "scenario", "must name a shipped scenario or a scenario file")
    base_file = resolve_scenario_ref(ref, path.parent)
    if not base_file.name:
        raise InputError(source, "scenario", f"no scenario file or shipped scenario named {ref!r}")
    fixed = data.get("set", [])
    if not isinstance(fixed, list) or not all(isinstance(s, str) for s in fixed):
        raise InputError(source, "set", 'must be a list of "key=value" strings')
    base_data = read_scenario_file(base_file)
    try:
        base_data = apply_overrides(base_data, [*fixed, *overrides])
    except InputError as err:
        raise InputError(source, "set", f"{err.field}: {err.message}") from None
    params = _parse_parameters(source, data.get("parameters"))
    sampling = _parse_sampling(source, data.get("sampling", {}), params)
    return Sweep(name, source, description, base_file, base_data, params, sampling)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys from nested tables: ``speed.speed_mps = [...]`` unquoted is a sub-table."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and not (set(value) & _RANGE_KEYS):
            out.update(_flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _number(source: str, key: str, value: Any, what: str = "a number") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(source, key, f"must be {what}, got {value!r}")
    return float(value)


def _parse_parameters(source: str, table: Any) -> tuple[Parameter, ...]:
    if not isinstance(table, Mapping) or not table:
        raise InputError(source, "parameters", "must be a table of at least one swept field")
    out = []
    for key, spec in _flatten(table).items():
        field = f"parameters.{key}"
        if any(not part for part in key.split(".")):
            raise InputError(source, field, "must be a dotted scenario field")
        if isinstance(spec, list):
            if not spec:
                raise InputError(source, field, "must list at least one value")
            if any(isinstance(v, Mapping | list) for v in spec):
                raise InputError(source, field, "values must be numbers, strings or booleans")
            out.append(Parameter(key, values=tuple(spec)))
            continue
        if not isinstance(spec, Mapping):
            raise InputError(source, field, "must be a list of values or { low, high }")
        unknown = sorted(set(spec) - _RANGE_KEYS)
        if unknown:
            raise InputError(
                source, f"{field}.{unknown[0]}", "unknown field; allowed: " + ", ".join(_RANGE_KEYS)
            )
        dist = spec.get("distribution", "uniform")
        if dist not in DISTRIBUTIONS:
            raise InputError(
                source, f"{field}.distribution", f"must be one of {', '.join(DISTRIBUTIONS)}"
            )
        relative = spec.get("relative", False)
        if not isinstance(relative, bool):
            raise InputError(source, f"{field}.relative", "must be true or false")
        levels = spec.get("levels")
        if levels is not None and (
            isinstance(levels, bool) or not isinstance(levels, int) or not 1 <= levels <= 10_000
        ):
            raise InputError(source, f"{field}.levels", f"must be 1..10000, got {levels!r}")
        low = spec.get("low")
        high = spec.get("high")
        low = None if low is None else _number(source, f"{field}.low", low)
        high = None if high is None else _number(source, f"{field}.high", high)
        mean = std = None
        if dist == "normal":
            if "mean" not in spec or "std" not in spec:
                raise InputError(source, field, 'distribution = "normal" needs mean and std')
            mean = _number(source, f"{field}.mean", spec["mean"])
            std = _number(source, f"{field}.std", spec["std"])
            if std <= 0:
                raise InputError(source, f"{field}.std", f"must be > 0, got {std:g}")
        else:
            if low is None or high is None:
                raise InputError(source, field, "a range needs low and high")
            for extra in ("mean", "std"):
                if extra in spec:
                    raise InputError(source, f"{field}.{extra}", 'only for distribution = "normal"')
            if dist == "log_uniform" and low <= 0:
                raise InputError(source, f"{field}.low", f"must be > 0 (log_uniform), got {low:g}")
        if low is not None and high is not None and not low < high:
            raise InputError(source, f"{field}.high", f"must be > low ({low:g}), got {high:g}")
        out.append(Parameter(key, (), low, high, dist, mean, std, relative, levels))
    return tuple(out)


def _parse_sampling(source: str, table: Any, params: tuple[Parameter, ...]) -> Sampling:
    if not isinstance(table, Mapping):
        raise InputError(source, "sampling", "must be a table")
    unknown = sorted(set(table) - set(_SAMPLING))
    if unknown:
        raise InputError(
            source, f"sampling.{unknown[0]}", "unknown field; allowed: " + ", ".join(_SAMPLING)
        )
    method = table.get("method", "grid")
    if method not in METHODS:
        raise InputError(source, "sampling.method", f"must be one of {', '.join(METHODS)}")
    samples = table.get("samples")
    seed = table.get("seed", 0)
    per_run_seed = table.get("per_run_seed", False)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(source, "sampling.seed", f"must be an integer >= 0, got {seed!r}")
    if not isinstance(per_run_seed, bool):
        raise InputError(source, "sampling.per_run_seed", "must be true or false")
    if method == "grid":
        if samples is not None:
            raise InputError(source, "sampling.samples", "a grid runs every combination")
        for p in params:
            if not p.is_list and (p.distribution == "normal" or p.levels is None):
                raise InputError(
                    source,
                    f"parameters.{p.key}",
                    "a grid needs a list of values or { low, high, levels }",
                )
    else:
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise InputError(
                source, "sampling.samples", f"must be an integer >= 1, got {samples!r}"
            )
        if method == "sobol" and samples & (samples - 1):
            raise InputError(source, "sampling.samples", f"must be a power of 2, got {samples}")
    return Sampling(method, samples, seed, per_run_seed)


# --- sampling ---------------------------------------------------------------------------


def unit_points(sweep: Sweep) -> np.ndarray:
    """(n, d) points in [0, 1) for the random methods (None for a grid)."""
    s = sweep.sampling
    d = len(sweep.parameters)
    rng = np.random.default_rng(s.seed)
    if s.method == "random":
        return rng.random((s.samples, d))
    if s.method == "latin_hypercube":
        from scipy.stats import qmc

        return qmc.LatinHypercube(d, rng=rng).random(s.samples)
    from SALib.sample import sobol

    problem = {"num_vars": d, "names": list(sweep.keys), "bounds": [[0.0, 1.0]] * d}
    return sobol.sample(problem, s.samples, calc_second_order=False, seed=s.seed)


def sample_values(sweep: Sweep) -> list[dict[str, Any]]:
    """The swept values of every run, in run order (before ``relative`` scaling)."""
    s = sweep.sampling
    if s.method == "grid":
        grids = [p.grid() for p in sweep.parameters]
        total = math.prod(len(g) for g in grids)
        _check_count(sweep, total)
        import itertools

        return [dict(zip(sweep.keys, combo, strict=True)) for combo in itertools.product(*grids)]
    d = len(sweep.parameters)
    total = s.samples * (d + 2) if s.method == "sobol" else s.samples
    _check_count(sweep, total)
    u = unit_points(sweep)
    columns = [p.from_unit(u[:, j]) for j, p in enumerate(sweep.parameters)]
    return [dict(zip(sweep.keys, row, strict=True)) for row in zip(*columns, strict=True)]


def _check_count(sweep: Sweep, total: int) -> None:
    if total > MAX_RUNS:
        raise InputError(
            sweep.source, "sampling", f"makes {total} runs; allowed: <= {MAX_RUNS} per sweep"
        )


def _get_dotted(data: Mapping[str, Any], key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _base_value(sweep: Sweep, base: Scenario, key: str) -> float:
    """The base scenario's resolved value of a field, for ``relative`` ranges."""
    prefix = "vehicle.overrides."
    if key.startswith(prefix):
        value = getattr(base.vehicle, key[len(prefix) :], None)
    else:
        value = _get_dotted(base.to_dict(), key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(
            sweep.source,
            f"parameters.{key}",
            f"relative = true needs a number in the base scenario, found {value!r}",
        )
    return float(value)


def expand(sweep: Sweep) -> list[RunSpec]:
    """Every run of the sweep, each scenario validated (the first refusal is raised)."""
    base_dir = sweep.base_file.parent
    try:
        base = scenario_from_mapping(sweep.base_data, str(sweep.base_file), base_dir)
    except InputError as err:
        raise InputError(sweep.source, f"scenario: {err.field}", err.message) from None
    factors = {p.key: _base_value(sweep, base, p.key) for p in sweep.parameters if p.relative}
    runs = []
    seen: dict[str, int] = {}
    for i, raw in enumerate(sample_values(sweep)):
        values = {k: (v * factors[k] if k in factors else v) for k, v in raw.items()}
        if "seed" in values and isinstance(values["seed"], float):
            values["seed"] = round(values["seed"])
        data = _with_values(sweep.base_data, values, base)
        if sweep.sampling.per_run_seed and "seed" not in values:
            data["seed"] = base.seed + i
        label = ", ".join(f"{k}={_text(v)}" for k, v in values.items())
        try:
            scenario = scenario_from_mapping(data, f"{sweep.source} run {i} ({label})", base_dir)
        except InputError as err:
            raise InputError(err.source, err.field, err.message) from None
        digest = scenario_hash(scenario)
        if digest in seen:
            # a grid with a repeated value, or random draws of a short list: one row per run
            digest = f"{digest}-{i}"
        seen[digest] = i
        runs.append(
            RunSpec(
                index=i,
                values=values,
                scenario_data=scenario.to_dict(),
                scenario_hash=digest,
                seed=scenario.seed,
                name=scenario.name,
            )
        )
    return runs


def _text(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _with_values(base_data: Mapping[str, Any], values: Mapping[str, Any], base: Scenario) -> dict:
    data = copy.deepcopy(dict(base_data))
    for key, value in values.items():
        *parents, leaf = key.split(".")
        node = data
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise InputError("sweep", key, f"{part} is not a table")
            node = child
        node[leaf] = value
    mass_key, sprung_key = "vehicle.overrides.mass_kg", "vehicle.overrides.sprung_mass_kg"
    mass = values.get(mass_key)
    fixed_sprung = "sprung_mass_kg" in (base.vehicle_spec.overrides or {})
    if (
        isinstance(mass, int | float)
        and not isinstance(mass, bool)
        and sprung_key not in values
        and not fixed_sprung
    ):
        # keep the unsprung share: a lighter vehicle whose sprung mass stayed would be invalid
        ratio = float(mass) / base.vehicle.mass_kg
        overrides = data.setdefault("vehicle", {}).setdefault("overrides", {})
        overrides["sprung_mass_kg"] = base.vehicle.sprung_mass_kg * ratio
    return data
