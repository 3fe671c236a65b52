#!/usr/bin/env bash
# Create .venv and install gcpgp-opt with its dev/distributed extras.
# torch is installed first and pinned to the 2.13.0 CPU build so that no requirement pulls a CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q "torch==2.13.0"
# the numerical packages at the versions the recorded results were measured with (constraints.txt)
python -m pip install -q -c constraints.txt -e ".[dev,distributed]"
python -c "import torch, gcpgp_opt, solvers; print('gcpgp-opt environment ready: torch', torch.__version__)"
