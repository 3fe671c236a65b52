"""What ``gcpgp-opt tune`` writes: the output folder's rules, the YAML overlay, the pick rule, pictures, report.

Output folder: new or empty, or one that already holds this study (its ``tune.json`` has the same request:
study, storage, objectives, space, base, tuning scenarios, sampler); anything else is refused with one line.

Pick rule (``--pick``), applied to the finished trials:

* ``first`` (default): single objective: the best trial; several: the Pareto-front trial best in the first
  objective (ties: the next objectives, then the lower trial number).
* ``knee``: the Pareto-front trial nearest the ideal point after scaling each objective to [0, 1] over the front.
* ``trial:N``: trial number N (complete).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcpgp_opt.tuning.config import REQUEST_FILE
from gcpgp_opt.tuning.study import OBJECTIVES, TuneError

OVERLAY_FILE = "tuned.yaml"
REPORT_FILE = "report.md"
FORMAT = "gcpgp-opt-tune-v1"


def sha256_file(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _first_difference(old: dict[str, Any], new: dict[str, Any]) -> str | None:
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            return key
    return None


def prepare_out(out: Path, request: dict[str, Any]) -> bool:
    """Check (create) the output folder; True when it already holds this study (the run resumes it).

    Raises:
        TuneError: a file, an unwritable or foreign non-empty folder, or this folder's study made differently.
    """
    if out.exists() and not out.is_dir():
        raise TuneError(f"--out {out} is an existing file, not a directory")
    out.mkdir(parents=True, exist_ok=True)
    marker = out / REQUEST_FILE
    if not marker.is_file():
        entries = sorted(p.name for p in out.iterdir())
        if entries:
            raise TuneError(f"--out {out} is not empty ({entries[0]}, ...) and holds no tuning study; choose another")
        marker.write_text(json.dumps({"format": FORMAT, "request": request}, indent=2) + "\n")
        return False
    try:
        doc = json.loads(marker.read_text())
        old = doc["request"] if doc.get("format") == FORMAT else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        old = None
    if not isinstance(old, dict):
        raise TuneError(f"--out {out}: {REQUEST_FILE} is unreadable; choose another --out")
    key = _first_difference(old, request)
    if key is not None:
        raise TuneError(
            f"--out {out} holds study {old.get('study_name')!r} made with another {key}; repeat its options or "
            "choose another --out"
        )
    return True


def nested(params: dict[str, Any]) -> dict[str, Any]:
    """Dotted keys -> nested mappings (``{"a.b": 1}`` -> ``{"a": {"b": 1}}``)."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        cur = out
        *parents, leaf = key.split(".")
        for part in parents:
            cur = cur.setdefault(part, {})
        cur[leaf] = value
    return out


def _changed(cfg: dict[str, Any], default: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        if isinstance(value, dict):
            out.update(_changed(value, default.get(key, {}), f"{prefix}{key}."))
        elif value != default.get(key):
            out[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
    return out


def overlay_params(base: str | Path, params: dict[str, Any]) -> dict[str, Any]:
    """Dotted key -> value of every setting of ``base`` + ``params`` that differs from the config's defaults,
    plus every tuned key: a file of these loads alone to the same config (the shipped YAML equals the defaults).
    """
    from gcpgp_opt.config import config_to_dict
    from gcpgp_opt.opt.config import GCPGPOptConfig, load_opt_config

    cfg = config_to_dict(load_opt_config(base, overrides=params))
    out = _changed(cfg, config_to_dict(GCPGPOptConfig()))
    out.update({k: float(v) if isinstance(v, float) else v for k, v in params.items()})
    return dict(sorted(out.items()))


def write_overlay(path: str | Path, base: str | Path, params: dict[str, Any], header: Sequence[str] = ()) -> Path:
    """Write the YAML overlay of ``base`` + ``params`` (``yaml.safe_dump`` of the nested overrides, comment lines
    ``header`` on top); checks that it loads to the same config. Use it with
    ``--planner-config gcpgp-opt=FILE`` or ``build_planner("gcpgp-opt", config=FILE)``."""
    import yaml

    from gcpgp_opt.opt.config import load_opt_config

    p = Path(path)
    text = "".join(f"# {line}\n" for line in header)
    p.write_text(text + yaml.safe_dump(nested(overlay_params(base, params)), sort_keys=True))
    if load_opt_config(p) != load_opt_config(base, overrides=params):
        raise TuneError(f"{p}: the written overlay does not load to the tuned config")  # a bug, never expected
    return p


def _signed(trial: Any, objectives: Sequence[str]) -> tuple[float, ...]:
    """Trial values turned so that larger is better."""
    vals = trial.values
    return tuple(v if OBJECTIVES[o].direction == "maximize" else -v for o, v in zip(objectives, vals, strict=True))


def pick_trial(study: Any, objectives: Sequence[str], rule: str) -> Any:
    """The trial whose config is written (module docstring).

    Raises:
        TuneError: no complete trial, an unknown rule, or ``trial:N`` naming no complete trial.
    """
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not done:
        raise TuneError(f"study {study.study_name!r} has no complete trial to pick")
    if rule.startswith("trial:"):
        num = rule.partition(":")[2]
        hit = [t for t in done if str(t.number) == num.strip()]
        if not hit:
            raise TuneError(f"--pick {rule}: no complete trial with that number")
        return hit[0]
    front = study.best_trials if len(objectives) > 1 else [study.best_trial]
    if rule == "first":
        return max(front, key=lambda t: (_signed(t, objectives), -t.number))
    if rule == "knee":
        vals = [_signed(t, objectives) for t in front]
        lo = [min(c) for c in zip(*vals, strict=True)]
        hi = [max(c) for c in zip(*vals, strict=True)]

        def gap(v: tuple[float, ...]) -> float:
            return math.fsum(((h - x) / (h - lw) if h > lw else 0.0) ** 2 for x, lw, h in zip(v, lo, hi, strict=True))

        return min(zip(front, vals, strict=True), key=lambda tv: (gap(tv[1]), tv[0].number))[0]
    raise TuneError(f"--pick must be first, knee or trial:N, got {rule!r}")
