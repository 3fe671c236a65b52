"""``gcpgp-opt tune`` search-space file and request checks: the shipped space loads, unknown keys / bad ranges /
refused values are one line before any trial, ``--split eval`` and seed 0 are refused, a foreign --out too."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcpgp_opt.cli import main
from gcpgp_opt.tuning import DEFAULT_SPACE_PATH, SpaceError, TuneConfig, load_space
from gcpgp_opt.tuning.output import prepare_out
from gcpgp_opt.tuning.study import TuneError


def _space(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "space.yaml"
    p.write_text("parameters:\n" + body)
    return p


def test_shipped_space_loads_and_covers_the_weights() -> None:
    space = load_space()
    assert space.source == str(DEFAULT_SPACE_PATH) and DEFAULT_SPACE_PATH.is_file()
    keys = set(space.keys)
    assert {f"cost.weights.{w}" for w in ("progress", "ttc", "comfort", "consistency")} <= keys
    assert {"selector.hysteresis", "gates.collision_margin_m", "speed_qp.w_v", "tail.station_weight"} <= keys


def test_space_kinds(tmp_path: Path) -> None:
    body = (
        "  speed_qp.w_v: {low: 2.0, high: 30.0, log: true}\n"
        "  selector.rollout_steps: {type: int, low: 20, high: 60, step: 10}\n"
        "  cost.progress_reference: {choices: [best, predictor]}\n"
    )
    space = load_space(_space(tmp_path, body))
    kinds = {p.key: p.kind for p in space.parameters}
    assert kinds == {"speed_qp.w_v": "float", "selector.rollout_steps": "int", "cost.progress_reference": "categorical"}
    assert space.parameters[0].log and space.parameters[2].choices == ("best", "predictor")


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("  cost.weights.bogus: {low: 1.0, high: 2.0}\n", r"cost\.weights\.bogus.*unknown key"),
        ("  nosuchsection.x: {low: 1.0, high: 2.0}\n", "unknown key"),
        ("  cost.weights.ttc: {low: 3.0, high: 2.0}\n", r"low \(3\.0\) must be below high"),
        ("  cost.weights.ttc: {low: 0.0, high: 2.0, log: true}\n", "log range needs low > 0"),
        ("  cost.weights.ttc: {low: -1.0, high: 2.0}\n", r"cost\.weights\.ttc = -1\.0"),
        ("  cost.weights.ttc: {low: 1.0, hi: 2.0}\n", "unknown field"),
        ("  selector.rollout_steps: {low: 20.0, high: 60.0}\n", "expected an integer"),
        ("  cost.progress_reference: {choices: [best, nope]}\n", "'nope'"),
        ("  cost.weights.ttc: [1, 2]\n", "expected a mapping"),
    ],
)
def test_bad_space_is_one_line(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(SpaceError, match=match) as exc:
        load_space(_space(tmp_path, body))
    assert "\n" not in str(exc.value)


def test_space_file_shape(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("cost.weights.ttc: {low: 1, high: 2}\n")
    with pytest.raises(SpaceError, match="top-level mapping 'parameters"):
        load_space(p)
    with pytest.raises(SpaceError, match="not found"):
        load_space(tmp_path / "missing.yaml")


def test_cli_refuses_eval_split_and_bad_space_before_any_trial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["tune", "--out", str(out), "--scenario-dir", str(tmp_path), "--split", "eval"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--split eval" in err and "never eval" in err
    bad = _space(tmp_path, "  cost.weights.bogus: {low: 1.0, high: 2.0}\n")
    assert main(["tune", "--out", str(out), "--space", str(bad)]) == 2
    assert "bogus" in capsys.readouterr().err and not out.exists()


def test_measurement_seed_and_foreign_out_refused(tmp_path: Path) -> None:
    with pytest.raises(TuneError, match="measurement seed"):
        TuneConfig(out=tmp_path / "o", synthetic_seed=0)
    with pytest.raises(TuneError, match="objectives"):
        TuneConfig(out=tmp_path / "o", objectives=("cls_nr", "speed"))
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "notes.txt").write_text("x")
    with pytest.raises(TuneError, match="not empty"):
        prepare_out(tmp_path / "o", {"study_name": "s"})
    assert prepare_out(tmp_path / "n", {"study_name": "s"}) is False
    assert prepare_out(tmp_path / "n", {"study_name": "s"}) is True  # this study: resumes
    with pytest.raises(TuneError, match="another study_name"):
        prepare_out(tmp_path / "n", {"study_name": "t"})
