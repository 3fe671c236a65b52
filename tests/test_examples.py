"""The inspection example runs end to end on one scenario and prints its three-way breakdown."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_open_loop_breakdown_prints_every_stage(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["open_loop_breakdown.py", "--num", "1", "--seed", "7", "--set", "tail.enabled=false"]
    monkeypatch.setattr(sys, "argv", argv)
    runpy.run_path(str(EXAMPLES / "open_loop_breakdown.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "evaluated steps" in out and "selected kind:" in out
    for name in ("final", "selected", "top mode"):
        assert f"  {name} " in out and "+8 s: lon" in out
