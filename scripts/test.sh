#!/usr/bin/env bash
# Set up the environment and run the checks: ruff, mypy, pytest (all tests, shared-data ones included when
# ../shared/data/commonroad exists).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ruff check gcpgp_opt solvers tests examples benchmarks
mypy gcpgp_opt solvers
python -m pytest -q -p no:cacheprovider "$@"
