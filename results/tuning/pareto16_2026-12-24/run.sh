#!/usr/bin/env bash
# A two-objective study (CLS-NR up, TPI down) with the Pareto front and the knee pick (README.md in this folder).
set -euo pipefail
OUT=${1:?output folder}
/usr/bin/time -v gcpgp-opt tune --out "$OUT" --scenario-dir ../shared/data/commonroad ../shared/data/commonroad-highway \
    --split dev --num-scenarios 8 --suite synthetic-intersections --seed 7 --num-synthetic 8 --validation 8 \
    --max-iterations 40 --trials 16 --objectives cls_nr,tpi --sampler tpe --pruner none --sampler-seed 0 \
    --dask-scheduler local:2 --pick knee --no-progress
