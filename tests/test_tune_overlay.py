"""The tuned YAML overlay round-trips through the config system; the ``--pick`` rules on a Pareto front."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, load_opt_config
from gcpgp_opt.tuning import write_overlay
from gcpgp_opt.tuning.output import pick_trial
from gcpgp_opt.tuning.study import TuneError, quotas


def test_overlay_round_trip(tmp_path: Path) -> None:
    params = {"cost.weights.progress": 7.25, "selector.hysteresis": 0.05, "cost.progress_reference": "best"}
    path = write_overlay(tmp_path / "tuned.yaml", DEFAULT_CONFIG_PATH, params, ["tuned for a test"])
    text = path.read_text()
    assert text.startswith("# tuned for a test\n")
    data = yaml.safe_load(text)
    assert data == {
        "cost": {"weights": {"progress": 7.25}, "progress_reference": "best"},
        "selector": {"hysteresis": 0.05},
    }
    assert load_opt_config(path) == load_opt_config(DEFAULT_CONFIG_PATH, overrides=params)


def test_overlay_of_a_custom_base_keeps_its_settings(tmp_path: Path) -> None:
    base = tmp_path / "base.yaml"
    base.write_text(
        DEFAULT_CONFIG_PATH.read_text().replace("enabled: true              # GC-PGP", "enabled: false  # GC-PGP")
    )
    path = write_overlay(tmp_path / "tuned.yaml", base, {"cost.weights.ttc": 3.5})
    cfg = load_opt_config(path)
    assert cfg.predictor.enabled is False and cfg.cost.weights.ttc == 3.5
    assert cfg == load_opt_config(base, overrides={"cost.weights.ttc": 3.5})


def test_pick_rules() -> None:
    import optuna
    from optuna.distributions import FloatDistribution

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(directions=["maximize", "minimize"])
    for i, values in enumerate([(0.90, 0.10), (0.95, 0.50), (0.93, 0.20), (0.80, 0.60)]):
        study.add_trial(
            optuna.trial.create_trial(
                params={"x": float(i)}, distributions={"x": FloatDistribution(0, 10)}, values=list(values)
            )
        )
    objectives = ("cls_nr", "tpi")
    assert pick_trial(study, objectives, "first").number == 1  # best CLS-NR on the front
    assert pick_trial(study, objectives, "knee").number == 2  # nearest the ideal point (0.95, 0.10)
    assert pick_trial(study, objectives, "trial:3").number == 3
    with pytest.raises(TuneError, match="no complete trial"):
        pick_trial(study, objectives, "trial:9")
    with pytest.raises(TuneError, match="first, knee or trial:N"):
        pick_trial(study, objectives, "best")


def test_quotas() -> None:
    assert quotas(5, 2) == [3, 2] and quotas(1, 4) == [1] and sum(quotas(60, 7)) == 60
