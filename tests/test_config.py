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
