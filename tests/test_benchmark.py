"""Benchmark runner + report + CLI end to end on tiny hand-built scenarios (conftest's small scenario)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcpgp_opt.benchmark.report import deterministic_view, format_table, format_timings, write_outputs
from gcpgp_opt.benchmark.runner import BenchmarkConfig, BenchmarkError, run_benchmark
from gcpgp_opt.cli import main
from gcpgp_opt.maps.lane_graph import LaneGraph
from gcpgp_opt.metrics.aggregate import CLOSED_LOOP_KEYS, OPEN_LOOP_KEYS
from gcpgp_opt.planners.base import AbstractPlanner, PlannerInitialization, PlannerInput
from gcpgp_opt.planners.registry import available_planners, register_planner
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.types import Trajectory
from tests.conftest import build_small_scenario, spawned_children

ITER = 25  # iterations per scenario (2.5 s) to keep the suite fast


class _Raises(AbstractPlanner):
    name = "test-raises"

    def initialize(self, initialization: PlannerInitialization) -> None:
        pass

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        raise RuntimeError("boom")


class _NaN(AbstractPlanner):
    name = "test-nan"

    def initialize(self, initialization: PlannerInitialization) -> None:
        pass

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        t = np.arange(81) * 0.1
        nan = np.full(81, np.nan)
        return Trajectory(time_s=t, x=nan, y=nan, heading=nan, velocity=nan, acceleration=nan)


class _Counting(AbstractPlanner):
    """Keeps its lane at 0 m/s and reports one jerk violation every second step and a fallback every step."""

    name = "test-counting"

    def initialize(self, initialization: PlannerInitialization) -> None:
        self._n = 0

    def compute_planner_trajectory(self, current_input: PlannerInput) -> Trajectory:
        self._n += 1
        ego = current_input.ego_state
        t = np.arange(81) * 0.1
        one = np.ones(81)
        zero = np.zeros(81)
        return Trajectory(
            time_s=t,
            x=float(ego.x[0]) * one,
            y=float(ego.y[0]) * one,
            heading=float(ego.heading[0]) * one,
            velocity=zero,
            acceleration=zero,
        )

    def step_report(self) -> dict[str, float]:
        return {"violations.jerk": float(self._n % 2 == 0), "violations.lat_accel": 0.0, "fallback.x": 1.0}


def _unbuildable() -> AbstractPlanner:
    raise FileNotFoundError("checkpoint missing")


@pytest.fixture(scope="module")
def test_planners() -> None:
    known = set(available_planners())
    for name, factory in (
        ("test-raises", _Raises),
        ("test-nan", _NaN),
        ("test-unbuildable", _unbuildable),
        ("test-counting", _Counting),
    ):
        if name not in known:
            register_planner(name, factory)


@pytest.fixture(scope="module")
def scenarios(small_lane_graph: LaneGraph) -> list[Scenario]:
    base = build_small_scenario(small_lane_graph, num_iterations=ITER, num_future=80)
    return [replace(base, scenario_id=f"small_{i}") for i in range(3)]


def _config(planners: tuple[str, ...], **kw: object) -> BenchmarkConfig:
    return BenchmarkConfig(planners=planners, num_scenarios=3, seed=0, **kw)  # type: ignore[arg-type]


def test_end_to_end_writes_exact_schema(tmp_path: Path, scenarios: list[Scenario]) -> None:
    cfg = _config(("idm", "pdm-closed", "log-replay"))
    run = run_benchmark(cfg, out_dir=tmp_path, scenarios=scenarios)
    summary, timings = write_outputs(run, tmp_path)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc == json.loads(json.dumps(summary, allow_nan=True).replace("NaN", "null"))
    assert {"suite", "mode", "num_scenarios", "seed", "planners"} <= set(doc)
    assert doc["suite"] == "synthetic-intersections" and doc["mode"] == "closed-loop-nonreactive"
    assert doc["num_scenarios"] == 3 and doc["seed"] == 0
    assert list(doc["planners"]) == ["idm", "pdm-closed", "log-replay"]
    for block in doc["planners"].values():
        assert set(block["metrics"]) == set(CLOSED_LOOP_KEYS)
        assert set(block["runtime_ms"]) == {"median", "p95"}
        assert isinstance(block["failures"], int) and block["failures"] == 0
        assert 0.0 <= block["score"] <= 1.0
        assert all(0.0 <= v <= 1.0 for v in block["metrics"].values())
    # the devkit's expert holds one state more than the simulated history: an exact replay of I iterations
    # makes (I - 1) / I of the expert's progress (metrics/progress.py)
    assert doc["planners"]["log-replay"]["metrics"]["ego_progress_along_expert_route"] == pytest.approx(
        (ITER - 1) / ITER, abs=0.01
    )
    rows = list(csv.DictReader((tmp_path / "scenarios.csv").open()))
    counters = [r for r in rows if r["metric"].startswith(("fallback.", "violations."))]
    assert len(rows) - len(counters) == 3 * 3 * (len(CLOSED_LOOP_KEYS) + 1)
    expected = {
        (r.planner, r.scenario_id, k): v for r in run.results for k, v in {**r.fallbacks, **r.violations}.items()
    }
    assert {(r["planner"], r["scenario_id"], r["metric"]): float(r["value"]) for r in counters} == expected
    assert set(rows[0]) == {"planner", "scenario_id", "scenario_type", "metric", "value"}
    idm_scores = [float(r["value"]) for r in rows if r["planner"] == "idm" and r["metric"] == "score"]
    assert np.mean(idm_scores) == pytest.approx(doc["planners"]["idm"]["score"])
    tm = json.loads((tmp_path / "timings.json").read_text())
    assert tm["wall_time_s"] > 0 and set(tm["planners"]) == set(doc["planners"])
    assert "stage_ms" not in json.dumps(doc)  # stage timings live in timings.json only
    table = format_table(summary, timings)
    assert "CLS-NR" in table and "pdm-closed" in table
    assert "metrics ms per scenario" in format_timings(timings)


def test_failing_planners_score_zero_and_run_goes_on(
    tmp_path: Path, scenarios: list[Scenario], test_planners: None
) -> None:
    cfg = _config(("test-raises", "idm", "test-nan"))
    run = run_benchmark(cfg, scenarios=scenarios)
    summary, _ = write_outputs(run, tmp_path)
    pl = summary["planners"]
    for name in ("test-raises", "test-nan"):
        assert pl[name]["failures"] == 3 and pl[name]["score"] == 0.0
    assert pl["idm"]["failures"] == 0 and pl["idm"]["score"] > 0.5
    reasons = {e["planner"]: e["reason"] for e in summary["errors"]}
    assert "boom" in reasons["test-raises"]
    assert len(summary["errors"]) == 6


def test_unbuildable_planner_is_refused_before_the_first_scenario(
    scenarios: list[Scenario], test_planners: None
) -> None:
    """A planner that cannot be built (e.g. a missing checkpoint) would score 0 on every scenario: refused."""
    with pytest.raises(BenchmarkError, match="test-unbuildable.*checkpoint missing"):
        run_benchmark(_config(("idm", "test-unbuildable")), scenarios=scenarios)


def test_unknown_planner_is_a_clear_error(scenarios: list[Scenario]) -> None:
    with pytest.raises(BenchmarkError, match="unknown planner"):
        run_benchmark(_config(("idm", "no-such-planner")), scenarios=scenarios)
    with pytest.raises(BenchmarkError):
        _config(("idm", "idm"))


def test_determinism_two_runs_identical(scenarios: list[Scenario]) -> None:
    cfg = _config(("idm", "pdm-closed"))
    a, _ = write_outputs(run_benchmark(cfg, scenarios=scenarios), Path("/tmp") / "gcpgp-bench-det-a")
    b, _ = write_outputs(run_benchmark(cfg, scenarios=scenarios), Path("/tmp") / "gcpgp-bench-det-b")
    assert deterministic_view(a) == deterministic_view(b)


def test_two_workers_equal_serial(scenarios: list[Scenario]) -> None:
    serial = run_benchmark(_config(("idm",)), scenarios=scenarios)
    par = run_benchmark(_config(("idm",), workers=2), scenarios=scenarios)
    assert [r.scenario_id for r in par.results] == [r.scenario_id for r in serial.results]
    assert [(r.score, r.metrics) for r in par.results] == [(r.score, r.metrics) for r in serial.results]


def test_dask_local_cluster_equals_serial(scenarios: list[Scenario]) -> None:
    distributed = pytest.importorskip("distributed")
    serial = run_benchmark(_config(("idm",)), scenarios=scenarios[:2])
    with distributed.LocalCluster(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        dask = run_benchmark(_config(("idm",), dask_scheduler=cluster.scheduler_address), scenarios=scenarios[:2])
    assert [(r.scenario_id, r.score, r.metrics) for r in dask.results] == [
        (r.scenario_id, r.score, r.metrics) for r in serial.results
    ]


def _tiny_cli_run(out: Path, *extra: str) -> list[str]:
    return ["benchmark", "--planners", "idm", "--num-scenarios", "2", "--max-iterations", "10", "--no-progress",
            "--out", str(out), *extra]  # fmt: skip


def test_dask_local_n_equals_serial_and_leaves_no_worker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--dask-scheduler local:2`` starts a LocalCluster of 2 worker processes, gives the byte-identical
    ``scenarios.csv`` (and summary without runtimes) of ``--workers 1``, and closes it: no worker is left."""
    pytest.importorskip("distributed")
    before = {p.pid for p in spawned_children()}
    assert main(_tiny_cli_run(tmp_path / "serial", "--workers", "1")) == 0
    assert main(_tiny_cli_run(tmp_path / "dask", "--dask-scheduler", "local:2")) == 0
    assert capsys.readouterr().err == ""
    serial, dask = tmp_path / "serial", tmp_path / "dask"
    assert (dask / "scenarios.csv").read_bytes() == (serial / "scenarios.csv").read_bytes()
    summaries = [json.loads((d / "summary.json").read_text()) for d in (serial, dask)]
    assert deterministic_view(summaries[0]) == deterministic_view(summaries[1])
    assert json.loads((dask / "timings.json").read_text())["dask_scheduler"] == "local:2"
    psutil = pytest.importorskip("psutil")
    left = [p for p in spawned_children() if p.pid not in before]
    _, alive = psutil.wait_procs(left, timeout=5)  # the close joins its workers; a moment's grace on a busy machine
    assert alive == [], f"worker processes left after the run: {[p.pid for p in alive]}"


@pytest.mark.parametrize("spec", ["local:0", "local:x", "local:-1", "local:", "local:1.5"])
def test_dask_local_n_must_be_a_positive_integer(tmp_path: Path, capsys: pytest.CaptureFixture[str], spec: str) -> None:
    """``local:N`` with N not an integer >= 1: one line, exit 2, before any work (no output folder)."""
    assert main(_tiny_cli_run(tmp_path / "out", "--dask-scheduler", spec)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--dask-scheduler {spec}:" in err[0] and "integer >= 1" in err[0], err
    assert not (tmp_path / "out").exists()
    with pytest.raises(BenchmarkError, match="integer >= 1"):
        _config(("idm",), dask_scheduler=spec)


def test_dask_local_cluster_workers_are_pinned_and_closed() -> None:
    """The ``local:N`` cluster of :func:`dask_client`: N worker processes with one torch / BLAS thread each that
    ignore SIGINT (Ctrl-C stops the run through the parent alone); none is left after the block."""
    pytest.importorskip("distributed")
    import os
    import signal

    import torch

    from gcpgp_opt.benchmark.cluster import THREAD_VARS, dask_client, local_workers

    assert local_workers("local:3") == 3 and local_workers("local", workers=4) == 4
    assert local_workers("tcp://127.0.0.1:8786") is None and local_workers("localhost:8786") is None
    psutil = pytest.importorskip("psutil")
    before = {p.pid for p in spawned_children()}
    env = {v: os.environ.get(v) for v in THREAD_VARS}
    with dask_client("local:2") as client:
        assert len(client.nthreads()) == 2 and set(client.nthreads().values()) == {1}
        pids = set(client.run(os.getpid).values())
        assert len(pids) == 2 and os.getpid() not in pids
        assert set(client.run(torch.get_num_threads).values()) == {1}
        for var in THREAD_VARS:
            assert set(client.run(os.environ.get, var).values()) == {"1"}, var
        assert set(client.run(signal.getsignal, signal.SIGINT).values()) == {signal.SIG_IGN}
    assert {v: os.environ.get(v) for v in THREAD_VARS} == env  # this process's own settings are restored
    left = [p for p in spawned_children() if p.pid not in before]
    _, alive = psutil.wait_procs(left, timeout=5)
    assert alive == [] and not any(psutil.pid_exists(pid) for pid in pids)


def _worker_threads(task: object) -> list[tuple[str | None, int]]:
    """Stands in for ``run_task`` inside a pool worker: the worker's OpenMP setting and torch thread count."""
    import os

    import torch

    return [(os.environ.get("OMP_NUM_THREADS"), torch.get_num_threads())]


def test_pool_workers_run_with_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """``--workers`` pool processes start with one-thread BLAS / OpenMP / torch; this process's settings stay."""
    import os

    from gcpgp_opt.benchmark import runner

    before = os.environ.get("OMP_NUM_THREADS")
    monkeypatch.setattr(runner, "run_task", _worker_threads)
    out = list(runner._one_pool(dict.fromkeys((0, 1), None), 2))  # type: ignore[arg-type]
    assert sorted(r for _, rs in out for r in rs) == [("1", 1), ("1", 1)]
    assert os.environ.get("OMP_NUM_THREADS") == before


def test_open_loop_keys_and_render(tmp_path: Path, scenarios: list[Scenario]) -> None:
    cfg = _config(("idm",), mode="open-loop", render=1, max_iterations=12)
    run = run_benchmark(cfg, out_dir=tmp_path, scenarios=scenarios[:2])
    summary, _ = write_outputs(run, tmp_path)
    assert set(summary["planners"]["idm"]["metrics"]) == set(OPEN_LOOP_KEYS)
    gifs = sorted((tmp_path / "renders").glob("*.gif"))
    assert [g.name for g in gifs] == ["small_0__idm.gif"]
    assert "OLS" in format_table(summary)


def test_cli_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["benchmark", "--num-scenarios", "0", "--out", str(tmp_path)]) == 2
    assert "num-scenarios" in capsys.readouterr().err
    assert main(["benchmark", "--planners", "idm,nope", "--out", str(tmp_path)]) == 2
    assert "unknown planner" in capsys.readouterr().err


def test_cli_end_to_end_on_synthetic_suite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("gcpgp_opt.scenarios.suite")
    argv = [
        "benchmark",
        "--suite",
        "synthetic-intersections",
        "--num-scenarios",
        "2",
        "--seed",
        "0",
        "--planners",
        "idm,log-replay",
        "--max-iterations",
        "10",
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "wall time" in out and "idm" in out
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["num_scenarios"] == 2 and set(doc["planners"]) == {"idm", "log-replay"}


@pytest.mark.shared_data
def test_commonroad_scenario_dir(tmp_path: Path, shared_data_dir: Path) -> None:
    files = [shared_data_dir / "NGSIM_Peachtree_2.xml"]
    cfg = BenchmarkConfig(planners=("idm", "log-replay"), scenario_dir=files[0], num_scenarios=2, max_iterations=10)
    run = run_benchmark(cfg, out_dir=tmp_path)
    summary, _ = write_outputs(run, tmp_path)
    assert summary["suite"] == "commonroad" and 1 <= summary["num_scenarios"] <= 2
    assert set(summary["planners"]["idm"]["metrics"]) == set(CLOSED_LOOP_KEYS)


def test_commonroad_selection_balances_files_and_types() -> None:
    """A small CommonRoad run takes scenarios round-robin over the recorded files and, within each file, the type
    taken least often so far; the choice is deterministic given the seed and every scenario is taken when N is
    large enough."""
    from types import SimpleNamespace

    from gcpgp_opt.benchmark.runner import select_balanced

    # file a: 3 x t1, 1 x t2; file b: 1 x t1; file c: 2 x t2
    spec = [("a", "t1"), ("a", "t1"), ("a", "t1"), ("a", "t2"), ("b", "t1"), ("c", "t2"), ("c", "t2")]
    scs = [SimpleNamespace(source=f"commonroad:{f}", scenario_type=t, i=i) for i, (f, t) in enumerate(spec)]
    got = select_balanced(scs, 4, seed=0)  # type: ignore[arg-type]
    # visit a (t1, least taken by name), b (t1: its only type), c (t2), then a again: t2 (taken once, t1 twice)
    assert [(s.source[-1], s.scenario_type) for s in got] == [("a", "t1"), ("b", "t1"), ("c", "t2"), ("a", "t2")]
    assert [s.i for s in select_balanced(scs, 4, seed=0)] == [s.i for s in got]  # type: ignore[arg-type]
    firsts = {select_balanced(scs, 1, seed=k)[0].i for k in range(20)}  # type: ignore[arg-type]
    assert firsts == {0, 1, 2}  # the seed shuffles within a file's type group
    assert sorted(s.i for s in select_balanced(scs, 100, seed=3)) == list(range(7))  # type: ignore[arg-type]


def test_violation_and_fallback_counters_are_summed_over_steps(
    tmp_path: Path, scenarios: list[Scenario], test_planners: None
) -> None:
    run = run_benchmark(_config(("test-counting", "idm")), scenarios=scenarios)
    summary, _ = write_outputs(run, tmp_path)
    block = summary["planners"]["test-counting"]
    steps = sum(r.num_iterations for r in run.results if r.planner == "test-counting")
    assert block["fallbacks"] == {"fallback.x": float(steps)}
    per_scenario = [r.num_iterations // 2 for r in run.results if r.planner == "test-counting"]
    assert block["violations"] == {"violations.jerk": float(sum(per_scenario)), "violations.lat_accel": 0.0}
    assert summary["planners"]["idm"]["violations"] == {}
