"""The search space of ``gcpgp-opt tune`` as data: a YAML file of config keys with their ranges or choices.

Format (the shipped default is ``configs/tune_space.yaml``, :data:`DEFAULT_SPACE_PATH`)::

    parameters:
      cost.weights.progress: {low: 1.0, high: 10.0}            # float, uniform
      speed_qp.w_v: {low: 2.0, high: 30.0, log: true}          # float, log-uniform (low > 0)
      selector.rollout_steps: {type: int, low: 20, high: 60, step: 10}
      cost.progress_reference: {choices: [best, predictor]}    # categorical

Keys are dotted keys of :class:`gcpgp_opt.opt.config.GCPGPOptConfig`. :func:`load_space` checks the file and
then applies every key at both ends of its range (every choice of a categorical) to the base config through
:func:`gcpgp_opt.opt.config.load_opt_config`: an unknown key, a wrong type or a value the config's range checks
refuse is a one-line :class:`SpaceError` before any trial runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcpgp_opt.errors import UserError
from gcpgp_opt.resources import config_path

DEFAULT_SPACE_PATH = config_path("tune_space.yaml")
"""The shipped search space (``configs/tune_space.yaml``)."""

KINDS = ("float", "int", "categorical")
_FIELDS = frozenset(("type", "low", "high", "log", "step", "choices"))


class SpaceError(UserError):
    """A search-space file is missing, malformed, or names a key or value the planner config refuses."""


@dataclass(frozen=True)
class Parameter:
    """One searched config key.

    Attributes:
        key: dotted config key (also the Optuna parameter name).
        kind: ``float``, ``int`` or ``categorical``.
        low, high: range ends (float / int), inclusive.
        log: sample on a log scale.
        step: grid step (None: continuous / every integer).
        choices: the values of a categorical.
    """

    key: str
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: Any) -> Any:
        """The value of this key in ``trial`` (an ``optuna.Trial``)."""
        if self.kind == "categorical":
            return trial.suggest_categorical(self.key, list(self.choices))
        low, high = float(self.low or 0), float(self.high or 0)  # both set for a range (checked at load)
        if self.kind == "int":
            return trial.suggest_int(self.key, int(low), int(high), step=int(self.step or 1), log=self.log)
        return trial.suggest_float(self.key, low, high, step=self.step, log=self.log)

    def probe_values(self) -> tuple[Any, ...]:
        """The values checked against the config before any trial: both ends, or every choice."""
        return self.choices if self.kind == "categorical" else (self.low, self.high)


@dataclass(frozen=True)
class SearchSpace:
    """The parameters of a study, in file order; ``source`` is the file they came from."""

    parameters: tuple[Parameter, ...]
    source: str = ""

    def suggest(self, trial: Any) -> dict[str, Any]:
        """Dotted key -> value for ``trial``: the overrides of ``load_opt_config``."""
        return {p.key: p.suggest(trial) for p in self.parameters}

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)


def _number(v: Any, where: str, integer: bool) -> float | int:
    ok = isinstance(v, int) if integer else isinstance(v, int | float)
    if isinstance(v, bool) or not ok or not math.isfinite(float(v)):
        raise SpaceError(f"{where} must be {'an integer' if integer else 'a finite number'}, got {v!r}")
    return v if integer else float(v)


def _choices(key: str, spec: dict[str, Any], where: str) -> Parameter:
    extra = sorted(set(spec) - {"type", "choices"})
    choices = spec["choices"]
    if extra:
        raise SpaceError(f"{where}: a categorical takes only choices, not {', '.join(extra)}")
    if not isinstance(choices, list) or not choices:
        raise SpaceError(f"{where}: choices must be a non-empty list, got {choices!r}")
    bad = [c for c in choices if not isinstance(c, str | int | float | bool)]
    if bad or len(set(map(repr, choices))) != len(choices):
        raise SpaceError(f"{where}: choices must be distinct strings, numbers or true/false, got {choices!r}")
    return Parameter(key=key, kind="categorical", choices=tuple(choices))


def _parameter(key: str, spec: Any, where: str) -> Parameter:
    if not isinstance(spec, dict):
        raise SpaceError(f"{where}: expected a mapping like {{low: 0.5, high: 2.0}}, got {spec!r}")
    unknown = sorted(set(spec) - _FIELDS)
    kind = spec.get("type", "categorical" if "choices" in spec else "float")
    if unknown or kind not in KINDS:
        what = f"unknown field(s) {', '.join(unknown)}" if unknown else f"type {kind!r} is not one of {KINDS}"
        raise SpaceError(f"{where}: {what}")
    if kind == "categorical":
        if "choices" not in spec:
            raise SpaceError(f"{where}: a categorical needs choices")
        return _choices(key, spec, where)
    if "low" not in spec or "high" not in spec or "choices" in spec:
        raise SpaceError(f"{where}: a {kind} range needs low and high (and no choices)")
    integer = kind == "int"
    low, high = _number(spec["low"], f"{where}: low", integer), _number(spec["high"], f"{where}: high", integer)
    log, step = spec.get("log", False), spec.get("step")
    if not isinstance(log, bool):
        raise SpaceError(f"{where}: log must be true or false, got {log!r}")
    if step is not None and _number(step, f"{where}: step", integer) <= 0:
        raise SpaceError(f"{where}: step must be > 0, got {step!r}")
    if not low < high:
        raise SpaceError(f"{where}: low ({low}) must be below high ({high})")
    if log and (low <= 0 or step is not None and not integer):
        raise SpaceError(f"{where}: a log range needs low > 0 (got {low}) and no float step")
    return Parameter(key=key, kind=kind, low=low, high=high, log=log, step=step)


def parse_space(data: Any, source: str) -> SearchSpace:
    """A :class:`SearchSpace` from the parsed YAML ``data`` (format: module docstring); no config check."""
    if not isinstance(data, dict) or set(data) != {"parameters"} or not isinstance(data["parameters"], dict):
        raise SpaceError(f"{source}: expected one top-level mapping 'parameters: {{KEY: {{low, high}}, ...}}'")
    if not data["parameters"]:
        raise SpaceError(f"{source}: 'parameters' is empty; list at least one config key")
    params = []
    for key, spec in data["parameters"].items():
        if not isinstance(key, str) or not key.strip() or " " in key:
            raise SpaceError(f"{source}: parameter key {key!r} is not a dotted config key")
        params.append(_parameter(key, spec, f"{source}: parameter {key}"))
    return SearchSpace(parameters=tuple(params), source=source)


def check_space(space: SearchSpace, base: str | Path | None = None) -> None:
    """Apply every parameter at each of its probe values to ``base`` (default: the shipped config).

    Raises:
        SpaceError: one line naming the file, the key and the value the config refused.
    """
    from gcpgp_opt.config import ConfigError
    from gcpgp_opt.opt.config import load_opt_config

    load_opt_config(base)
    for p in space.parameters:
        for value in p.probe_values():
            try:
                load_opt_config(base, overrides={p.key: value})
            except ConfigError as exc:
                reason = str(exc).split("(with overrides)", 1)[-1].lstrip(".: ")
                raise SpaceError(f"{space.source}: parameter {p.key} = {value!r}: {reason}") from exc


def load_space(path: str | Path | None = None, base: str | Path | None = None) -> SearchSpace:
    """Read, parse and check the search-space file ``path`` (default :data:`DEFAULT_SPACE_PATH`) against the
    base config ``base`` (default ``configs/gcpgp_opt.yaml``).

    Raises:
        SpaceError: missing file, malformed YAML, bad range, unknown key or refused value (one line).
    """
    import yaml

    p = Path(path) if path is not None else DEFAULT_SPACE_PATH
    if not p.is_file():
        raise SpaceError(f"{p}: search-space file not found")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise SpaceError(f"{p}: malformed YAML ({str(exc).splitlines()[0]})") from exc
    space = parse_space(data, str(p))
    check_space(space, base)
    return space
