"""A killed ``gcpgp-opt tune`` resumes without losing a finished trial; the Dask path on an in-process
LocalCluster shares the study and writes the outputs (tiny: 2 synthetic scenarios, 4 iterations)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import spawned_children

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--num-synthetic", "2", "--max-iterations", "4", "--no-progress", "--no-plots", "--pruner", "none"]


def _finished(db: Path) -> dict[int, tuple[tuple[float, ...], dict[str, object]]]:
    import optuna

    if not db.is_file():
        return {}
    try:  # read only: never create tables while the tune process may be creating them
        storage = optuna.storages.RDBStorage(f"sqlite:///{db}", skip_table_creation=True, skip_compatibility_check=True)
        study = optuna.load_study(study_name="gcpgp-opt-tune", storage=storage)
    except Exception:  # the tables or the study are not created yet
        return {}
    done = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    return {t.number: (tuple(t.values), dict(t.params)) for t in done}


def _any_complete(db: Path) -> bool:
    """Whether a trial has finished, read through a read-only SQLite connection: while the tune process creates
    its storage, an optuna reader can race its schema set-up (the writer then fails on the alembic version row)."""
    import sqlite3

    if not db.is_file():
        return False
    try:
        with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)) as con:
            row = con.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()
    except sqlite3.Error:  # the tables are not created yet, or the file is locked for a moment
        return False
    return bool(row and row[0] > 0)


def test_killed_run_resumes_without_losing_a_finished_trial(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    cmd = [
        sys.executable,
        "-m",
        "gcpgp_opt.cli",
        "tune",
        "--out",
        str(out),
        "--trials",
        "4",
        "--validation",
        "0",
        *TINY,
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not _any_complete(out / "study.db") and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.3)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, err.decode(errors="replace")[-2000:]
    before = _finished(out / "study.db")
    assert before, "no trial finished before the kill"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    after = _finished(out / "study.db")
    assert all(after.get(n) == v for n, v in before.items())  # nothing finished is lost or changed
    assert len(after) == 4  # the resumed run added only the missing trials
    assert "No validation scenarios" in done.stdout and (out / "tuned.yaml").is_file()


def test_dask_local_cluster_shares_one_study(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from gcpgp_opt.opt.config import load_opt_config
    from gcpgp_opt.tuning import TuneConfig, tune

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        cfg = TuneConfig(
            out=tmp_path / "tune",
            trials=2,
            objectives=("cls_nr", "tpi"),
            num_synthetic=2,
            validation=1,
            max_iterations=4,
            workers=2,
            dask_scheduler=cluster.scheduler_address,
            progress=False,
        )
        result = tune(cfg)
    trials = _finished(tmp_path / "tune" / "study.db")
    assert len(trials) == 2 and all(len(v) == 2 for v, _ in trials.values())
    assert result.trial in trials and load_opt_config(result.overlay) is not None
    assert {"history.png", "pareto.png", "report.md"} <= {p.name for p in result.files}
    assert result.validation["num_scenarios"] == 1 and result.validation["sentence"]
    import json

    par = json.loads((tmp_path / "tune" / "tune.json").read_text())["result"]["parallel"]
    assert par["trials"] == 2 and par["trial_s_sum"] > 0 and par["ratio"] > 0  # both trials ended in this run
    assert "x one worker" in (tmp_path / "tune" / "report.md").read_text()
    import optuna

    from gcpgp_opt.tuning.study import open_storage

    db = f"sqlite:///{tmp_path / 'tune' / 'study.db'}"
    study = optuna.load_study(study_name="gcpgp-opt-tune", storage=open_storage(db, heartbeat=False))
    per = study.trials[0].user_attrs["per_scenario"]
    assert set(per) == {"cls_nr", "tpi"} and len(per["cls_nr"]) == 2  # per-scenario values kept with the trial


def test_dask_local_n_starts_and_closes_its_own_cluster(tmp_path: Path) -> None:
    """``dask_scheduler="local:1"``: the trials run on a LocalCluster started for the run (the benchmark's
    ``--dask-scheduler local:N`` helper), validation on local processes; no worker process is left."""
    pytest.importorskip("distributed")
    psutil = pytest.importorskip("psutil")
    from gcpgp_opt.tuning import TuneConfig, tune

    before = {p.pid for p in spawned_children()}
    cfg = TuneConfig(
        out=tmp_path / "tune",
        trials=2,
        num_synthetic=2,
        validation=1,
        max_iterations=4,
        pruner="none",
        dask_scheduler="local:1",
        progress=False,
        plots=False,
    )
    result = tune(cfg)
    assert len(_finished(tmp_path / "tune" / "study.db")) == 2 and result.validation["num_scenarios"] == 1
    _, alive = psutil.wait_procs([p for p in spawned_children() if p.pid not in before], timeout=5)
    assert alive == []


@pytest.mark.parametrize("spec", ["local:0", "local:x"])
def test_dask_local_n_must_be_a_positive_integer(tmp_path: Path, capsys: pytest.CaptureFixture[str], spec: str) -> None:
    """As for the benchmark: one line, exit 2, nothing created."""
    from gcpgp_opt.cli import main

    assert main(["tune", "--out", str(tmp_path / "tune"), "--dask-scheduler", spec, *TINY]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--dask-scheduler {spec}:" in err[0] and "integer >= 1" in err[0], err
    assert not (tmp_path / "tune").exists()
