#!/usr/bin/env bash
# Every case of issue #18 as a user would try it, in a scratch folder: bash results/hostile_inputs/run_all.sh
# (R: the checkout, default this one; V: its virtual environment, default /work/main/.venv; S: scratch folder,
# default /tmp/gcpgp-hostile, emptied first). Output: results/hostile_inputs/cases.txt.
R=$(cd "$(dirname "$0")/../.." && pwd); export R; export V=${V:-/work/main/.venv}; export S=${S:-/tmp/gcpgp-hostile}
H=$R/results/hostile_inputs
{
  echo "# $(date -u +%FT%TZ) at $(git -C "$R" rev-parse --short HEAD)$(git -C "$R" diff --quiet HEAD || echo '+changes'), uid $(id -u)"
  bash "$H/cases_1.sh"
  bash "$H/cases_2_3.sh"
  (cd "$S" && nice -n 19 "$V/bin/python" "$H/cases_4_5.py" 4 5)
  bash "$H/cases_6.sh"
  (cd "$R" && PYTHONPATH=$R nice -n 19 "$V/bin/python" "$H/gates.py")
  bash "$H/cases_extra.sh"
} 2>&1 | tee "$H/cases.txt"
