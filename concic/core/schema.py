"""The one rule set for user files: field declarations, pydantic models, one error wording.

Every field a user writes (vehicle files, scenario files, path tables, controller
parameters) is declared once, with ``spec(...)`` in its frozen dataclass: default, allowed
range or choices, and meaning; the unit is read from the name's suffix (``_m``, ``_mps``,
...). From that declaration come

- the pydantic v2 model that checks a file's table (``model_for``): strict types (a bool
  is not a number, a string is not a number), finite numbers, the range, no unknown keys;
- the one-line refusal (``validate``): ``<file>: <field>: must be <allowed>, got <value>``,
  worded by ``FieldSpec.allowed`` the same way for every file kind;
- the JSON Schema (``concic schema``) and the generated reference in ``docs/``.

TOML is read by ``read_toml`` (only regular files, bounded size, UTF-8, one-line
refusals) and written by ``dumps_toml`` (tomli-w, so any string round-trips).
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, create_model

from concic.core.errors import InputError


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()
"""The default of a field the file must give."""

SCHEMA_KEY = "concic_schema"
"""The dataclass-metadata key holding a field's ``FieldSpec``."""

MAX_FILE_BYTES = 1 << 20
"""Scenario and vehicle files are a few kB; 1 MiB bounds the parse (time and memory)."""

MAX_NAME_BYTES = 255
"""A name becomes a folder name: 255 bytes is the file-name limit of ext4, APFS and NTFS."""

# unit of a field from its name's suffix (longest suffix first)
_UNITS: tuple[tuple[str, str], ...] = (
    ("_nms_per_rad", "N m s/rad"),
    ("_nm_per_rad", "N m/rad"),
    ("_n_per_rad", "N/rad"),
    ("_rad_per_m", "rad/m"),
    ("_per_ms", "1/(m s)"),
    ("_per_m", "1/m"),
    ("_per_s", "1/s"),
    ("_kgm2", "kg m^2"),
    ("_mps2", "m/s^2"),
    ("_mps", "m/s"),
    ("_radps", "rad/s"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_kg", "kg"),
    ("_hz", "Hz"),
    ("_s", "s"),
    ("_m", "m"),
    ("_n", "N"),
)


def unit_of(name: str) -> str:
    """The unit a field name carries ("" for dimensionless or non-numeric fields)."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ""


@dataclass(frozen=True)
class FieldSpec:
    """What one field allows: its kind, default, range or choices, and what it means."""

    kind: str  # "number", "integer", "bool", "string", "choice", "table", "list"
    default: Any = REQUIRED
    low: float | None = None
    high: float | None = None
    low_inclusive: bool = True
    high_inclusive: bool = True
    choices: tuple[Any, ...] = ()
    doc: str = ""
    unit: str | None = None  # None: from the field name
    optional: bool = False  # None allowed (and meaning "not given")
    max_bytes: int | None = None  # strings: UTF-8 length bound
    name_like: bool = False  # strings: no control characters, no slashes (a folder name)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def range_text(self) -> str:
        parts = []
        if self.low is not None:
            parts.append(f"{'>=' if self.low_inclusive else '>'} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<=' if self.high_inclusive else '<'} {self.high:g}")
        return " and ".join(parts)

    def allowed(self) -> str:
        """The allowed values, in the one wording every refusal uses."""
        if self.kind == "choice":
            return "one of " + ", ".join(map(str, self.choices))
        if self.kind in ("number", "integer"):
            what = "a finite number" if self.kind == "number" else "an integer"
            rng = self.range_text()
            text = f"{what} {rng}" if rng else what
            return text + (" (or absent)" if self.optional else "")
        if self.kind == "bool":
            return "true or false"
        if self.kind == "string":
            if self.name_like:
                return (
                    f"a non-empty string of at most {self.max_bytes} bytes without slashes "
                    "or control characters"
                )
            if self.max_bytes:
                return f"a string of at most {self.max_bytes} bytes"
            return "a string"
        if self.kind == "table":
            return "a table"
        return "a list"

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.low is not None and (
            value < self.low or (value == self.low and not self.low_inclusive)
        ):
            return False
        return not (
            self.high is not None
            and (value > self.high or (value == self.high and not self.high_inclusive))
        )


def spec(
    default: Any = REQUIRED,
    doc: str = "",
    *,
    kind: str | None = None,
    low: float | None = None,
    high: float | None = None,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
    choices: Sequence[Any] = (),
    unit: str | None = None,
    optional: bool = False,
    max_bytes: int | None = None,
    name_like: bool = False,
    default_factory: Any = None,
) -> Any:
    """A dataclass field declared once: default, range or choices, meaning (and unit)."""
    if kind is None:
        if choices:
            kind = "choice"
        elif isinstance(default, bool):
            kind = "bool"
        elif isinstance(default, str):
            kind = "string"
        elif isinstance(default, int):
            kind = "integer"
        elif isinstance(default, tuple | list):
            kind = "list"
        elif isinstance(default, dict):
            kind = "table"
        else:
            kind = "number"
    fs = FieldSpec(
        kind=kind,
        default=default,
        low=low,
        high=high,
        low_inclusive=low_inclusive,
        high_inclusive=high_inclusive,
        choices=tuple(choices),
        doc=doc,
        unit=unit,
        optional=optional or default is None,
        max_bytes=max_bytes,
        name_like=name_like,
    )
    meta = {SCHEMA_KEY: fs}
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def field_specs(cls: type, fallback: Mapping[str, FieldSpec] | None = None) -> dict[str, FieldSpec]:
    """Name -> FieldSpec of a dataclass's declared fields (``fallback`` for undeclared ones)."""
    out = {}
    for f in dataclasses.fields(cls):
        fs = f.metadata.get(SCHEMA_KEY)
        if fs is None and fallback is not None:
            fs = fallback.get(f.name)
        if fs is None:
            continue
        if f.default is not dataclasses.MISSING and fs.default is REQUIRED:
            fs = dataclasses.replace(fs, default=f.default)
        if fs.kind == "integer" and str(f.type).startswith("float"):
            fs = dataclasses.replace(fs, kind="number")  # a float field with a whole default
        out[f.name] = fs
    return out


def unit(name: str, fs: FieldSpec) -> str:
    return unit_of(name) if fs.unit is None else fs.unit


# --- pydantic models -------------------------------------------------------------------------

_STRICT = ConfigDict(extra="forbid", strict=True)


def _byte_limit(max_bytes: int) -> Any:
    def check(text: str) -> str:
        if len(text.encode("utf-8", "surrogatepass")) > max_bytes or text in (".", ".."):
            raise ValueError(f"longer than {max_bytes} bytes")
        return text

    return check


def _annotation(fs: FieldSpec) -> Any:
    if fs.kind == "number":
        bounds: dict[str, float] = {}
        if fs.low is not None:
            bounds["ge" if fs.low_inclusive else "gt"] = fs.low
        if fs.high is not None:
            bounds["le" if fs.high_inclusive else "lt"] = fs.high
        # strict: an int is a number, a bool or a string is not
        ann: Any = Annotated[float, Field(allow_inf_nan=False, **bounds)]
    elif fs.kind == "integer":
        bounds = {}
        if fs.low is not None:
            bounds["ge" if fs.low_inclusive else "gt"] = int(fs.low)
        if fs.high is not None:
            bounds["le" if fs.high_inclusive else "lt"] = int(fs.high)
        ann = Annotated[int, Field(**bounds)]
    elif fs.kind == "bool":
        ann = bool
    elif fs.kind == "string":
        constraints: dict[str, Any] = {}
        if fs.name_like:
            constraints["min_length"] = 1
            # no C0/C1 control characters (NUL, newline, ...) and no path separators
            constraints["pattern"] = r"^[^\x00-\x1f\x7f-\x9f/\\]+$"
        ann = Annotated[str, Field(**constraints)]
        if fs.max_bytes is not None:
            ann = Annotated[ann, AfterValidator(_byte_limit(fs.max_bytes))]
    elif fs.kind == "choice":
        ann = Literal[tuple(fs.choices)]  # type: ignore[valid-type]
    elif fs.kind == "table":
        ann = dict[str, Any]
    elif fs.kind == "list":
        ann = list[Any]
    else:
        raise AssertionError(fs.kind)
    return ann | None if fs.optional else ann


def pydantic_field(name: str, fs: FieldSpec) -> tuple[Any, Any]:
    """``(annotation, FieldInfo)`` for ``pydantic.create_model``; JSON Schema shows unit, doc."""
    extra = {"unit": unit(name, fs)} if unit(name, fs) else {}
    default = ... if fs.required else fs.default
    if isinstance(default, tuple):
        default = list(default)
    description = fs.doc + (f" [{unit(name, fs)}]" if unit(name, fs) else "")
    info = Field(default, description=description or None, json_schema_extra=extra or None)
    return _annotation(fs), info


def model_for(
    name: str,
    specs: Mapping[str, FieldSpec],
    *,
    all_optional: bool = False,
    extra_fields: Mapping[str, tuple[Any, Any]] | None = None,
    doc: str | None = None,
) -> type[BaseModel]:
    """A strict pydantic model of ``specs`` (``all_optional``: an overrides table)."""
    fields_: dict[str, Any] = {}
    for fname, fs in specs.items():
        if all_optional:
            # absent means "keep": default None, but TOML has no null, so the type stays
            fs = dataclasses.replace(fs, default=None)
        fields_[fname] = pydantic_field(fname, fs)
    fields_.update(extra_fields or {})
    model = create_model(name, __config__=_STRICT, **fields_)
    if doc:
        model.__doc__ = doc
    return model


# --- errors ----------------------------------------------------------------------------------


def show(value: Any, limit: int = 60) -> str:
    """A value as the refusal shows it: its repr, cut to one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: Any) -> str:
    return {bool: "bool", int: "int", float: "float", str: "str", list: "array", dict: "table"}.get(
        type(value), type(value).__name__
    )


def refusal(fs: FieldSpec, value: Any) -> str:
    """The message for a value ``fs`` does not allow: what is allowed, and what was given."""
    allowed = fs.allowed()
    numeric = fs.kind in ("number", "integer")
    if numeric and (isinstance(value, bool) or not isinstance(value, int | float)):
        return f"must be a number, got {_type_name(value)} {show(value)}; allowed: {allowed}"
    if fs.kind == "number" and isinstance(value, int) and not isinstance(value, bool):
        try:
            float(value)
        except OverflowError:
            return f"must be {allowed}, got an integer too large for a float"
    return f"must be {allowed}, got {show(value)}"


def first_error(err: ValidationError, order: Sequence[str]) -> dict[str, Any]:
    """The error a user sees first: an unknown key (alphabetical), then fields in order."""
    errors = err.errors()
    unknown = sorted(
        (e for e in errors if e["type"] == "extra_forbidden"), key=lambda e: str(e["loc"][0])
    )
    if unknown:
        return unknown[0]
    rank = {name: i for i, name in enumerate(order)}
    return min(errors, key=lambda e: rank.get(str(e["loc"][0]) if e["loc"] else "", len(rank)))


def validate(
    model: type[BaseModel],
    data: Any,
    source: str,
    prefix: str = "",
    *,
    specs: Mapping[str, FieldSpec],
    unknown_word: str = "field",
    allowed_extra: Iterable[str] = (),
) -> dict[str, Any]:
    """Check ``data`` against ``model``; the first problem becomes a one-line InputError.

    Returns the fields the data gave (validated values; absent fields stay absent).
    """
    where = prefix.rstrip(".") or "table"
    if not isinstance(data, Mapping):
        raise InputError(source, where, f"must be a table, got {_type_name(data)} {show(data)}")
    non_str = [k for k in data if not isinstance(k, str)]
    if non_str:
        raise InputError(source, where, f"keys must be strings, got {show(non_str[0])}")
    try:
        checked = model.model_validate(plain(data))
    except ValidationError as err:
        e = first_error(err, list(specs))
        loc = [str(p) for p in e["loc"]]
        name = loc[0] if loc else where
        key = f"{prefix}{name}"
        if e["type"] == "extra_forbidden":
            allowed = ", ".join([*allowed_extra, *specs])
            raise InputError(source, key, f"unknown {unknown_word}; allowed: {allowed}") from None
        if e["type"] == "missing":
            raise InputError(source, key, "missing required field") from None
        fs = specs.get(name)
        if fs is None or (len(loc) > 1 and fs.kind not in ("table", "list")):
            raise InputError(source, key, e["msg"]) from None
        raise InputError(source, key, refusal(fs, e.get("input"))) from None
    return {k: getattr(checked, k) for k in data}


# --- TOML ------------------------------------------------------------------------------------


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """A TOML file as a dict, refusing in one line what cannot be one.

    Only a regular file is opened (a FIFO or a device would block or never end), of at most
    ``MAX_FILE_BYTES``; its bytes must be UTF-8 TOML.
    """
    path = Path(path)
    source = str(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError(source, "file", f"no such {what}") from None
    except OSError as err:
        raise InputError(source, "file", f"cannot be read ({err.strerror or err})") from None
    if stat.S_ISDIR(info.st_mode):
        raise InputError(source, "file", f"is a folder, not a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise InputError(
            source, "file", f"is not a regular file (a pipe or a device); need a {what}"
        )
    if info.st_size > MAX_FILE_BYTES:
        raise InputError(
            source, "file", f"is {info.st_size} bytes; a {what} may be at most {MAX_FILE_BYTES}"
        )
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as err:  # no permission, ...: still one line, no traceback
        raise InputError(source, "file", f"cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(
            source, "toml", f"not UTF-8 text ({err.reason} at byte {err.start})"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(source, "toml", f"not valid TOML ({err})") from None
    except RecursionError:
        raise InputError(source, "toml", "nested too deeply") from None


def plain(value: Any) -> Any:
    """Mappings and tuples back to dicts and lists, for TOML and JSON."""
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    return value


def dumps_toml(data: Mapping[str, Any]) -> str:
    """TOML text of nested dicts (tomli-w: every string, control characters too, round-trips)."""
    return tomli_w.dumps(plain(data))
