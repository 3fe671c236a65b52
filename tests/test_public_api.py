"""The package root ``gcpgp_opt``: the public names re-export their modules' objects, lazily."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

import gcpgp_opt

ROOT = Path(__file__).resolve().parents[1]


def test_all_lists_every_export() -> None:
    assert gcpgp_opt.__all__ == sorted(gcpgp_opt._EXPORTS)
    assert {"load_scenario", "load_suite", "build_planner", "simulate", "score_closed_loop"} <= set(gcpgp_opt.__all__)
    assert set(gcpgp_opt.__all__) <= set(dir(gcpgp_opt))


@pytest.mark.parametrize("name", gcpgp_opt.__all__)
def test_each_name_is_its_modules_object(name: str) -> None:
    module = importlib.import_module(gcpgp_opt._EXPORTS[name])
    assert getattr(gcpgp_opt, name) is getattr(module, name)


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = gcpgp_opt.nope  # type: ignore[attr-defined]


def test_import_is_light() -> None:
    code = (
        "import sys, gcpgp_opt; heavy = sorted(m for m in ('numpy', 'torch', 'scipy') if m in sys.modules); "
        "print(heavy); gcpgp_opt.SimulationMode; print('torch' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, env=env)
    out = run.stdout.split()
    assert out == ["[]", "False"]


def test_build_planner_overrides_nested_or_dotted() -> None:
    nested = gcpgp_opt.build_planner("gcpgp-opt", overrides={"cost": {"weights": {"progress": 6.0}}})
    dotted = gcpgp_opt.build_planner("gcpgp-opt", overrides={"cost.weights.progress": 6.0})
    default = gcpgp_opt.build_planner("gcpgp-opt")
    assert nested.config == dotted.config != default.config  # type: ignore[attr-defined]
    assert nested.config.cost.weights.progress == 6.0  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="both in overrides and as an option"):
        gcpgp_opt.build_planner("idm", overrides={"x": 1}, x=2)
