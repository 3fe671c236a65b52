#!/usr/bin/env bash
# Set up the environment and run the closed-loop demo on the embedded synthetic suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
gcpgp-opt demo "$@"
