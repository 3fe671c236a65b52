"""The shipped configs and checkpoints: found through gcpgp_opt.resources, and carried by the wheel."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from gcpgp_opt import resources
from tests.conftest import REPO_ROOT

SHIPPED_CONFIGS = sorted(p.name for p in (REPO_ROOT / "configs").glob("*.yaml"))
SHIPPED_CHECKPOINTS = sorted(p.parent.name for p in (REPO_ROOT / "checkpoints").glob("*/model.pt"))


def test_resolver_finds_the_shipped_configs_and_checkpoints() -> None:
    assert {"gcpgp_opt.yaml", "pgp.yaml"} <= set(SHIPPED_CONFIGS)
    assert {"pgp", "hard-mask-train", "urban-driver"} <= set(SHIPPED_CHECKPOINTS)
    for name in SHIPPED_CONFIGS:
        path = resources.config_path(name)
        assert path.is_file() and path.samefile(REPO_ROOT / "configs" / name)
    for name in SHIPPED_CHECKPOINTS:
        path = resources.checkpoint_path(name)
        assert path.is_file() and path.samefile(REPO_ROOT / "checkpoints" / name / "model.pt")


def test_every_default_path_comes_from_the_resolver() -> None:
    from gcpgp_opt import config
    from gcpgp_opt.commands import train
    from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH, load_opt_config
    from gcpgp_opt.predict import planners
    from gcpgp_opt.predict.urban_driver import planner as urban_driver

    assert config.CONFIG_DIR == resources.CONFIG_DIR
    assert DEFAULT_CONFIG_PATH == resources.config_path("gcpgp_opt.yaml")
    assert train.DEFAULT_CONFIG == resources.config_path("pgp.yaml")
    assert planners.CHECKPOINT_DIR == urban_driver.CHECKPOINT_DIR == resources.CHECKPOINT_DIR
    load_opt_config()  # the shipped planner config loads from there


def test_no_module_looks_up_configs_or_checkpoints_by_its_own_location() -> None:
    pattern = re.compile(r"parents\[|parent\.parent")
    offenders = [
        str(p.relative_to(REPO_ROOT))
        for p in sorted((REPO_ROOT / "gcpgp_opt").rglob("*.py"))
        if p.name != "resources.py" and pattern.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == [], "look configs / checkpoints up through gcpgp_opt.resources"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@pytest.mark.slow
def test_wheel_carries_the_shipped_configs_and_checkpoints(tmp_path: Path) -> None:
    """``pip wheel`` (this venv's setuptools, nothing downloaded, torch not needed) packs every file, byte-exact."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO_ROOT / name, src / name)
    for name in ("gcpgp_opt", "solvers", "configs", "checkpoints"):  # the _data links stay links
        shutil.copytree(REPO_ROOT / name, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    pip_wheel = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run([*pip_wheel, "-w", str(tmp_path), str(src)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("gcpgp_opt-*.whl")
    expected = {f"gcpgp_opt/_data/configs/{n}": REPO_ROOT / "configs" / n for n in SHIPPED_CONFIGS}
    expected |= {
        f"gcpgp_opt/_data/checkpoints/{n}/model.pt": REPO_ROOT / "checkpoints" / n / "model.pt"
        for n in SHIPPED_CHECKPOINTS
    }
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        data = {n for n in names if n.startswith("gcpgp_opt/_data/")}
        assert data == set(expected)
        for name, path in expected.items():
            assert _sha256(zf.read(name)) == _sha256(path.read_bytes()), name
        assert "gcpgp_opt/resources.py" in names and "solvers/__init__.py" in names


def test_a_bare_checkpoint_name_is_a_shipped_checkpoint_and_anything_else_a_path(tmp_path: Path) -> None:
    from gcpgp_opt import resources

    assert resources.resolve_checkpoint("pgp") == resources.checkpoint_path("pgp")
    assert resources.resolve_checkpoint("pgp").is_file()
    assert resources.resolve_checkpoint("model.pt") == Path("model.pt")
    assert resources.resolve_checkpoint("runs/pgp") == Path("runs/pgp")
    assert resources.resolve_checkpoint(str(tmp_path / "w.pt")) == tmp_path / "w.pt"
