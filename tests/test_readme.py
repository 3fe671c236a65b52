"""The README's Python snippet runs as written, and the README stays a product page (<= 150 lines)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_is_short() -> None:
    assert len(README.read_text().splitlines()) <= 150


def test_readme_python_snippet_runs(capsys) -> None:  # type: ignore[no-untyped-def]
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1 and len(blocks[0].splitlines()) <= 15
    exec(compile(blocks[0], str(README), "exec"), {})
    out = capsys.readouterr().out
    assert "score" in out
