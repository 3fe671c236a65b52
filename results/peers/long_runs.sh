#!/usr/bin/env bash
# The peer runs that take hours on the 2 cores (issue #21), resumable: run from a worktree at the adapter's
# commit in the peers venv; a run stopped midway continues where it stopped with the same command (--resume
# runs only the missing scenarios). OUT_ROOT keeps the run folders outside the checkout.
#   PEERS_PY=/work/peers-venv/bin/python OUT_ROOT=/work/peer_runs bash results/peers/long_runs.sh
set -u
PY=${PEERS_PY:-/work/peers-venv/bin/python}
ROOT=${OUT_ROOT:?set OUT_ROOT}
C=$(git rev-parse --short HEAD)
run() {  # out-name, then benchmark arguments
  local out="$ROOT/$1"; shift
  local again=()
  [ -f "$out/run.json" ] && again=(--resume)
  PYTHONPATH=. "$PY" -m gcpgp_opt.cli benchmark "$@" --workers 2 --out "$out" --no-progress "${again[@]}"
}
SYN=(--suite synthetic-intersections --num-scenarios 100 --seed 12)
EVAL=(--scenario-dir ../shared/data/commonroad ../shared/data/commonroad-highway --split eval --num-scenarios 100 --seed 0)
run "s12_nr_cr-idm_$C" "${SYN[@]}" --mode closed-loop-nonreactive --planners cr-idm
run "eval_n100_reactive_cr-reactive_$C" "${EVAL[@]}" --mode closed-loop-reactive --planners cr-reactive
run "s12_r_cr-idm_$C" "${SYN[@]}" --mode closed-loop-reactive --planners cr-idm
run "s12_nr_cr-reactive_$C" "${SYN[@]}" --mode closed-loop-nonreactive --planners cr-reactive
run "s12_r_cr-reactive_$C" "${SYN[@]}" --mode closed-loop-reactive --planners cr-reactive
