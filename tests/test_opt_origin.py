"""gcpgp-opt plan origins (``origin.*``: learned / rule-based / emergency, a kept plan counts as its first
candidate) and the ablation planners ``gcpgp-opt-rules-only`` / ``gcpgp-opt-learned-only``."""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from handbuilt import toy_scenario
from test_opt_planner import _input, _planner, _Predictor

import gcpgp_opt.opt.stages as stages
from gcpgp_opt.benchmark.report import ORIGIN_NAMES, format_table, origin_shares, write_outputs
from gcpgp_opt.benchmark.results import BenchmarkConfig, BenchmarkRun, ScenarioResult
from gcpgp_opt.opt.candidates import CandidateKind
from gcpgp_opt.opt.config import GCPGPOptConfig, load_opt_config
from gcpgp_opt.opt.planner import GCPGPOptPlanner
from gcpgp_opt.opt.report import ORIGINS, StepReport
from gcpgp_opt.planners.registry import available_planners, build_planner, takes_config_file
from gcpgp_opt.sim.history import SimulationMode
from gcpgp_opt.sim.simulator import simulate

_KIND_ORIGIN = {
    int(CandidateKind.PREDICTOR): "learned",
    int(CandidateKind.RULE_BASED): "rule_based",
    int(CandidateKind.EMERGENCY): "emergency",
}


def _origin_of(rep: dict[str, float]) -> str:
    ones = [o for o in ORIGINS if rep[f"origin.{o}"] == 1.0]
    assert len(ones) == 1 and sum(rep[f"origin.{o}"] for o in ORIGINS) == 1.0, rep
    return ones[0]


def _force(monkeypatch: pytest.MonkeyPatch, want: list[CandidateKind]) -> None:
    """The selector picks the first candidate of ``want[step]`` (kept_previous for the previous plan)."""
    real: Callable[..., Any] = stages.select_candidate
    calls: list[int] = []

    def pick(scores: Any, kinds: np.ndarray, speed: float, cfg: Any) -> Any:
        sel = real(scores, kinds, speed, cfg)
        step = len(calls)
        calls.append(step)
        i = int(np.flatnonzero(kinds == int(want[min(step, len(want) - 1)]))[0])
        kept = int(kinds[i]) == int(CandidateKind.PREVIOUS)
        return dataclasses.replace(sel, index=i, score=float(scores.score[i]), kept_previous=kept, emergency=False)

    monkeypatch.setattr(stages, "select_candidate", pick)


def test_a_kept_previous_plan_counts_as_the_candidate_it_started_as(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = toy_scenario(lead_gap_m=None)
    p = _planner(sc, predictor=_Predictor(), **{"tail.enabled": False, "selector.final_check": False})
    assert p.last_report.origin is None and not any(k.startswith("origin.") for k in p.step_report())
    P, R, K = CandidateKind.PREDICTOR, CandidateKind.RULE_BASED, CandidateKind.PREVIOUS
    plan = [P, K, K, R, K]
    expected = ["learned", "learned", "learned", "rule_based", "rule_based"]
    for i, (kind, origin) in enumerate(zip(plan, expected, strict=True)):
        _force(monkeypatch, [kind])
        p.compute_planner_trajectory(_input(sc, i))
        rep = p.step_report()
        assert rep["selected.kind"] == float(kind) and rep["fallback.emergency_stop"] == 0.0
        assert _origin_of(rep) == origin == p.last_report.origin, i

    # an exception brakes (emergency); the next step keeping that braking plan is an emergency plan as well
    def boom(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("injected")

    with monkeypatch.context() as m:
        m.setattr(p, "_features", boom)
        p.compute_planner_trajectory(_input(sc, 5))
    assert _origin_of(p.step_report()) == "emergency" and p.step_report()["fallback.exception"] == 1.0
    _force(monkeypatch, [K])
    p.compute_planner_trajectory(_input(sc, 6))
    assert p.step_report()["selected.kind"] == float(K) and _origin_of(p.step_report()) == "emergency"


def test_every_closed_loop_step_has_exactly_one_origin_that_follows_the_kept_plans() -> None:
    sc = toy_scenario(num_iterations=30)
    planner = build_planner("gcpgp-opt", predictor=_Predictor())
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None and len(hist.step_reports) == 30
    prev: str | None = None
    kinds = set()
    for rep in hist.step_reports:
        origin = _origin_of(rep)
        kind = int(rep["selected.kind"])
        kinds.add(kind)
        if rep["fallback.emergency_stop"]:
            assert origin == "emergency"
        elif kind == int(CandidateKind.PREVIOUS):
            assert origin == prev
        else:
            assert origin == _KIND_ORIGIN[kind]
        prev = origin
    assert int(CandidateKind.PREVIOUS) in kinds  # the run keeps its plan at times: the chain is exercised


def test_step_report_origin_is_validated_and_flat() -> None:
    fb = StepReport.exception().fallbacks
    with pytest.raises(ValueError, match="origin"):
        StepReport(fb, origin="previous")
    flat = StepReport(fb, origin="rule_based").as_flat_dict()
    assert {k: v for k, v in flat.items() if k.startswith("origin.")} == {
        "origin.learned": 0.0,
        "origin.rule_based": 1.0,
        "origin.emergency": 0.0,
    }
    assert ORIGIN_NAMES == ORIGINS  # the benchmark's names are the planner's


def test_ablations_are_registered_configs_over_the_shipped_pipeline() -> None:
    assert {"gcpgp-opt-rules-only", "gcpgp-opt-learned-only"} <= set(available_planners())
    assert takes_config_file("gcpgp-opt-rules-only") and takes_config_file("gcpgp-opt-learned-only")
    shipped = GCPGPOptConfig()
    assert shipped.predictor.enabled and shipped.candidates.rule_based  # the shipped planner has both sources
    rules = build_planner("gcpgp-opt-rules-only")
    learned = build_planner("gcpgp-opt-learned-only", **{"cost.weights.progress": 2.0})
    assert isinstance(rules, GCPGPOptPlanner) and isinstance(learned, GCPGPOptPlanner)
    assert rules.config == dataclasses.replace(shipped, predictor=dataclasses.replace(shipped.predictor, enabled=False))
    assert not learned.config.candidates.rule_based and learned.config.cost.weights.progress == 2.0
    obj = build_planner("gcpgp-opt-learned-only", config=load_opt_config())
    assert isinstance(obj, GCPGPOptPlanner) and not obj.config.candidates.rule_based
    with pytest.raises(ValueError, match="sets predictor.enabled itself"):
        build_planner("gcpgp-opt-rules-only", **{"predictor.enabled": True})


@pytest.mark.parametrize(
    ("name", "options", "absent", "origin"),
    [
        ("gcpgp-opt-rules-only", {}, CandidateKind.PREDICTOR, "learned"),
        ("gcpgp-opt-learned-only", {"predictor": _Predictor()}, CandidateKind.RULE_BASED, "rule_based"),
    ],
)
def test_ablation_planners_run_a_tiny_scenario(
    name: str, options: dict[str, Any], absent: CandidateKind, origin: str
) -> None:
    sc = toy_scenario(num_iterations=15)
    planner = build_planner(name, **options)
    assert isinstance(planner, GCPGPOptPlanner)
    hist = simulate(sc, planner, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    assert hist.error is None and hist.failures == [] and len(hist.step_reports) == 15
    assert planner.last_candidates is not None and int(absent) not in set(planner.last_candidates.kind.tolist())
    assert all(_origin_of(r) != origin for r in hist.step_reports)
    assert all(r["fallback.exception"] == 0.0 for r in hist.step_reports)
    if name == "gcpgp-opt-rules-only":
        # without modes: no learned tail (the progress term is normalised by the best gated progress)
        assert all(r["tail.used"] == 0.0 and r["tail.kind"] == -1.0 for r in hist.step_reports)


def _result(planner: str, index: int, origins: dict[str, float]) -> ScenarioResult:
    return ScenarioResult(
        planner=planner,
        index=index,
        scenario_id=f"s{index}",
        scenario_type="toy",
        score=0.5,
        metrics={},
        failed=False,
        failure=None,
        error=None,
        num_iterations=10,
        runtimes_ms=(1.0,) * 10,
        fallbacks={},
        stage_ms={},
        metrics_ms=1.0,
        simulate_s=0.1,
        origins=origins,
    )


def test_origin_shares_in_scenarios_csv_summary_and_table(tmp_path: Path) -> None:
    cfg = BenchmarkConfig(planners=("gcpgp-opt", "idm"), num_scenarios=2)
    a = {"origin.learned": 2.0, "origin.rule_based": 6.0, "origin.emergency": 2.0}
    b = {"origin.learned": 0.0, "origin.rule_based": 10.0, "origin.emergency": 0.0}
    results = [_result("gcpgp-opt", 0, a), _result("idm", 0, {}), _result("gcpgp-opt", 1, b), _result("idm", 1, {})]
    assert ScenarioResult.from_dict(json.loads(json.dumps(results[0].to_dict()))) == results[0]
    run = BenchmarkRun(config=cfg, results=results, notes=[], wall_time_s=1.0, load_time_s=0.1)
    summary, _ = write_outputs(run, tmp_path)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["planners"]["gcpgp-opt"]["origins"] == pytest.approx(
        {"steps": 20.0, "learned": 0.1, "rule_based": 0.8, "emergency": 0.1}
    )
    assert doc["planners"]["idm"]["origins"] is None
    rows = list(csv.DictReader((tmp_path / "scenarios.csv").open()))
    shares = {(r["planner"], r["scenario_id"], r["metric"]): float(r["value"]) for r in rows if "origin" in r["metric"]}
    assert shares == {
        ("gcpgp-opt", "s0", "origin_share.learned"): 0.2,
        ("gcpgp-opt", "s0", "origin_share.rule_based"): 0.6,
        ("gcpgp-opt", "s0", "origin_share.emergency"): 0.2,
        ("gcpgp-opt", "s1", "origin_share.learned"): 0.0,
        ("gcpgp-opt", "s1", "origin_share.rule_based"): 1.0,
        ("gcpgp-opt", "s1", "origin_share.emergency"): 0.0,
    }
    table = format_table(summary)
    assert "gcpgp-opt: 10.0 / 80.0 / 10.0 (20 steps)" in table and "idm: n/a" in table
    assert origin_shares({}) is None
    assert "plan origin" not in format_table({**summary, "planners": {"idm": summary["planners"]["idm"]}})
