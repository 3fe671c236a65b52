"""Issue #18: nothing a user gives the tools may delete their files, waste a run, or hide behind a zero score.

Every case of the issue is kept here as a regression test (each was written as a failing test first):

* the scenario cache owns only what it wrote (foreign folders refused, stale entries replaced, two racing
  processes safe);
* a benchmark request is validated before the first scenario runs (planner configs, checkpoints, the output
  directory, ``--max-iterations``, ``--num-scenarios``): one line on stderr, exit 2, nothing overwritten;
* a checkpoint that cannot be loaded is an error (an explicit ``--allow-predictor-fallback`` is counted and noted);
* results are appended per scenario, an interrupted run (Ctrl-C, SIGTERM) is marked partial and resumable;
* lost workers: a ``--workers`` pool or a Dask cluster reruns a dead worker's scenarios (bounded), and a run that
  cannot go on (no Dask worker for ``--dask-worker-timeout``, ``KilledWorker``, a pool that keeps breaking) fails
  with one line, its finished scenarios saved (``tests/_faults.py`` kills the workers; LocalClusters on 127.0.0.1);
* a killed run (SIGKILL) leaves no worker process and no temporary file behind (``benchmarks/fault_injection.py``);
* ``.npz`` members are size-capped and scenario time stamps must increase strictly.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcpgp_opt.benchmark.runner import run_task as _REAL_RUN_TASK
from gcpgp_opt.cli import main
from tests.conftest import REPO_ROOT, build_small_lane_graph, build_small_scenario

SUITE = "synthetic-intersections"


def _one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _bench(out: Path | str, *extra: str, num: int = 2, planners: str = "idm", iters: int = 5) -> list[str]:
    return [
        "benchmark",
        "--suite",
        SUITE,
        "--num-scenarios",
        str(num),
        "--seed",
        "0",
        "--planners",
        planners,
        "--max-iterations",
        str(iters),
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def no_run(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts scenarios run (a request refused before the first scenario leaves it empty)."""
    import gcpgp_opt.benchmark.runner as runner

    calls: list[int] = []
    real = runner.run_task

    def counting(task):  # type: ignore[no-untyped-def]
        calls.append(task.index)
        return real(task)

    monkeypatch.setattr(runner, "run_task", counting)
    return calls


# ============================================================================================ 1. the cache
def test_cache_dir_of_foreign_npz_files_is_refused_and_kept(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.suite import SuiteCacheError, load_suite

    mine = tmp_path / "my_scenes"
    mine.mkdir()
    np.savez(mine / "precious.npz", a=np.arange(3))
    (mine / "notes.txt").write_text("mine")
    before = _snapshot(mine)
    with pytest.raises(SuiteCacheError, match="not a gcpgp-opt scenario cache"):
        load_suite(SUITE, 2, 0, cache_dir=mine)
    assert _snapshot(mine) == before


def test_cli_cache_dir_of_foreign_files_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    mine = tmp_path / "my_scenes"
    mine.mkdir()
    np.savez(mine / "precious.npz", a=np.arange(3))
    before = _snapshot(mine)
    assert main(_bench(tmp_path / "out", "--cache-dir", str(mine))) == 2
    _one_line_error(capsys, "not a gcpgp-opt scenario cache", str(mine))
    assert _snapshot(mine) == before and no_run == []


def test_scenarios_out_folder_with_another_num_is_not_a_cache(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.suite import SuiteCacheError, generate_suite, load_suite

    folder = tmp_path / "suite"
    generate_suite(SUITE, 2, 0, out_dir=folder, progress=False)
    before = _snapshot(folder)
    with pytest.raises(SuiteCacheError):
        load_suite(SUITE, 3, 0, cache_dir=folder)
    assert _snapshot(folder) == before


def test_clear_cache_refuses_a_foreign_folder(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.suite import SuiteCacheError, clear_cache, load_suite

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("x")
    with pytest.raises(SuiteCacheError):
        clear_cache(SUITE, 2, 0, cache_dir=mine)
    assert (mine / "thesis.tex").exists()
    cache = tmp_path / "cache"
    load_suite(SUITE, 1, 0, cache_dir=cache)
    clear_cache(SUITE, 1, 0, cache_dir=cache)
    assert not cache.exists()


def test_owned_cache_is_marked_and_a_stale_one_is_replaced_entry_by_entry(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import gcpgp_opt.scenarios.suite as suite_mod

    cache = tmp_path / "cache"
    first = suite_mod.load_suite(SUITE, 3, 4, cache_dir=cache)
    assert (cache / suite_mod.CACHE_MARKER).is_file()
    calls: list[int] = []
    real = suite_mod.generate_scenario

    def counting(suite: str, seed: int, index: int):  # type: ignore[no-untyped-def]
        calls.append(index)
        return real(suite, seed, index)

    monkeypatch.setattr(suite_mod, "generate_scenario", counting)
    # another --num: the entries already there are kept, only the new one is generated
    more = suite_mod.load_suite(SUITE, 4, 4, cache_dir=cache)
    assert calls == [3] and [s.scenario_id for s in more[:3]] == [s.scenario_id for s in first]
    assert json.loads((cache / "manifest.json").read_text())["num"] == 4
    # fewer: nothing generated, the manifest says 2, the entry no longer listed is removed
    calls.clear()
    fewer = suite_mod.load_suite(SUITE, 2, 4, cache_dir=cache)
    assert calls == [] and len(fewer) == 2
    assert sorted(p.name for p in cache.glob("*.npz")) == [f"{s.scenario_id}.npz" for s in first[:2]]
    # a file that is not ours inside our cache is never deleted
    (cache / "README.txt").write_text("keep me")
    man = json.loads((cache / "manifest.json").read_text())
    man["generator_version"] = "old"
    (cache / "manifest.json").write_text(json.dumps(man))
    suite_mod.load_suite(SUITE, 2, 4, cache_dir=cache)
    assert (cache / "README.txt").read_text() == "keep me"
    assert not list(cache.glob("*.tmp"))


_RACE = """
import sys
from gcpgp_opt.scenarios.suite import load_suite, scenario_id
num = int(sys.argv[2])
for _ in range(6):
    got = load_suite("synthetic-intersections", num, 3, cache_dir=sys.argv[1])
    want = [scenario_id("synthetic-intersections", 3, i) for i in range(num)]
    assert [s.scenario_id for s in got] == want, [s.scenario_id for s in got]
print("ok")
"""


def test_two_processes_sharing_a_cache_are_safe(tmp_path: Path) -> None:
    cache = tmp_path / "shared-cache"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _RACE, str(cache), str(num)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for num in (2, 3, 4)
    ]
    outs = [p.communicate(timeout=240) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0 and out.strip() == "ok", err[-2000:]
    from gcpgp_opt.scenarios.io import load_scenario
    from gcpgp_opt.scenarios.suite import generate_scenario

    man = json.loads((cache / "manifest.json").read_text())
    for sid in man["scenario_ids"]:
        got = load_scenario(cache / f"{sid}.npz")
        want = generate_scenario(SUITE, 3, int(sid.rsplit("-", 1)[1]))
        assert np.array_equal(got.ego.x, want.ego.x)


def test_a_second_loader_waits_for_the_cache_lock(tmp_path: Path) -> None:
    """Deterministic half of the race: while one loader holds the cache, another neither reads nor deletes."""
    import threading

    import gcpgp_opt.scenarios.suite as suite_mod

    cache = tmp_path / "cache"
    suite_mod.load_suite(SUITE, 2, 1, cache_dir=cache)
    done: list[int] = []
    with suite_mod._locked(cache):
        t = threading.Thread(target=lambda: done.append(len(suite_mod.load_suite(SUITE, 3, 1, cache_dir=cache))))
        t.start()
        t.join(1.0)
        assert done == [] and json.loads((cache / "manifest.json").read_text())["num"] == 2
    t.join(60)
    assert done == [3]


# ========================================================================= 2. planner configs, before the run
def _prior_run(tmp_path: Path) -> Path:
    """An output folder holding a previous good run (its files must survive a refused request)."""
    out = tmp_path / "prev"
    assert main(_bench(out, num=1)) == 0
    return out


BAD_CONFIGS = {
    "unknown key": (b"no_such_section:\n  x: 1\n", "unknown key"),
    "wrong type": (b"predictor:\n  max_modes: six\n", "max_modes"),
    "inf": (b"predictor:\n  probability_floor: .inf\n", "finite"),
    "nan": (b"cost:\n  weights:\n    ttc: .nan\n", "finite"),
    "not utf-8": (b"predictor:\n  variant: \xff\xfe gcpgp\n", "UTF-8"),
    "not a mapping": (b"- 1\n- 2\n", "mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_bad_planner_config_is_refused_before_the_run(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    out = _prior_run(tmp_path)
    capsys.readouterr()
    no_run.clear()
    before = _snapshot(out)
    data, needle = BAD_CONFIGS[case]
    cfg = tmp_path / "bad.yaml"
    cfg.write_bytes(data)
    argv = _bench(out, "--overwrite", "--planner-config", f"gcpgp-opt={cfg}", num=1, planners="gcpgp-opt")
    assert main(argv) == 2
    _one_line_error(capsys, needle, str(cfg))
    assert no_run == [] and _snapshot(out) == before


def test_config_for_a_planner_that_takes_none_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    cfg = REPO_ROOT / "configs" / "gcpgp_opt.yaml"
    assert main(_bench(tmp_path / "out", "--planner-config", f"idm={cfg}")) == 2
    _one_line_error(capsys, "idm", "configuration file")
    assert no_run == [] and not (tmp_path / "out").exists()


def test_library_run_refuses_an_unbuildable_planner_before_the_first_scenario(no_run: list[int]) -> None:
    from gcpgp_opt.benchmark.runner import BenchmarkConfig, BenchmarkError, run_benchmark

    sc = build_small_scenario(build_small_lane_graph(), num_iterations=6, num_future=80)
    cfg = BenchmarkConfig(planners=("idm",), num_scenarios=1, planner_options={"idm": {"no_such_option": 1.0}})
    with pytest.raises(BenchmarkError, match="no_such_option"):
        run_benchmark(cfg, scenarios=[sc])
    assert no_run == []


# ============================================================================================ 3. checkpoints
def _ckpt_config(tmp_path: Path, checkpoint: Path) -> Path:
    cfg = tmp_path / "ckpt.yaml"
    cfg.write_text(f"predictor:\n  checkpoint: {checkpoint}\n")
    return cfg


def _checkpoint_cases(tmp_path: Path) -> dict[str, Path]:
    import torch

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 100)
    refused = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, refused)
    return {"missing": tmp_path / "nope.pt", "corrupt": corrupt, "refused": refused}


@pytest.mark.parametrize("case", ["missing", "corrupt", "refused"])
def test_unloadable_predictor_checkpoint_is_an_error(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    ckpt = _checkpoint_cases(tmp_path)[case]
    cfg = _ckpt_config(tmp_path, ckpt)
    argv = _bench(tmp_path / "out", "--planner-config", f"gcpgp-opt={cfg}", num=1, planners="gcpgp-opt")
    assert main(argv) == 2
    _one_line_error(capsys, "checkpoint", str(ckpt))
    assert no_run == []


def test_planner_with_a_missing_checkpoint_is_an_error(no_run: list[int]) -> None:
    from gcpgp_opt.benchmark.runner import BenchmarkConfig, BenchmarkError, run_benchmark

    sc = build_small_scenario(build_small_lane_graph(), num_iterations=6, num_future=80)
    cfg = BenchmarkConfig(planners=("gcpgp",), num_scenarios=1, planner_options={"gcpgp": {"checkpoint": "/no/x.pt"}})
    with pytest.raises(BenchmarkError, match="checkpoint"):
        run_benchmark(cfg, scenarios=[sc])
    assert no_run == []


def test_explicit_predictor_fallback_is_counted_and_noted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _ckpt_config(tmp_path, tmp_path / "nope.pt")
    out = tmp_path / "out"
    argv = _bench(
        out, "--planner-config", f"gcpgp-opt={cfg}", "--allow-predictor-fallback", num=1, planners="gcpgp-opt", iters=4
    )
    assert main(argv) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / "summary.json").read_text())
    block = doc["planners"]["gcpgp-opt"]
    assert any("rule-based proposals only" in n and "nope.pt" in n for n in doc["notes"])
    assert block["notes"] and "nope.pt" in block["notes"][0]
    assert block["fallbacks"]["fallback.predictor_unavailable"] == 4.0
    assert block["fallbacks"]["fallback.predictor"] == 4.0
    assert "gcpgp-opt *" in printed and "rule-based proposals only" in printed


def test_predictor_fallback_option_needs_gcpgp_opt(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(_bench(tmp_path / "out", "--allow-predictor-fallback")) == 2
    _one_line_error(capsys, "--allow-predictor-fallback")


def test_gcpgp_opt_planner_raises_on_an_unloadable_predictor_unless_allowed(tmp_path: Path) -> None:
    from gcpgp_opt.opt.planner import PredictorUnavailableError, make_gcpgp_opt
    from gcpgp_opt.planners.base import PlannerInitialization

    sc = build_small_scenario(build_small_lane_graph(), num_iterations=6, num_future=80)
    init = PlannerInitialization(map=sc.map, route=sc.route, mission_goal=sc.mission_goal, ego_params=sc.ego_params)
    p = make_gcpgp_opt(**{"predictor.checkpoint": str(tmp_path / "nope.pt")})
    with pytest.raises(PredictorUnavailableError, match="nope.pt"):
        p.preflight()
    with pytest.raises(PredictorUnavailableError):
        p.initialize(init)
    ok = make_gcpgp_opt(**{"predictor.checkpoint": str(tmp_path / "nope.pt")}, allow_predictor_fallback=True)
    notes = ok.preflight()
    assert len(notes) == 1 and "nope.pt" in notes[0]


# ================================================================================= 4. output directory, resume
def test_out_existing_file_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    f = tmp_path / "results.txt"
    f.write_text("precious")
    assert main(_bench(f)) == 2
    _one_line_error(capsys, str(f), "file")
    assert f.read_text() == "precious" and no_run == []


def test_out_under_a_file_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert main(_bench(f / "sub")) == 2
    _one_line_error(capsys, "--out")
    assert no_run == []


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_out_read_only_folder_is_refused_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(_bench(ro / "out")) == 2
        _one_line_error(capsys, "--out")
    finally:
        ro.chmod(0o700)
    assert no_run == []


def _without_root_file_powers() -> None:
    """In the child before exec: drop CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the bounding set, so that root,
    too, is held to file permissions after the exec (a no-op for other users)."""
    import ctypes

    if os.geteuid() == 0:
        libc = ctypes.CDLL(None, use_errno=True)
        for cap in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
            if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
                raise OSError(ctypes.get_errno(), "PR_CAPBSET_DROP")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux capabilities")
@pytest.mark.parametrize(("sub", "why"), [("out", "cannot be created"), ("", "is not writable")])
def test_out_read_only_folder_is_refused_before_the_run_for_root_too(tmp_path: Path, sub: str, why: str) -> None:
    """The read-only case of the issue in a real ``gcpgp-opt benchmark`` process held to file permissions (as root
    too, where the in-process test above is skipped): a new --out under a read-only folder, or a read-only --out
    itself, is one line, exit 2, before any scenario runs; nothing is written."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    out = ro / sub if sub else ro
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "gcpgp_opt.cli", *_bench(out, num=1)],
            capture_output=True,
            text=True,
            env=env,
            timeout=180,
            preexec_fn=_without_root_file_powers,
        )
    except subprocess.SubprocessError as exc:
        pytest.skip(f"cannot drop the file capabilities here: {exc}")
    finally:
        ro.chmod(0o700)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert f"--out {out} {why}" in lines[0] and "Permission denied" in lines[0], lines[0]
    assert list(ro.iterdir()) == []


def test_out_empty_string_is_refused(capsys: pytest.CaptureFixture[str], no_run: list[int]) -> None:
    assert main(_bench("")) == 2
    _one_line_error(capsys, "--out")
    assert no_run == []


def test_out_foreign_non_empty_folder_needs_overwrite_and_keeps_foreign_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "paper.tex").write_text("x")
    assert main(_bench(out)) == 2
    _one_line_error(capsys, "--overwrite")
    assert no_run == []
    assert main(_bench(out, "--overwrite")) == 0
    assert (out / "paper.tex").read_text() == "x" and (out / "summary.json").is_file()


def test_previous_run_is_not_overwritten_without_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    out = _prior_run(tmp_path)
    capsys.readouterr()
    no_run.clear()
    before = _snapshot(out)
    assert main(_bench(out, num=1)) == 2
    _one_line_error(capsys, "--overwrite")
    assert _snapshot(out) == before and no_run == []
    assert main(_bench(out, "--overwrite", num=1)) == 0


def test_results_are_appended_per_scenario(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import gcpgp_opt.benchmark.runner as runner

    out = tmp_path / "out"
    seen: list[int] = []
    real = runner.run_task

    def watching(task):  # type: ignore[no-untyped-def]
        lines = (out / "results.jsonl").read_text().splitlines() if (out / "results.jsonl").exists() else []
        seen.append(len(lines))
        return real(task)

    monkeypatch.setattr(runner, "run_task", watching)
    assert main(_bench(out, num=3)) == 0
    assert seen == [0, 1, 2]  # each scenario was on disk before the next one started
    assert len((out / "results.jsonl").read_text().splitlines()) == 3


def _interrupt_at(monkeypatch: pytest.MonkeyPatch, index: int) -> list[int]:
    """run_task that raises KeyboardInterrupt (Ctrl-C) at scenario ``index`` (-1: never) and records the calls."""
    import gcpgp_opt.benchmark.runner as runner

    calls: list[int] = []
    real = _REAL_RUN_TASK

    def interrupting(task):  # type: ignore[no-untyped-def]
        calls.append(task.index)
        if task.index == index:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(runner, "run_task", interrupting)
    return calls


def test_ctrl_c_saves_finished_scenarios_and_resume_completes_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from gcpgp_opt.benchmark.report import deterministic_view

    out = tmp_path / "out"
    _interrupt_at(monkeypatch, 2)
    assert main(_bench(out, num=3, planners="idm,log-replay")) == 130
    line = _one_line_error(capsys, "2 of 3 scenarios saved", "--resume")
    assert str(out) in line
    partial = json.loads((out / "summary.json").read_text())
    assert partial["partial"] is True and partial["num_scenarios"] == 2
    # a different request is refused with one line, nothing changed
    before = _snapshot(out)
    assert main(_bench(out, "--resume", num=3, planners="idm")) == 2
    _one_line_error(capsys, "--resume", "planners")
    assert _snapshot(out) == before
    # the same request continues: only scenario 2 runs
    calls = _interrupt_at(monkeypatch, -1)
    assert main(_bench(out, "--resume", num=3, planners="idm,log-replay")) == 0
    assert calls == [2]
    done = json.loads((out / "summary.json").read_text())
    assert done["partial"] is False and done["num_scenarios"] == 3
    fresh = tmp_path / "fresh"
    assert main(_bench(fresh, num=3, planners="idm,log-replay")) == 0
    assert deterministic_view(done) == deterministic_view(json.loads((fresh / "summary.json").read_text()))
    assert (out / "scenarios.csv").read_text() == (fresh / "scenarios.csv").read_text()
    # both parts ran in this environment: one entry, with the versions the run used
    import numpy

    from gcpgp_opt.provenance import environment

    envs = json.loads((out / "run.json").read_text())["environments"]
    assert envs == [environment()] and envs[0]["numpy"] == numpy.__version__


def test_environment_names_missing_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    import gcpgp_opt.provenance as prov

    monkeypatch.setattr(prov, "ENVIRONMENT_PACKAGES", ("numpy", "no-such-distribution-gcpgp"))
    env = prov.environment()
    assert env["no-such-distribution-gcpgp"] == "missing" and env["numpy"] != "missing"
    assert env["python"].count(".") == 2 and env["platform"]


def test_interrupted_run_needs_resume_or_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    _interrupt_at(monkeypatch, 1)
    assert main(_bench(out, num=2)) == 130
    capsys.readouterr()
    assert main(_bench(out, num=2)) == 2
    _one_line_error(capsys, "--resume", "--overwrite")


def test_resume_tolerates_a_truncated_last_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    _interrupt_at(monkeypatch, 2)
    assert main(_bench(out, num=3)) == 130
    with (out / "results.jsonl").open("a") as fh:
        fh.write('{"index": 2, "scenario_id": "si-s0-0')  # a crash in the middle of a write
    calls = _interrupt_at(monkeypatch, -1)
    assert main(_bench(out, "--resume", num=3)) == 0
    assert calls == [2]
    assert json.loads((out / "summary.json").read_text())["num_scenarios"] == 3


def test_resume_without_a_run_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(_bench(tmp_path / "new", "--resume")) == 2
    _one_line_error(capsys, "--resume")


def _ctrl_c_as_in_a_terminal() -> None:
    """In the child before exec: SIGINT back to its default action. A command started in the background by a
    non-interactive shell (``cmd &``, as CI runners and ``nohup`` do) inherits SIGINT ignored, and Python then
    installs no KeyboardInterrupt handler: Ctrl-C could never reach the benchmark the tests start."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_stops_a_real_run_with_one_line(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    argv = _bench(out, num=6, planners="pdm-closed", iters=30)
    cmd = [sys.executable, "-m", "gcpgp_opt.cli", *argv]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_ctrl_c_as_in_a_terminal
    )
    results = out / "results.jsonl"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "scenarios saved" in lines[0], err
    saved = len(results.read_text().splitlines())
    assert f"{saved} of 6 scenarios saved" in lines[0]
    assert json.loads((out / "summary.json").read_text())["partial"] is True


def test_sigint_to_the_process_group_stops_a_pool_run(tmp_path: Path) -> None:
    """Ctrl-C in a terminal reaches the workers too: they ignore it, the parent stops them and saves."""
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    argv = _bench(out, "--workers", "2", num=8, planners="pdm-closed", iters=40)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcpgp_opt.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        preexec_fn=_ctrl_c_as_in_a_terminal,
    )
    results = out / "results.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and time.monotonic() - t0 < 30, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"{len(results.read_text().splitlines())} of 8 scenarios saved" in lines[0], err


_CTRL_C_WHILE_IMPORTING = """
import os, signal, sys

MODULE = sys.argv.pop(1)

class CtrlC:  # a real SIGINT, sent by the process to itself when MODULE starts to load
    def find_spec(self, name, path=None, target=None):
        if name == MODULE:
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None

sys.meta_path.insert(0, CtrlC())
from gcpgp_opt.cli import main  # what the gcpgp-opt entry point runs

sys.exit(main())
"""

_BEFORE_THE_FIRST_SCENARIO = "gcpgp-opt benchmark: interrupted before the first scenario ran; nothing was saved"


@pytest.mark.parametrize(
    ("module", "line"),
    [
        ("gcpgp_opt.commands.benchmark", "gcpgp-opt benchmark: interrupted while starting; nothing was done"),
        ("gcpgp_opt.benchmark.runner", _BEFORE_THE_FIRST_SCENARIO),
        ("numpy", _BEFORE_THE_FIRST_SCENARIO),
        ("shapely", _BEFORE_THE_FIRST_SCENARIO),
    ],
)
def test_sigint_while_the_modules_load_is_one_line(tmp_path: Path, module: str, line: str) -> None:
    """Ctrl-C in the first second of ``gcpgp-opt benchmark`` (its imports) ends it as a Ctrl-C later does: one
    line, exit 130, no traceback, nothing written."""
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    argv = _bench(out, num=1)
    proc = subprocess.run(
        [sys.executable, "-c", _CTRL_C_WHILE_IMPORTING, module, *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
        preexec_fn=_ctrl_c_as_in_a_terminal,
    )
    assert proc.returncode == 130, proc.stderr
    assert [ln for ln in proc.stderr.splitlines() if ln.strip()] == [line], proc.stderr
    assert not out.exists()


def _start_bench(argv: list[str], stderr: int = subprocess.PIPE) -> subprocess.Popen[str]:
    """``gcpgp-opt`` with ``argv`` in a process group of its own."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-m", "gcpgp_opt.cli", *argv]
    return subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        env=env,
        start_new_session=True,
        preexec_fn=_ctrl_c_as_in_a_terminal,
    )


def _wait_saved(proc: subprocess.Popen[str], results: Path, timeout_s: float = 240) -> None:
    """Wait until ``results`` holds a scenario, the process still running."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()


@pytest.mark.slow
def test_sigterm_stops_a_real_run_like_ctrl_c_and_resume_completes_it(tmp_path: Path) -> None:
    """SIGTERM (``kill PID``, a service manager, a batch system's time limit) stops the run as Ctrl-C does: one
    line with the number of saved scenarios, a partial summary.json, exit 143 (128 + 15); --resume completes it
    (about 18 s)."""
    out = tmp_path / "out"
    argv = _bench(out, num=6, planners="pdm-closed", iters=30)
    proc = _start_bench(argv)
    _wait_saved(proc, out / "results.jsonl")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    saved = len((out / "results.jsonl").read_text().splitlines())
    assert len(lines) == 1 and f"terminated (SIGTERM): {saved} of 6 scenarios saved" in lines[0], err
    assert "--resume" in lines[0]
    partial = json.loads((out / "summary.json").read_text())
    assert partial["partial"] is True and partial["num_scenarios"] == saved
    assert any("by SIGTERM" in n for n in partial["notes"]), partial["notes"]
    assert json.loads((out / "run.json").read_text())["state"] == "interrupted"
    assert main([*argv, "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["num_scenarios"] == 6
    assert len((out / "results.jsonl").read_text().splitlines()) == 6


@pytest.mark.slow
@pytest.mark.parametrize("target", ["process", "group"])
def test_sigterm_stops_a_pool_run_and_leaves_no_worker(tmp_path: Path, target: str) -> None:
    """SIGTERM of the benchmark process (``kill PID``) or of its whole process group (``kill -TERM -PGID``, a
    service manager stopping the control group) stops a --workers run with one line, exit 143, and no pool
    process left (about 20 s)."""
    out = tmp_path / "out"
    proc = _start_bench(_bench(out, "--workers", "2", num=8, planners="pdm-closed", iters=40))
    try:
        _wait_saved(proc, out / "results.jsonl")
        assert len(_live_in_group(proc.pid)) > 1  # the workers are up
        if target == "group":
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 143 and time.monotonic() - t0 < 30, err
        assert _live_in_group(proc.pid) == []
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    saved = len((out / "results.jsonl").read_text().splitlines())
    assert len(lines) == 1 and f"terminated (SIGTERM): {saved} of 8 scenarios saved" in lines[0], err
    assert json.loads((out / "summary.json").read_text())["partial"] is True


def _live_in_group(pgid: int) -> list[str]:
    """'pid stat cmd' of the processes of process group ``pgid`` that are not zombies."""
    out = subprocess.run(["ps", "-eo", "pid=,pgid=,stat=,args="], capture_output=True, text=True, check=True).stdout
    rows = [ln.split(None, 3) for ln in out.splitlines() if len(ln.split(None, 3)) >= 3]
    return [" ".join(r[:1] + r[2:]) for r in rows if r[1] == str(pgid) and not r[2].startswith("Z")]


def test_pool_workers_exit_when_the_benchmark_process_is_killed(tmp_path: Path) -> None:
    """SIGKILL of the benchmark process (the OOM killer) leaves no worker running on as an orphan; --resume
    then completes the run (found by benchmarks/fault_injection.py: the workers waited for work forever)."""
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    argv = _bench(out, "--workers", "2", num=8, planners="pdm-closed", iters=40)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcpgp_opt.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
    try:
        results = out / "results.jsonl"
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and results.read_text().count("\n") >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        assert len(_live_in_group(proc.pid)) > 1  # the workers are up
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 20
        while _live_in_group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _live_in_group(proc.pid) == []
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert json.loads((out / "run.json").read_text())["state"] == "running"  # killed: no chance to say more
    assert main(_bench(out, "--resume", num=8, planners="pdm-closed", iters=40)) == 0
    assert json.loads((out / "summary.json").read_text())["num_scenarios"] == 8


def test_scenario_tasks_travel_without_temporary_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A task's scenario is encoded and decoded in memory, so a benchmark process or worker killed in the middle
    leaves nothing in TMPDIR (found by benchmarks/fault_injection.py: gcpgp-bench-* folders holding the
    scenario were left there by a SIGKILL of the benchmark process or of a Dask worker)."""
    import tempfile

    from gcpgp_opt.benchmark.runner import BenchmarkConfig, make_tasks, run_task, scenario_bytes, scenario_from_bytes
    from gcpgp_opt.scenarios.io import load_scenario, save_scenario

    sc = build_small_scenario(build_small_lane_graph(), num_iterations=8, num_future=80)
    on_disk = save_scenario(sc, tmp_path / "sc.npz").read_bytes()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no-temporary-files-here"))  # any temp file fails
    data = scenario_bytes(sc)
    assert scenario_bytes(scenario_from_bytes(data)) == data
    assert scenario_bytes(scenario_from_bytes(on_disk)) == data  # the same archive as the file's
    [task] = make_tasks(BenchmarkConfig(planners=("idm",), num_scenarios=1), [sc], None)
    [result] = run_task(task)
    assert result.scenario_id == sc.scenario_id and result.error is None, result.failure
    monkeypatch.undo()
    assert scenario_bytes(load_scenario(tmp_path / "sc.npz")) == data
    with pytest.raises(ValueError, match="<scenario bytes>: unreadable scenario file"):
        scenario_from_bytes(data[: len(data) // 2])


def test_summary_of_a_run_rebuilt_from_its_records_is_the_same(tmp_path: Path) -> None:
    from gcpgp_opt.benchmark.report import deterministic_view, summarize
    from gcpgp_opt.benchmark.runner import BenchmarkConfig, BenchmarkRun, ScenarioResult, run_benchmark

    base = build_small_scenario(build_small_lane_graph(), num_iterations=8, num_future=80)
    scs = [replace(base, scenario_id=f"small_{i}") for i in range(2)]
    cfg = BenchmarkConfig(planners=("idm", "log-replay"), num_scenarios=2)
    run = run_benchmark(cfg, out_dir=tmp_path / "out", scenarios=scs)
    records = [json.loads(ln) for ln in (tmp_path / "out" / "results.jsonl").read_text().splitlines()]
    records.sort(key=lambda d: d["index"])
    rebuilt = BenchmarkRun(
        config=cfg,
        results=[ScenarioResult.from_dict(r) for rec in records for r in rec["results"]],
        notes=list(run.notes),
        wall_time_s=run.wall_time_s,
        load_time_s=run.load_time_s,
        planner_notes=run.planner_notes,
    )
    assert [r.to_dict() for r in rebuilt.results] == [r.to_dict() for r in run.results]  # NaN != NaN otherwise
    assert deterministic_view(summarize(rebuilt)[0]) == deterministic_view(summarize(run)[0])


def test_scenario_result_round_trips_through_a_record() -> None:
    from gcpgp_opt.benchmark.runner import ScenarioResult

    r = ScenarioResult(
        planner="idm",
        index=3,
        scenario_id="x",
        scenario_type="t",
        score=0.25,
        metrics={"a": float("nan"), "b": 1.0 / 3.0, "c": float("inf")},
        failed=True,
        failure="nan",
        error=None,
        num_iterations=7,
        runtimes_ms=(1.5, float("nan"), -0.0),
        fallbacks={"fallback.x": 2.0},
        stage_ms={"s": (0.1, float("-inf"))},
        metrics_ms=0.7,
        simulate_s=1e-9,
        render_path=None,
        extras={"off_route_plan_share": float("nan")},
        violations={"violations.jerk": 1.0},
    )
    back = ScenarioResult.from_dict(json.loads(json.dumps(r.to_dict(), allow_nan=False)))
    assert back.failure == "nan" and back.runtimes_ms[2] == 0.0 and math.copysign(1, back.runtimes_ms[2]) < 0
    assert math.isnan(back.metrics["a"]) and back.metrics["b"] == 1.0 / 3.0 and back.metrics["c"] == float("inf")
    assert math.isnan(back.runtimes_ms[1]) and back.stage_ms["s"][1] == float("-inf")
    assert isinstance(back.runtimes_ms, tuple) and isinstance(back.stage_ms["s"], tuple)
    assert replace(back, metrics={}, runtimes_ms=(), stage_ms={}, extras={}) == replace(
        r, metrics={}, runtimes_ms=(), stage_ms={}, extras={}
    )


# ===================================================================================== 5. lost workers (pool, Dask)
def _small_scenarios(n: int = 2) -> list:  # type: ignore[type-arg]
    base = build_small_scenario(build_small_lane_graph(), num_iterations=8, num_future=80)
    return [replace(base, scenario_id=f"small_{i}") for i in range(n)]


def _scores(run) -> list[tuple[str, str, float]]:  # type: ignore[no-untyped-def]
    return [(r.scenario_id, r.planner, r.score) for r in run.results]


def _fault(monkeypatch: pytest.MonkeyPatch, name: str, *args: object) -> None:
    """Replace run_task by ``tests/_faults.py``'s ``name`` bound to this process's pid and ``args``."""
    import gcpgp_opt.benchmark.runner as runner
    from tests import _faults

    monkeypatch.setattr(runner, "run_task", functools.partial(getattr(_faults, name), os.getpid(), *args))


class _LateExitProcess:
    """A pool worker whose exit code is stored ``late`` reads after its join returned (the pool's own thread reaped
    it meanwhile), then is ``code``."""

    def __init__(self, code: int, late: int) -> None:
        self.code, self.late = code, late

    def join(self, timeout: float | None = None) -> None:
        pass

    @property
    def exitcode(self) -> int | None:
        self.late -= 1
        return None if self.late >= 0 else self.code


def test_lost_exitcode_waits_for_an_exit_code_stored_after_the_join() -> None:
    """The killed worker's SIGKILL is reported, not the SIGTERM with which the pool stopped the other one, even when
    the killed one's exit code is known only a moment after its join (the CI failure of stop 31: exit 143, not 3)."""
    from gcpgp_opt.benchmark import runner

    stopped, killed = _LateExitProcess(-signal.SIGTERM, 0), _LateExitProcess(-signal.SIGKILL, 2)
    assert runner._lost_exitcode([stopped, killed]) == -signal.SIGKILL
    assert runner._lost_exitcode([_LateExitProcess(-signal.SIGTERM, 0)]) == -signal.SIGTERM


def test_pool_reruns_the_scenarios_of_a_killed_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A --workers pool that loses a worker process (SIGKILL, the OOM killer) is replaced and the unfinished
    scenarios run again: the results equal a serial run's, with one warning line."""
    from gcpgp_opt.benchmark.runner import BenchmarkConfig, run_benchmark

    scs = _small_scenarios()
    serial = run_benchmark(BenchmarkConfig(planners=("idm",), num_scenarios=2), scenarios=scs)
    _fault(monkeypatch, "die_once", signal.SIGKILL, str(tmp_path), 0)
    pool = run_benchmark(BenchmarkConfig(planners=("idm",), num_scenarios=2, workers=2), scenarios=scs)
    assert _scores(pool) == _scores(serial) and not pool.partial
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "killed by SIGKILL" in warnings[0] and "restart 1 of at most 2" in warnings[0]


@pytest.mark.parametrize(("signum", "rc", "message"), [
    (signal.SIGKILL, 3, "died for the 2nd time (killed by SIGKILL"),
    (signal.SIGTERM, 143, "terminated (SIGTERM): 0 of 2 scenarios saved"),
])  # fmt: skip
def test_pool_that_keeps_losing_workers_fails_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture, signum: int, rc: int, message: str,
) -> None:  # fmt: skip
    """Workers killed again and again: after POOL_RESTARTS new pools the run fails with one line, exit 3, its
    summary partial; a worker ended by SIGTERM stops the run at once as SIGTERM of the benchmark does (exit 143).
    --resume continues either."""
    import gcpgp_opt.benchmark.runner as runner

    out = tmp_path / "out"
    monkeypatch.setattr(runner, "POOL_RESTARTS", 1)
    _fault(monkeypatch, "die", signum)
    assert main(_bench(out, "--workers", "2")) == rc
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert message in err[-1] and "--resume" in err[-1], err
    assert len(err) == 1, err  # (the restart's warning line goes to caplog here)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == (1 if signum == signal.SIGKILL else 0), warnings
    assert json.loads((out / "summary.json").read_text())["partial"] is True
    monkeypatch.setattr(runner, "run_task", _REAL_RUN_TASK)
    assert main(_bench(out, "--workers", "2", "--resume")) == 0


@contextlib.contextmanager
def _local_cluster(workers: int, **config: object):  # type: ignore[no-untyped-def]
    """A LocalCluster of ``workers`` worker processes (nannies) on 127.0.0.1 with the dask ``config`` set."""
    import dask
    import distributed

    with (
        dask.config.set(config),
        distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
    ):
        yield cluster


@pytest.mark.slow
def test_dask_reruns_the_task_of_a_killed_worker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A Dask worker that dies mid-scenario (its nanny starts a new one): the scheduler runs the scenario again on
    a worker that is left; the results equal a serial run's (about 15 s: two worker processes start)."""
    pytest.importorskip("distributed")
    from gcpgp_opt.benchmark.runner import BenchmarkConfig, run_benchmark

    scs = _small_scenarios()
    serial = run_benchmark(BenchmarkConfig(planners=("idm",), num_scenarios=2), scenarios=scs)
    _fault(monkeypatch, "die_once", signal.SIGKILL, str(tmp_path), 0)
    with _local_cluster(2) as cluster:
        cfg = BenchmarkConfig(planners=("idm",), num_scenarios=2, dask_scheduler=cluster.scheduler_address)
        dask = run_benchmark(cfg, scenarios=scs)
    assert (tmp_path / "attempted-0").exists()  # a worker was killed
    assert _scores(dask) == _scores(serial) and not dask.partial


def test_dask_run_whose_only_worker_died_fails_within_the_timeout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The only Dask worker dies and none comes back: the run fails with one line after --dask-worker-timeout
    (was: the client waited forever), exit 3, its summary partial."""
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    _fault(monkeypatch, "die", signal.SIGKILL)
    with _local_cluster(1) as cluster:
        for nanny in cluster.workers.values():
            nanny.close_gracefully()  # its worker is not restarted when it dies
        t0 = time.monotonic()
        argv = _bench(out, "--dask-scheduler", cluster.scheduler_address, "--dask-worker-timeout", "2")
        assert main(argv) == 3
        assert time.monotonic() - t0 < 30
    line = _one_line_error(capsys, "no worker is connected to the scheduler for 2 s", "0 of 2 scenarios saved")
    assert "--resume" in line and "2 scenario(s) left" in line
    assert json.loads((out / "summary.json").read_text())["partial"] is True


def test_dask_gives_up_on_a_scenario_that_kills_its_workers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scenario whose worker dies more often than distributed.scheduler.allowed-failures (0 here, 3 by default)
    fails the run with one line naming it (KilledWorker), exit 3."""
    pytest.importorskip("distributed")
    _fault(monkeypatch, "die", signal.SIGKILL)
    with _local_cluster(1, **{"distributed.scheduler.allowed-failures": 0}) as cluster:
        assert main(_bench(tmp_path / "out", "--dask-scheduler", cluster.scheduler_address, num=1)) == 3
    _one_line_error(capsys, "KilledWorker", "scenario si-s0-", "0 of 1 scenarios saved")


# ================================================================================================ 6. bounds
def test_num_scenarios_has_an_upper_bound(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(_bench(tmp_path / "out", num=1_000_000_000)) == 2
    _one_line_error(capsys, "--num-scenarios", "100000")


@pytest.mark.parametrize("iters", [2, 3])
def test_max_iterations_below_the_metrics_minimum_is_refused(
    iters: int, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(_bench(tmp_path / "out", iters=iters)) == 2
    _one_line_error(capsys, "--max-iterations", "4")


def test_npz_member_size_is_capped(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.io import MAX_MEMBER_BYTES, ScenarioFormatError, load_scenario

    bomb = tmp_path / "bomb.npz"
    n = MAX_MEMBER_BYTES // 8 + 1024
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("ego.x.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
            chunk = bytes(1 << 20)
            left = n * 8
            while left > 0:
                fh.write(chunk[: min(left, len(chunk))])
                left -= len(chunk)
    assert bomb.stat().st_size < 2 * 2**20  # a small file ...
    with pytest.raises(ScenarioFormatError, match="limit"):  # ... that is not decompressed
        load_scenario(bomb)


def test_npz_header_claiming_more_than_its_data_is_refused(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.io import ScenarioFormatError, load_scenario

    liar = tmp_path / "liar.npz"
    with zipfile.ZipFile(liar, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("ego.x.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (10**11,)})
            fh.write(bytes(80))
    with pytest.raises(ScenarioFormatError, match="ego.x"):
        load_scenario(liar)


def test_scenario_time_must_increase_strictly(tmp_path: Path) -> None:
    from gcpgp_opt.scenarios.io import ScenarioFormatError, load_scenario, save_scenario
    from gcpgp_opt.types import EgoStates

    sc = build_small_scenario(build_small_lane_graph(), num_iterations=6, num_future=80)
    t = sc.ego.time_s.copy()
    t[5], t[6] = t[6], t[5]
    fields = {f: getattr(sc.ego, f) for f in EgoStates.__dataclass_fields__}
    with pytest.raises(ValueError, match="strictly increasing") as exc:
        replace(sc, ego=EgoStates(**{**fields, "time_s": t}))
    # the offending stamps as plain numbers (was: "sample 5: np.float64(-1.4000000000000001) s")
    assert f"(sample 5: {t[5]:.10g} s, next {t[6]:.10g} s)" in str(exc.value) and "np." not in str(exc.value)
    flat = t.copy()
    flat[5] = flat[4]
    with pytest.raises(ValueError, match="strictly increasing"):
        replace(sc, ego=EgoStates(**{**fields, "time_s": flat}))
    # a file holding such a scenario is refused on load, naming the file
    path = save_scenario(sc, tmp_path / "ok.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["ego.time_s"] = t
    bad = tmp_path / "bad.npz"
    np.savez_compressed(bad, **arrays)  # type: ignore[arg-type]
    with pytest.raises(ScenarioFormatError, match="bad.npz"):
        load_scenario(bad)


def test_one_bad_commonroad_file_among_good_ones_is_skipped_and_named_or_strict_aborts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_run: list[int]
) -> None:
    """``gcpgp-opt benchmark --scenario-dir`` on a folder with one unreadable file next to a good one: the good one
    runs and the bad one is named in the printed notes and summary.json (was: the whole directory aborted);
    ``--strict`` aborts before any scenario with one line naming it, exit 2, nothing written."""
    pytest.importorskip("commonroad")
    from tests.test_commonroad import write_synthetic_commonroad

    folder = tmp_path / "cr"
    folder.mkdir()
    write_synthetic_commonroad(folder / "ZAM_Synthetic-1.xml")
    (folder / "broken.xml").write_text("<commonRoad><lanelet")
    argv = ["benchmark", "--scenario-dir", str(folder), "--planners", "idm", "--num-scenarios", "1",
            "--max-iterations", "5", "--no-progress"]  # fmt: skip
    assert main([*argv, "--strict", "--out", str(tmp_path / "strict")]) == 2
    _one_line_error(capsys, "broken.xml", "not a readable CommonRoad file")
    assert no_run == [] and not (tmp_path / "strict").exists()
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 0
    assert "file skipped" in capsys.readouterr().out
    doc = json.loads((out / "summary.json").read_text())
    assert doc["num_scenarios"] == 1 and no_run == [0]
    assert any("file skipped" in n and "broken.xml" in n for n in doc["notes"]), doc["notes"]


def test_unreachable_dask_scheduler_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """No scheduler at the address: one line naming it after the connect timeout, exit 2 (was a traceback)."""
    pytest.importorskip("distributed")
    import gcpgp_opt.benchmark.runner as runner
    from gcpgp_opt.cli import main

    monkeypatch.setattr(runner, "DASK_CONNECT_TIMEOUT_S", 1.0)
    argv = ["benchmark", "--planners", "idm", "--num-scenarios", "1", "--max-iterations", "10", "--no-progress",
            "--dask-scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tcp://127.0.0.1:9" in err[0] and "no scheduler answered" in err[0]
