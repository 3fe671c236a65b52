#!/usr/bin/env bash
# Build the peer venv (default /work/peers-venv, or $PEERS_VENV): gcpgp-opt with the [peers] extra's CommonRoad
# planners beside it, commonroad-io 2024.3. Two steps, because every commonroad-clcs release pins osqp~=0.6.5 and
# solvers/ needs osqp>=1.0 (pip refuses the extra in one resolve): the peers first (pip picks osqp 0.6.7), then
# osqp 1.x over it and the project. clcs only calls osqp in its optional elastic-band smoothing, with arguments
# osqp 1.x accepts; pip prints the clcs/osqp conflict as an ERROR line and exits 0. See docs/peers.md.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${PEERS_VENV:-/work/peers-venv}
PY=${PYTHON:-python3.11}
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
PIP="$VENV/bin/python -m pip"
$PIP install -q --upgrade pip
$PIP install -q "torch==2.13.0"
# the [peers] list, read from pyproject.toml (one source of truth)
"$VENV/bin/python" - > "$VENV/peers-requirements.txt" <<'PY'
import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["peers"]))
PY
$PIP install -q -r "$VENV/peers-requirements.txt"
$PIP install -q "osqp>=1.0,<2" 2>&1 | grep -v "^WARNING: Location" || true
$PIP install -q -e ".[dev]" 2>&1 | grep -v "^WARNING: Location" | grep -iv "BuildBackendWarning\|^ *!!\|^ *\*\*\*\|^ *$" || true
"$VENV/bin/python" -c "import commonroad, commonroad_rp, osqp, gcpgp_opt; from importlib.metadata import version as v; \
print('peer venv ready:', 'commonroad-io', v('commonroad-io'), 'commonroad-reactive-planner', v('commonroad-reactive-planner'), 'osqp', v('osqp'))"
