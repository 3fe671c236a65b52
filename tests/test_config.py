"""YAML → dataclass config loading: unknown keys, wrong types and range checks are one-line errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from gcpgp_opt.config import ConfigError, config_from_dict, config_to_dict, load_config


@dataclass(frozen=True)
class Inner:
    margin_m: float = 0.5
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.margin_m < 0:
            raise ValueError("margin_m must be >= 0")


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    steps: int = 3
    offsets_m: tuple[float, ...] = (-1.0, 0.0, 1.0)
    inner: Inner = field(default_factory=Inner)
    limit: float | None = None


def test_load_roundtrip(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("name: y\nsteps: 5\noffsets_m: [0, 2]\ninner:\n  margin_m: 1\nlimit: 3\n")
    cfg = load_config(Outer, p)
    assert cfg == Outer(name="y", steps=5, offsets_m=(0.0, 2.0), inner=Inner(margin_m=1.0), limit=3.0)
    assert config_from_dict(Outer, config_to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("nme: y\n", "unknown key(s) nme"),
        ("steps: 2.5\n", "expected an integer"),
        ("inner:\n  margin_m: -1\n", "margin_m must be >= 0"),
        ("inner:\n  enabled: 1\n", "expected true/false"),
        ("offsets_m: 3\n", "expected a list"),
        ("a: [1,\n", "malformed YAML"),
    ],
)
def test_bad_configs_are_one_line_errors(tmp_path: Path, text: str, fragment: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, p)
    assert fragment in str(exc.value)
    assert "\n" not in str(exc.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(Outer, tmp_path / "nope.yaml")


def test_plain_dataclasses_are_validated_strictly(tmp_path: Path) -> None:
    """Plain stdlib dataclasses (no field constraints) get the same strict typing as the declarative ones."""
    p = tmp_path / "c.yaml"
    cases = {
        "limit: .inf\n": "limit: must be finite (got inf)",
        "limit: .nan\n": "limit: must be finite",
        "inner:\n  margin_m: '1.5'\n": "inner.margin_m: expected a number, got '1.5'",
        "name: 5\n": "name: expected a string, got 5",
        "steps: 2.0\n": "steps: expected an integer, got 2.0",
        "steps: true\n": "steps: expected an integer, got True",
        "offsets_m: [0, x]\n": "offsets_m[1]: expected a number, got 'x'",
        "inner: 3\n": "inner: expected a mapping, got 3",
        "inner:\n  zz: 1\n  aa: 2\n": "inner: unknown key(s) zz, aa",
        "- 1\n": "top level must be a mapping",
    }
    for text, message in cases.items():
        p.write_text(text)
        with pytest.raises(ConfigError) as exc:
            load_config(Outer, p)
        assert str(exc.value) == f"{p}: {message}" or (message in str(exc.value) and str(p) in str(exc.value))
        assert "\n" not in str(exc.value)


def test_non_utf8_file_is_one_line(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_bytes(b"name: \xff\xfe x\n")
    with pytest.raises(ConfigError, match="not UTF-8") as exc:
        load_config(Outer, p)
    assert "\n" not in str(exc.value) and str(p) in str(exc.value)


def test_lists_become_tuples_and_ints_floats(tmp_path: Path) -> None:
    cfg = config_from_dict(Outer, {"offsets_m": [1, 2], "limit": 3, "inner": {"margin_m": 2}})
    assert cfg.offsets_m == (1.0, 2.0) and isinstance(cfg.offsets_m, tuple)
    assert all(type(v) is float for v in (*cfg.offsets_m, cfg.limit, cfg.inner.margin_m))
    assert config_from_dict(Outer, {"limit": None}).limit is None
