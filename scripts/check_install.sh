#!/usr/bin/env bash
# The installed package works on its own: build the wheel, install it (non-editable) into a throw-away venv
# (torch==2.13.0, the CPU build, first, as scripts/setup.sh does) and run `gcpgp-opt demo --num-scenarios 1`
# and the README's Python snippet from a folder outside the repository, so the configs and checkpoints can only
# come from the wheel.
# Needs .venv (bash scripts/setup.sh): its setuptools builds the wheel, nothing is downloaded for the build.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${PYTHON:-python3}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/gcpgp-opt-install.XXXXXX")
trap 'rm -rf "$TMP"' EXIT
t0=$SECONDS
# built from a copy, so setuptools' build/ folder stays out of the working tree
mkdir "$TMP/src" "$TMP/run"
cp -a pyproject.toml README.md gcpgp_opt solvers configs checkpoints "$TMP/src/"
.venv/bin/python -m pip wheel -q --no-deps --no-build-isolation -w "$TMP/dist" "$TMP/src"
"$PY" -m venv "$TMP/venv"
"$TMP/venv/bin/python" -m pip install -q --no-compile "torch==2.13.0"
"$TMP/venv/bin/python" -m pip install -q --no-compile "$TMP"/dist/gcpgp_opt-*.whl
echo "check_install: wheel built and installed in $((SECONDS - t0)) s"
cd "$TMP/run"
env -u PYTHONPATH "$TMP/venv/bin/python" - "$TMP/venv" <<'PY'
import sys
from pathlib import Path

import gcpgp_opt
from gcpgp_opt import resources

venv = Path(sys.argv[1]).resolve()
assert venv in Path(gcpgp_opt.__file__).resolve().parents, f"gcpgp_opt imported from {gcpgp_opt.__file__}"
for p in (resources.config_path("gcpgp_opt.yaml"), resources.config_path("pgp.yaml"), resources.checkpoint_path("pgp")):
    assert p.is_file() and venv in p.resolve().parents, f"{p}: not installed"
print(f"check_install: gcpgp_opt and its data from {Path(gcpgp_opt.__file__).parent}")
PY
env -u PYTHONPATH PATH="$TMP/venv/bin:$PATH" gcpgp-opt demo --num-scenarios 1
# the README's Python snippet, run by the installed package
awk '/^```python$/{f=1; next} /^```$/{f=0} f' "$ROOT/README.md" > "$TMP/run/readme_snippet.py"
test -s "$TMP/run/readme_snippet.py"
env -u PYTHONPATH "$TMP/venv/bin/python" "$TMP/run/readme_snippet.py"
echo "check_install: README snippet ran"
echo "check_install: ok in $((SECONDS - t0)) s"
