"""Where the shipped configs and checkpoints are: ``configs/*.yaml`` and ``checkpoints/<name>/model.pt``.

The files live once, at the top of the repository (``configs/``, ``checkpoints/``: what users and the README
point at). ``gcpgp_opt/_data/configs`` and ``gcpgp_opt/_data/checkpoints`` are symbolic links to those
folders, so the package reaches them through :mod:`importlib.resources` in a checkout (editable install), and
the wheel carries copies as package data (``[tool.setuptools.package-data]`` in ``pyproject.toml``): one
lookup for a checkout and an installed ``gcpgp-opt`` alike. Every module takes these paths from here.
A missing file is reported by its loader (``load_config``, ``load_checkpoint``) with the path.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

_DATA_DIR = Path(str(files("gcpgp_opt") / "_data"))

CONFIG_DIR: Path = _DATA_DIR / "configs"
"""The shipped configs (the repository's ``configs/``)."""
CHECKPOINT_DIR: Path = _DATA_DIR / "checkpoints"
"""The shipped checkpoints (the repository's ``checkpoints/``)."""


def config_path(name: str) -> Path:
    """The shipped config file ``name``, e.g. ``config_path("gcpgp_opt.yaml")``."""
    return CONFIG_DIR / name


def checkpoint_path(name: str) -> Path:
    """The shipped weights of checkpoint ``name``, e.g. ``checkpoint_path("pgp")``: ``.../pgp/model.pt``."""
    return CHECKPOINT_DIR / name / "model.pt"


def resolve_checkpoint(value: str) -> Path:
    """A checkpoint setting as a file: a bare name (no ``/``, no ``.pt``) is a shipped checkpoint
    (:func:`checkpoint_path`), anything else a path to the weights."""
    if "/" not in value and "\\" not in value and not value.endswith(".pt"):
        return checkpoint_path(value)
    return Path(value)
