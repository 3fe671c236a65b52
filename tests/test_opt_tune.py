"""``gcpgp-opt tune``: YAML rewriting keeps comments, the command refuses seed 0 and writes a loadable config."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from handbuilt import toy_scenario

from gcpgp_opt.commands import tune
from gcpgp_opt.errors import UserError
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, load_opt_config


def _args(tmp_path: Path, **kw: object) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    tune.add_arguments(p)
    ns = p.parse_args(["--out", str(tmp_path / "best.yaml")])
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_write_yaml_replaces_values_and_keeps_comments(tmp_path: Path) -> None:
    text = tune.write_yaml(DEFAULT_CONFIG_PATH.read_text(), {"progress": 7.25, "hysteresis": 0.05})
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("progress:"))
    assert "7.25" in line and "# [-]" in line
    out = tmp_path / "t.yaml"
    out.write_text(text)
    cfg = load_opt_config(out)
    assert cfg.cost.weights.progress == 7.25 and cfg.selector.hysteresis == 0.05
    with pytest.raises(ValueError, match="not found"):
        tune.write_yaml("a: 1\n", {"progress": 1.0})


def test_tune_refuses_the_measurement_seed(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="measurement seed"):
        tune.run(_args(tmp_path, seed=0))


def test_tune_one_trial_writes_a_loadable_yaml(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import gcpgp_opt.scenarios.suite as suite

    monkeypatch.setattr(suite, "load_suite", lambda *a, **k: [toy_scenario(num_iterations=6)])
    args = _args(tmp_path, trials=1, num_scenarios=1, max_iterations=6)
    args.base = str(tmp_path / "base.yaml")
    Path(args.base).write_text(
        DEFAULT_CONFIG_PATH.read_text().replace(
            "enabled: true              # GC-PGP", "enabled: false             # GC-PGP"
        )
    )
    assert tune.run(args) == 0
    cfg = load_opt_config(tmp_path / "best.yaml")
    assert cfg.predictor.enabled is False  # untouched keys come from the base
    assert (tmp_path / "best.yaml").read_text().startswith("# tuned by `gcpgp-opt tune`")
