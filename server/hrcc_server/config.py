"""Configuration files: one validation style for every section, with per-key messages.

A section is a :class:`ConfigModel` (pydantic v2): strict types (a string is not a number, a
bool is not an integer), unknown keys refused. :func:`load_config` reads a TOML file against a
table of sections that the composition root passes (``robot_server.CONFIG_SECTIONS``) and
reports every problem of the file at once, each as ``[section] key: expected …, got …``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import tomllib
from hrcc.errors import HrccError, UnreadableFileError
from pydantic import BaseModel, ConfigDict, Field, ValidationError

EXIT_BAD_CONFIG = 2

# TOML gives arrays as lists, Python callers often pass tuples: a sequence field accepts both
# (its items stay strict). Use as ``Annotated[list[float], LIST_OR_TUPLE]``.
LIST_OR_TUPLE: Any = Field(strict=False)


class ConfigError(HrccError):
    """A configuration file or table holds a value we cannot use; the message names it."""

    exit_code = EXIT_BAD_CONFIG


class ConfigModel(BaseModel):
    """The base of every configuration section: strict, closed, validated on assignment."""

    model_config = ConfigDict(strict=True, extra="forbid", validate_assignment=True)


Section = TypeVar("Section")
STRICT = ConfigDict(strict=True, extra="forbid")  # for pydantic dataclasses (positional use)


def parse_section(model: type[Section], values: Any, where: str) -> Section:
    """Validate one table; every problem in it is named in one :class:`ConfigError`."""
    lines: list[str] = []
    parsed = collect(model, values, where, lines)
    if lines:
        raise ConfigError(_report(where, lines))
    return parsed  # type: ignore[return-value]


def collect(model: type[Section], values: Any, where: str, lines: list[str]) -> Section | None:
    """Validate one table against a :class:`ConfigModel` or a pydantic dataclass; on failure
    add its ``[section] key: …`` lines to ``lines`` (to report a whole file at once)."""
    try:
        if _is_model(model):
            return model.model_validate(values)  # type: ignore[attr-defined]
        if not isinstance(values, Mapping):
            lines.append(f"{where}: expected a table, got {_shown(values)}")
            return None
        return model(**values)
    except ValidationError as exc:
        lines += error_lines(where, model, exc)
        return None


def load_config(sections: Mapping[str, type[BaseModel]],
                path: str | Path | None = None, what: str = "config",
                optional: tuple[str, ...] = ()) -> dict[str, Any]:
    """Read the TOML file (or nothing): every section in ``sections`` validated, defaults for
    those left out (None for those in ``optional``). Unknown sections and every wrong key are
    reported together."""
    raw: dict[str, Any] = read_toml(path, what) if path is not None else {}
    lines = [f"[{name}]: unknown section; known: {', '.join(sections)}"
             for name in raw if name not in sections]
    config = {name: None if name in optional and name not in raw
              else collect(model, raw.get(name, {}), f"[{name}]", lines)
              for name, model in sections.items()}
    if lines:
        raise ConfigError(_report(f"{what} {path}" if path else what, lines))
    return config


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; a missing/unreadable file or bad syntax is one clear message."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise UnreadableFileError(f"cannot read the {what} {path}: {reason}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path} is not valid TOML: {exc}") from None


def _report(where: str, lines: list[str]) -> str:
    if len(lines) == 1:
        return lines[0] if lines[0].startswith(where) else f"{where}: {lines[0]}"
    return f"{where}: {len(lines)} problems\n  " + "\n  ".join(lines)


def report(where: str, lines: list[str]) -> ConfigError:
    """The one error for all ``lines`` found in ``where`` (a file)."""
    return ConfigError(_report(where, lines))


def error_lines(where: str, model: Any, exc: ValidationError) -> list[str]:
    """``[section] key: expected …, got …`` for each error pydantic found."""
    lines = []
    for error in exc.errors():
        loc = _dotted(error["loc"])
        text = describe(error, model)
        lines.append(f"{where} {loc}: {text}" if loc else f"{where} {text}")
    return lines


def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


_EXPECTED = {
    "int_type": "an integer",
    "float_type": "a number",
    "string_type": "a string",
    "bool_type": "true or false",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "finite_number": "a finite number",
    "int_from_float": "an integer",
}

_EXPECTED_WITH = {  # pydantic's context names the bound
    "greater_than": "a number > {gt}",
    "greater_than_equal": "a number >= {ge}",
    "less_than": "a number < {lt}",
    "less_than_equal": "a number <= {le}",
    "literal_error": "one of {expected}",
    "enum": "one of {expected}",
    "too_short": "at least {min_length} items",
    "too_long": "at most {max_length} items",
    "string_too_short": "a non-empty string",
    "string_pattern_mismatch": "text matching {pattern}",
}


def describe(error: Any, model: Any) -> str:
    """``expected …, got …`` (or ``unknown key; known: …``) for one pydantic error."""
    kind, got = error["type"], _shown(error.get("input"))
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        known = _known_keys(model, error["loc"][:-1])
        return "unknown key" + (f"; known: {', '.join(known)}" if known else "")
    if kind == "missing":
        return "missing (required)"
    if kind in ("value_error", "assertion_error"):
        return str(error.get("ctx", {}).get("error", error["msg"]))  # written in full
    if kind in _EXPECTED:
        return f"expected {_EXPECTED[kind]}, got {got}"
    if kind in _EXPECTED_WITH:
        bounds = {key: _plain(value) for key, value in error.get("ctx", {}).items()}
        return f"expected {_EXPECTED_WITH[kind].format(**bounds)}, got {got}"
    return f"{error['msg'][:1].lower()}{error['msg'][1:]}, got {got}"


def _plain(value: Any) -> Any:
    """0.0 -> 0 in a message (a bound written as a float reads better whole)."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _known_keys(model: Any, loc: tuple[Any, ...]) -> list[str]:
    """The field names of the (sub)model at ``loc``, to list next to an unknown key."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        field = _fields(current).get(part)
        current = _model_in(field.annotation) if field is not None else None
        if current is None:
            return []
    return list(_fields(current))


def _fields(model: Any) -> dict[str, Any]:
    """The fields of a pydantic model or pydantic dataclass (else none)."""
    return dict(getattr(model, "__pydantic_fields__", None) or {}) if isinstance(model, type) \
        else {}


def _is_model(value: Any) -> bool:
    return isinstance(value, type) and issubclass(value, BaseModel)


def _model_in(annotation: Any) -> Any:
    """The model class inside ``X``, ``X | None``, ``list[X]``, ``tuple[X, ...]``."""
    if _fields(annotation):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _model_in(arg)
        if found is not None:
            return found
    return None
