"""YAML configuration → validated frozen dataclasses.

Every config file in ``configs/`` maps onto a (nested) frozen dataclass whose field types say what is valid:
``Literal`` choices and range-constrained numbers (``Annotated[float, Field(gt=0)]``, see :data:`Positive` and
its siblings). :func:`load_config` validates a file with pydantic (strict types, no unknown keys, no ``.inf`` /
NaN) and turns the first failure into a one-line :class:`ConfigError` naming the file and the dotted key, e.g.
``configs/gcpgp_opt.yaml: cost.weights.ttc: must be >= 0 (got -1)``. Checks across fields stay in the
dataclasses' ``__post_init__``. Units live in the field comments / YAML comments.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import pydantic
import yaml
from pydantic import Field

from gcpgp_opt import resources

T = TypeVar("T")

CONFIG_DIR = resources.CONFIG_DIR
"""The shipped configs (see :mod:`gcpgp_opt.resources`)."""

VALIDATION = pydantic.ConfigDict(extra="forbid", allow_inf_nan=False)
"""pydantic settings of the config dataclasses (``pydantic.dataclasses.dataclass(frozen=True, config=VALIDATION)``):
unknown keys and non-finite numbers are errors. Files are validated strictly on top (:func:`load_config`)."""

Positive = Annotated[float, Field(gt=0)]
"""A finite number > 0."""
NonNegative = Annotated[float, Field(ge=0)]
"""A finite number >= 0."""
Negative = Annotated[float, Field(lt=0)]
"""A finite number < 0."""
Fraction = Annotated[float, Field(ge=0, le=1)]
"""A finite number in [0, 1]."""
OpenFraction = Annotated[float, Field(gt=0, le=1)]
"""A finite number in (0, 1]."""
AtLeastOne = Annotated[int, Field(ge=1)]
"""An integer >= 1."""
Count = Annotated[int, Field(ge=0)]
"""An integer >= 0."""


class ConfigError(ValueError):
    """A configuration file is missing, malformed, or has unknown/invalid keys."""


_ADAPTERS: dict[type[Any], pydantic.TypeAdapter[Any]] = {}


def _adapter(cls: type[Any]) -> pydantic.TypeAdapter[Any]:
    """The validator of a file for ``cls`` (built once per class)."""
    if cls not in _ADAPTERS:
        # A wrapper model carries the settings to plain stdlib dataclasses too (they inherit the enclosing
        # config); pydantic dataclasses keep their own (VALIDATION), under the strict mode of the call.
        wrapper = pydantic.create_model(
            f"{cls.__name__}File",
            __config__=pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False),
            value=(cls, ...),
        )
        _ADAPTERS[cls] = pydantic.TypeAdapter(wrapper)
    return _ADAPTERS[cls]


def _dotted(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _describe(err: Any) -> str:
    """The message of one pydantic error (its location aside)."""
    kind, ctx, got = err["type"], err.get("ctx") or {}, err.get("input")
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind in bounds:
        bound = next(iter(ctx.values()))
        return f"must be {bounds[kind]} {f'{bound:g}' if isinstance(bound, float) else bound} (got {got!r})"
    expected = {
        "finite_number": "a finite number",
        "float_type": "a number",
        "float_parsing": "a number",
        "int_type": "an integer",
        "int_from_float": "an integer",
        "int_parsing": "an integer",
        "bool_type": "true/false",
        "bool_parsing": "true/false",
        "string_type": "a string",
        "tuple_type": "a list",
        "list_type": "a list",
        "dataclass_type": "a mapping",
        "dict_type": "a mapping",
        "model_type": "a mapping",
    }
    if kind == "finite_number":
        return f"must be finite (got {got!r})"
    if kind in expected:
        return f"expected {expected[kind]}, got {got!r}"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')} (got {got!r})"
    if kind in ("value_error", "assertion_error"):
        return str(ctx.get("error", err["msg"]))
    if kind in ("too_short", "too_long"):
        bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        return f"expected {'at least' if kind == 'too_short' else 'at most'} {bound} item(s), got {len(got)}"
    if kind == "missing":
        return "missing key"
    return f"{str(err['msg'])[:1].lower()}{str(err['msg'])[1:]} (got {got!r})"


def _one_line(exc: pydantic.ValidationError, where: str) -> ConfigError:
    errors = exc.errors(include_url=False)
    unknown = [e for e in errors if e["type"] in ("unexpected_keyword_argument", "extra_forbidden")]
    if unknown:  # every unknown key of the first section that has some, in one message
        parent = tuple(unknown[0]["loc"][1:-1])
        keys = [str(e["loc"][-1]) for e in unknown if tuple(e["loc"][1:-1]) == parent]
        section = f"{_dotted(parent)}: " if parent else ""
        return ConfigError(f"{where}: {section}unknown key(s) {', '.join(keys)}")
    first = errors[0]
    key = _dotted(first["loc"][1:])
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return ConfigError(f"{where}: {key + ': ' if key else ''}{_describe(first)}{more}".replace("\n", " "))


def config_from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Validate a plain mapping (as read from YAML) into the dataclass ``cls``; missing keys take the defaults.

    Types are strict (``1`` is no boolean, ``2.0`` no integer; lists become tuples), unknown keys and
    ``.inf`` / NaN are rejected, then the field constraints and each dataclass' ``__post_init__`` run.

    Raises:
        ConfigError: the first failure, one line: ``<where>: <dotted.key>: <what is wrong>``.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: top level must be a mapping")
    try:
        text = json.dumps({"value": data}, allow_nan=True, default=repr)
    except (TypeError, ValueError) as exc:  # e.g. non-string keys that JSON cannot carry
        raise ConfigError(f"{where}: not a plain mapping ({exc})") from exc
    try:
        return _adapter(cls).validate_json(text, strict=True).value  # type: ignore[no-any-return]
    except pydantic.ValidationError as exc:
        raise _one_line(exc, where) from None


def load_config(cls: type[T], path: str | os.PathLike[str]) -> T:
    """Load a YAML file into the dataclass ``cls`` (see :func:`config_from_dict`).

    Raises:
        ConfigError: missing or non-UTF-8 file, bad YAML, unknown key, wrong type, or a failed range check.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: config file not found")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: malformed YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping")
    return config_from_dict(cls, data, str(p))


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Plain-dict form of a dataclass config (tuples become lists), for checkpoints and results files."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return conv(cfg)  # type: ignore[no-any-return]
