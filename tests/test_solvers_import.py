"""`import solvers` (and every submodule) must not import torch or gcpgp_opt; the package import is light."""

from __future__ import annotations

import subprocess
import sys


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    return out.stdout.strip()


def test_import_solvers_does_not_import_torch_or_gcpgp_opt():
    code = (
        "import sys, importlib, solvers\n"
        "light = not any(m in sys.modules for m in ('osqp', 'casadi', 'ruckig', 'qpsolvers'))\n"
        "for m in ('status', 'piecewise_jerk', 'reference_path', 'path_qp', 'speed_qp', 'ruckig_profile'):\n"
        "    importlib.import_module('solvers.' + m)\n"
        "bad = sorted(m for m in sys.modules if m == 'torch' or m.startswith(('torch.', 'gcpgp_opt')))\n"
        "print(light, bad)\n"
    )
    assert _run(code) == "True []"
