"""Where a result came from: the repository commit and the software environment that produced it."""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

ENVIRONMENT_PACKAGES = (
    "numpy",
    "scipy",
    "torch",
    "shapely",
    "osqp",
    "qpsolvers",
    "casadi",
    "ruckig",
    "commonroad-io",
)
"""Distributions whose versions :func:`environment` records (the numerical ones a closed-loop result depends on:
the same commit can plan differently to the last bits with another numpy / BLAS / solver build, and a closed loop
can turn such a difference into a different outcome)."""


def git_commit(cwd: str | os.PathLike[str] | None = None) -> str:
    """``git rev-parse HEAD`` of the repository (``"unknown"`` when git or the repository is missing)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=str(cwd or Path(__file__).resolve().parent),
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def environment() -> dict[str, str]:
    """The Python version, the platform and the version of each of :data:`ENVIRONMENT_PACKAGES` (``"missing"``
    for one that is not installed)."""
    env = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ENVIRONMENT_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = "missing"
    return env
