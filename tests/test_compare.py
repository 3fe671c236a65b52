"""Paired bootstrap, the summary's comparisons / by-type blocks, compare_runs and ``gcpgp-opt compare``."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcpgp_opt.benchmark.compare import (
    CompareError,
    PairedDifference,
    _open_loop_score,
    compare_runs,
    comparisons_block,
    environment_notes,
    paired_bootstrap,
)
from gcpgp_opt.benchmark.report import deterministic_view, format_table, summarize, write_outputs
from gcpgp_opt.benchmark.runner import BenchmarkConfig, BenchmarkRun, run_benchmark
from gcpgp_opt.cli import main
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.aggregate import CLOSED_LOOP_KEYS
from gcpgp_opt.scenarios.scenario import Scenario, ScenarioType
from tests.conftest import build_small_scenario

ITER = 25  # iterations per scenario (2.5 s), as in test_benchmark.py


# ------------------------------------------------------------------------------------------ bootstrap
def test_identical_arrays_give_zero_and_a_tie() -> None:
    a = np.linspace(0.0, 1.0, 50)
    d = paired_bootstrap(a, a.copy())
    assert (d.mean, d.ci_low, d.ci_high) == (0.0, 0.0, 0.0)
    assert not d.excludes_zero
    assert (d.wins, d.losses, d.ties, d.num_scenarios) == (0, 0, 50, 50)


def test_constant_shift_excludes_zero() -> None:
    b = np.linspace(0.0, 0.8, 40)
    d = paired_bootstrap(b + 0.1, b)
    assert d.mean == pytest.approx(0.1) and d.ci_low == pytest.approx(0.1) and d.ci_high == pytest.approx(0.1)
    assert d.excludes_zero and (d.wins, d.losses, d.ties) == (40, 0, 0)
    down = paired_bootstrap(b, b + 0.1)
    assert down.mean == pytest.approx(-0.1) and down.excludes_zero and down.losses == 40


def test_noisy_symmetric_includes_zero() -> None:
    noise = np.random.default_rng(3).normal(0.0, 0.1, 100)
    a = np.r_[0.5 + noise, 0.5 - noise]  # differences are exactly symmetric around 0
    d = paired_bootstrap(a, np.full(200, 0.5))
    assert abs(d.mean) < 1e-12
    assert d.ci_low < 0.0 < d.ci_high and not d.excludes_zero
    assert d.wins == d.losses == 100 and d.ties == 0


def test_interval_matches_the_normal_approximation() -> None:
    """A real but small effect: the 95 % CI is about mean +- 1.96 sd / sqrt(n) and excludes 0."""
    rng = np.random.default_rng(11)
    diff = rng.normal(0.03, 0.1, 400)
    d = paired_bootstrap(0.5 + diff, np.full(400, 0.5))
    half = 1.96 * diff.std() / np.sqrt(diff.size)
    assert d.mean == pytest.approx(diff.mean())
    assert d.ci_low == pytest.approx(diff.mean() - half, abs=0.15 * half)
    assert d.ci_high == pytest.approx(diff.mean() + half, abs=0.15 * half)
    assert d.excludes_zero
    wide = paired_bootstrap(0.5 + diff, np.full(400, 0.5), confidence=0.999)
    assert wide.ci_low < d.ci_low and wide.ci_high > d.ci_high


def test_every_scenario_is_resampled() -> None:
    """Two scenarios: a quarter of the resamples draw only the first, a quarter only the second."""
    d = paired_bootstrap([0.0, 1.0], [0.0, 0.0])
    assert (d.mean, d.ci_low, d.ci_high) == (0.5, 0.0, 1.0) and not d.excludes_zero
    d = paired_bootstrap([1.0, 0.0], [0.0, 0.0])
    assert (d.mean, d.ci_low, d.ci_high) == (0.5, 0.0, 1.0)
    one = paired_bootstrap([0.7], [0.2])
    assert one.num_scenarios == 1 and one.ci_low == one.ci_high == pytest.approx(0.5) and one.excludes_zero


def test_bootstrap_is_deterministic_for_a_seed() -> None:
    rng = np.random.default_rng(5)
    a, b = rng.random(30), rng.random(30)
    assert paired_bootstrap(a, b) == paired_bootstrap(list(a), list(b))
    assert paired_bootstrap(a, b, seed=4) == paired_bootstrap(a, b, seed=4)
    assert paired_bootstrap(a, b, seed=4).ci_low != paired_bootstrap(a, b, seed=5).ci_low
    assert paired_bootstrap(a, b, num_resamples=7).num_scenarios == 30


@pytest.mark.parametrize(
    ("a", "b", "kw", "match"),
    [
        ([0.1, 0.2], [0.1], {}, "paired"),
        ([], [], {}, "at least 1"),
        ([0.1, float("nan")], [0.1, 0.2], {}, "non-finite"),
        ([0.1, 0.2], [0.1, float("inf")], {}, "non-finite"),
        ([[0.1, 0.2]], [[0.1, 0.2]], {}, "1-D"),
        ([0.1], [0.2], {"num_resamples": 0}, "num_resamples"),
        ([0.1], [0.2], {"confidence": 1.0}, "confidence"),
    ],
)
def test_bad_inputs_raise_one_line_value_errors(
    a: list[float], b: list[float], kw: dict[str, float], match: str
) -> None:
    with pytest.raises(ValueError, match=match) as info:
        paired_bootstrap(a, b, **kw)  # type: ignore[arg-type]
    assert isinstance(info.value, CompareError) and "\n" not in str(info.value)


def test_paired_difference_validates_counts() -> None:
    with pytest.raises(ValueError, match="num_scenarios"):
        PairedDifference(0.0, 0.0, 0.0, 3, False, 1, 1, 0)


def test_comparisons_block_pairs_in_planner_order() -> None:
    block = comparisons_block({"c": [0.9, 0.8, 0.7], "a": [0.5, 0.5, 0.5], "b": [0.9, 0.8, 0.7]})
    assert list(block["pairs"]) == ["c vs a", "c vs b", "a vs b"]
    assert block["method"]["num_resamples"] == 10_000 and block["method"]["seed"] == 0
    assert block["method"]["confidence"] == 0.95
    ca = block["pairs"]["c vs a"]
    assert ca["mean"] == pytest.approx(0.3) and ca["excludes_zero"] and ca["wins"] == 3
    assert block["pairs"]["c vs b"]["ties"] == 3 and not block["pairs"]["c vs b"]["excludes_zero"]
    assert block["pairs"]["a vs b"]["mean"] == pytest.approx(-0.3) and block["pairs"]["a vs b"]["losses"] == 3
    assert json.loads(json.dumps(block)) == block
    assert comparisons_block({"only": [0.1]})["pairs"] == {}


# ------------------------------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def scenarios(small_lane_graph: LaneGraph) -> list[Scenario]:
    base = build_small_scenario(small_lane_graph, num_iterations=ITER, num_future=80)
    types = (ScenarioType.TRAVERSING_INTERSECTION, ScenarioType.FOLLOWING_LANE, ScenarioType.TRAVERSING_INTERSECTION)
    return [replace(base, scenario_id=f"small_{i}", scenario_type=t) for i, t in enumerate(types)]


@pytest.fixture(scope="module")
def run_two(scenarios: list[Scenario]) -> BenchmarkRun:
    cfg = BenchmarkConfig(planners=("idm", "log-replay"), num_scenarios=3, seed=0, progress=False)
    return run_benchmark(cfg, scenarios=scenarios)


@pytest.fixture(scope="module")
def run_dir(run_two: BenchmarkRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run_a")
    write_outputs(run_two, out)
    return out


def _edit_run(src: Path, dst: Path, edits: dict[tuple[str, str, str], float], drop: str | None = None) -> Path:
    """Copy of run ``src`` with some (planner, scenario_id, metric) values replaced and one scenario dropped."""
    shutil.copytree(src, dst)
    rows = list(csv.reader((src / "scenarios.csv").open()))
    out = [rows[0]]
    for r in rows[1:]:
        if r[1] == drop:
            continue
        key = (r[0], r[1], r[3])
        out.append([*r[:4], repr(edits[key])] if key in edits else r)
    with (dst / "scenarios.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(out)
    return dst


def test_summary_has_comparisons_and_by_type(run_two: BenchmarkRun, tmp_path: Path) -> None:
    summary, timings = write_outputs(run_two, tmp_path)
    scores = {p: [r.score for r in run_two.results if r.planner == p] for p in ("idm", "log-replay")}
    assert scores["idm"] != scores["log-replay"]  # the pair below has something to compare
    comp = summary["comparisons"]
    assert list(comp["pairs"]) == ["idm vs log-replay"]
    pair = comp["pairs"]["idm vs log-replay"]
    assert pair == paired_bootstrap(scores["idm"], scores["log-replay"]).to_dict()
    assert pair["num_scenarios"] == 3 and pair["mean"] == pytest.approx(
        np.mean(scores["idm"]) - np.mean(scores["log-replay"])
    )
    assert pair["excludes_zero"] and pair["losses"] == 3  # log-replay (the expert) beats idm on every scenario
    assert comp["method"]["seed"] == 0 and comp["method"]["num_resamples"] == 10_000
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["comparisons"] == json.loads(json.dumps(comp))
    for name, block in summary["planners"].items():
        by_type = block["by_type"]
        assert list(by_type) == ["following_lane", "traversing_intersection"]
        assert (
            by_type["following_lane"]["num_scenarios"] == 1 and by_type["traversing_intersection"]["num_scenarios"] == 2
        )
        assert set(by_type["following_lane"]["metrics"]) == set(CLOSED_LOOP_KEYS)
        rows = [r for r in run_two.results if r.planner == name]
        assert by_type["traversing_intersection"]["score"] == pytest.approx(np.mean([rows[0].score, rows[2].score]))
        assert by_type["following_lane"]["score"] == pytest.approx(rows[1].score)
    table = format_table(summary, timings)
    main_table = table.split("\n\n")[0]
    assert "by type" not in main_table and "idm - log-replay" not in main_table
    assert "CLS-NR by type" in table and "following_lane" in table and "traversing_intersection" in table
    d = 100 * pair["mean"]
    assert f"idm - log-replay: {d:+.2f} [{100 * pair['ci_low']:+.2f}, {100 * pair['ci_high']:+.2f}]" in table
    assert "log-replay better (W 0 / L 3 / T 0)" in table
    assert deterministic_view(summary) == deterministic_view(summarize(run_two)[0])


def test_one_planner_or_one_type_adds_no_extra_tables(scenarios: list[Scenario]) -> None:
    one_type = [replace(s, scenario_type=ScenarioType.TRAVERSING_INTERSECTION) for s in scenarios[:2]]
    cfg = BenchmarkConfig(planners=("log-replay",), num_scenarios=2, seed=0, max_iterations=10, progress=False)
    summary, _ = summarize(run_benchmark(cfg, scenarios=one_type))
    assert "comparisons" not in summary
    assert list(summary["planners"]["log-replay"]["by_type"]) == ["traversing_intersection"]
    table = format_table(summary)
    assert "by type" not in table and "paired" not in table and "\n\n" not in table


def test_tie_is_marked_when_the_interval_includes_zero(run_two: BenchmarkRun) -> None:
    summary, _ = summarize(run_two)
    summary["comparisons"] = comparisons_block({"idm": [0.5, 0.75, 0.625], "log-replay": [0.75, 0.5, 0.625]})
    assert "idm - log-replay: +0.00 [-25.00, +25.00] tie (W 1 / L 1 / T 1)" in format_table(summary)


def test_open_loop_score_formula_matches_the_metric(scenarios: list[Scenario]) -> None:
    cfg = BenchmarkConfig(planners=("idm", "log-replay"), mode="open-loop", num_scenarios=1, max_iterations=12)
    for r in run_benchmark(cfg, scenarios=scenarios[:1]).results:
        assert _open_loop_score(r.metrics) == pytest.approx(r.metrics["ols"]) and r.metrics["ols"] == r.score


def test_compare_same_run_is_a_tie_without_flips(run_dir: Path) -> None:
    res = compare_runs(run_dir, run_dir)
    assert [(p.planner_a, p.planner_b) for p in res.planners] == [("idm", "idm"), ("log-replay", "log-replay")]
    assert res.num_common == 3 and res.dropped_a == res.dropped_b == ()
    for p in res.planners:
        assert p.difference.mean == 0.0 and not p.difference.excludes_zero and p.difference.ties == 3
        assert p.flips == ()


def test_compare_runs_finds_the_flipped_scenario(run_dir: Path, tmp_path: Path) -> None:
    idm = {
        r["scenario_id"]: float(r["value"])
        for r in csv.DictReader((run_dir / "scenarios.csv").open())
        if r["planner"] == "idm" and r["metric"] == "score"
    }
    # run B: idm collides on small_1 (multiplier -> 0, score -> 0) and is also uncomfortable there; small_2 dropped
    edits = {
        ("idm", "small_1", "score"): 0.0,
        ("idm", "small_1", "no_at_fault_collisions"): 0.0,
        ("idm", "small_1", "ego_is_comfortable"): 1.0,
        ("idm", "small_1", "speed_limit_compliance"): 0.9999999,  # below METRIC_TOLERANCE: not a change
    }
    run_b = _edit_run(run_dir, tmp_path / "b", edits, drop="small_2")
    res = compare_runs(run_dir, run_b, "idm")
    assert (res.num_scenarios_a, res.num_scenarios_b, res.num_common) == (3, 2, 2)
    assert res.dropped_a == ("small_2",) and res.dropped_b == ()
    (p,) = res.planners
    assert p.planner_a == p.planner_b == "idm"
    d = p.difference
    assert d.num_scenarios == 2 and d.mean == pytest.approx(-idm["small_1"] / 2)
    assert (d.wins, d.losses, d.ties) == (0, 1, 1) and not d.excludes_zero  # one loss out of two: not decisive
    (flip,) = p.flips
    assert flip.scenario_id == "small_1" and flip.scenario_type == "following_lane"
    assert flip.score_a == idm["small_1"] and flip.score_b == 0.0
    # the collision multiplier zeroes the score: it comes before comfort (weight 2) despite the name order
    assert [m.metric for m in flip.changed_metrics] == ["no_at_fault_collisions", "ego_is_comfortable"]
    coll, comf = flip.changed_metrics
    assert (coll.value_a, coll.value_b) == (1.0, 0.0) and coll.impact == pytest.approx(idm["small_1"] + 2.0 / 16.0)
    assert comf.impact == pytest.approx(2.0 / 16.0)
    doc = res.to_dict()
    assert doc["planners"][0]["flips"][0]["changed_metrics"][0]["metric"] == "no_at_fault_collisions"
    assert doc["planners"][0]["verdict"] == "tie" and json.loads(json.dumps(doc, allow_nan=False)) == doc


def test_compare_planner_x_of_run_a_against_planner_y_of_run_b(run_dir: Path) -> None:
    res = compare_runs(run_dir, run_dir, planner_a="idm", planner_b="log-replay")
    (p,) = res.planners
    assert (p.planner_a, p.planner_b) == ("idm", "log-replay") and p.label == "idm (A) vs log-replay (B)"
    assert p.difference.excludes_zero and p.difference.mean > 0 and p.difference.wins == 3
    assert [f.scenario_id for f in p.flips] and all(f.score_b > f.score_a for f in p.flips)
    assert all(abs(a.delta) >= abs(b.delta) for a, b in zip(p.flips, p.flips[1:], strict=False))
    assert "ego_is_comfortable" in [m.metric for m in p.flips[0].changed_metrics]


def test_compare_runs_bad_requests(run_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(CompareError, match="planner 'pdm-closed' is not in run A"):
        compare_runs(run_dir, run_dir, "pdm-closed")
    with pytest.raises(CompareError, match="not in run B"):
        compare_runs(run_dir, run_dir, planner_a="idm", planner_b="nope")
    with pytest.raises(CompareError, match="go together"):
        compare_runs(run_dir, run_dir, planner_a="idm")
    with pytest.raises(CompareError, match="no scenarios.csv"):
        compare_runs(run_dir, tmp_path)
    only_idm = _edit_run(run_dir, tmp_path / "x", {})
    rows = [r for r in csv.reader((run_dir / "scenarios.csv").open()) if r[0] != "idm"]
    with (only_idm / "scenarios.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    with pytest.raises(CompareError, match="planner 'idm' is not in run B"):
        compare_runs(run_dir, only_idm, "idm")


def test_cli_compare_end_to_end(run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run_b = _edit_run(
        run_dir, tmp_path / "b", {("idm", "small_0", "score"): 0.25, ("idm", "small_0", "ego_is_comfortable"): 1.0}
    )
    out = tmp_path / "cmp.json"
    assert main(["compare", str(run_dir), str(run_b), "--planner", "idm", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "idm: 3 paired scenarios, B - A = " in text and "W 0 / L 0 / T 2" not in text
    assert "1 flipped scenario(s)" in text and "small_0 (traversing_intersection)" in text
    assert "ego_is_comfortable 0 -> 1" in text
    doc = json.loads(out.read_text())
    assert doc["num_common"] == 3 and doc["planners"][0]["num_flips"] == 1
    assert doc["planners"][0]["flips"][0]["score_b"] == 0.25 and doc["method"]["num_resamples"] == 10_000
    before = out.read_text()
    assert main(["compare", str(run_dir), str(run_b), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and err.count("\n") == 1
    assert out.read_text() == before
    assert main(["compare", str(run_dir), str(run_b), "--planner", "nope"]) == 2
    assert "planner 'nope' is not in run A" in capsys.readouterr().err
    assert (
        main(
            [
                "compare",
                str(run_dir),
                str(run_dir),
                "--planner-a",
                "idm",
                "--planner-b",
                "log-replay",
                "--max-flips",
                "1",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "idm (A) vs log-replay (B): 3 paired scenarios" in text and "B better" in text
    assert "3 flipped scenario(s), largest |delta| first (showing 1)" in text


def test_environment_notes() -> None:
    env = {"python": "3.11.9", "numpy": "2.4.6", "osqp": "1.1.3"}
    assert environment_notes([env], [dict(env)]) == ()
    assert environment_notes([env], [{**env, "numpy": "2.3.5"}]) == ("environments differ: numpy 2.4.6 -> 2.3.5",)
    other = {"python": "3.11.9", "numpy": "2.4.6"}
    assert environment_notes([env], [other]) == ("environments differ: osqp 1.1.3 -> missing",)
    assert environment_notes(None, [env]) == ("run A does not record its environment",)
    # a resumed run that changed environment: only its last part is compared
    assert environment_notes([{**env, "numpy": "2.3.5"}, env], [env]) == ("run A ran in 2 environments",)


def test_compare_says_when_the_environments_differ(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcpgp_opt.provenance import environment

    a, b = _edit_run(run_dir, tmp_path / "a", {}), _edit_run(run_dir, tmp_path / "b", {})
    for d, env in ((a, environment()), (b, {**environment(), "numpy": "0.0-other"})):
        (d / "run.json").write_text(json.dumps({"environments": [env]}))
    assert compare_runs(a, a).environment_notes == ()
    res = compare_runs(a, b, "idm")
    assert res.environment_notes == (f"environments differ: numpy {environment()['numpy']} -> 0.0-other",)
    assert res.to_dict()["environment_notes"] == list(res.environment_notes)
    assert main(["compare", str(a), str(b), "--planner", "idm"]) == 0
    assert "note: environments differ: numpy" in capsys.readouterr().out
    assert compare_runs(run_dir, a).environment_notes == ("run A does not record its environment",)
