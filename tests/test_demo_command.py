"""``gcpgp-opt demo`` can be run again: its own default folder is replaced, another --out is not."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcpgp_opt.cli import main

ARGS = ["demo", "--num-scenarios", "1", "--planners", "idm", "--render", "0", "--workers", "1"]


def test_demo_runs_twice_in_its_default_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(ARGS) == 0
    assert main(ARGS) == 0  # the README's quick start, run a second time
    assert (tmp_path / "runs" / "demo" / "summary.json").is_file()


def test_demo_keeps_a_previous_run_in_another_folder(tmp_path: Path) -> None:
    out = str(tmp_path / "mine")
    assert main([*ARGS, "--out", out]) == 0
    assert main([*ARGS, "--out", out]) == 2  # refused: a finished run is not replaced without --overwrite
    assert main([*ARGS, "--out", out, "--overwrite"]) == 0
