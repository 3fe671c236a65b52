"""Progress reporting: a tqdm bar on a terminal, plain periodic lines elsewhere, for every caller."""

from __future__ import annotations

import io

import pytest

from gcpgp_opt import progress
from gcpgp_opt.scenarios.suite import generate_suite


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def test_progress_bar_is_tqdm_on_a_terminal_only(monkeypatch: pytest.MonkeyPatch) -> None:
    from tqdm import tqdm

    monkeypatch.setattr("sys.stderr", _Stream(tty=True))
    bar = progress.progress_bar(range(3), desc="x", leave=False)
    assert isinstance(bar, tqdm) and list(bar) == [0, 1, 2]
    off = _Stream(tty=False)
    monkeypatch.setattr("sys.stderr", off)
    assert list(progress.progress_bar(range(3), desc="x", unit="scn", leave=False)) == [0, 1, 2]
    assert "\r" not in off.getvalue() and "x: 3 scn done in" in off.getvalue()


def test_suite_generation_off_a_terminal_prints_plain_lines(monkeypatch: pytest.MonkeyPatch) -> None:
    err = _Stream(tty=False)
    monkeypatch.setattr("sys.stderr", err)
    scenarios = generate_suite("synthetic-intersections", 2, 0, progress=True)
    assert len(scenarios) == 2
    text = err.getvalue()
    assert "\r" not in text and "%|" not in text
    assert "synthetic-intersections: 2 scn done in" in text
    quiet = _Stream(tty=False)
    monkeypatch.setattr("sys.stderr", quiet)
    generate_suite("synthetic-intersections", 1, 0, progress=False)
    assert quiet.getvalue() == ""
