#!/usr/bin/env bash
# 2 workers vs 1 worker on the same small study, one after the other in one run (results/tuning/README.md).
# PARALLEL=dask (default) runs the trials on a Dask LocalCluster (--dask-scheduler local:N);
# PARALLEL=processes uses --workers N local processes instead.
set -euo pipefail
OUT=${1:-/tmp/tune-speedup}
rm -rf "$OUT"; mkdir -p "$OUT"
COMMON=(--scenario-dir ../shared/data/commonroad --split dev --num-scenarios 4 --trials 6 --max-iterations 30
        --validation 0 --pruner none --no-plots --no-progress)
for w in 1 2; do
  s=$(date +%s.%N)
  if [ "${PARALLEL:-dask}" = dask ]; then PAR=(--dask-scheduler "local:$w"); else PAR=(--workers "$w"); fi
  python -m gcpgp_opt.cli tune "${COMMON[@]}" "${PAR[@]}" --out "$OUT/w$w" > "$OUT/w$w.log" 2>&1
  e=$(date +%s.%N)
  echo "workers $w wall_s $(echo "$e - $s" | bc)" | tee -a "$OUT/wall.txt"
done
python - "$OUT" <<'PY'
import sys, optuna
from gcpgp_opt.tuning.study import open_storage
out = sys.argv[1]
span = {}
for w in (1, 2):
    st = optuna.load_study(study_name="gcpgp-opt-tune", storage=open_storage(f"sqlite:///{out}/w{w}/study.db", heartbeat=False))
    t = [x for x in st.trials if x.state.name == "COMPLETE"]
    span[w] = (max(x.datetime_complete for x in t) - min(x.datetime_start for x in t)).total_seconds()
    print(f"workers {w}: {len(t)} trials, first start -> last end {span[w]:.1f} s, best {st.best_value:.4f}")
print(f"speed-up 2 vs 1 workers (trial span): {span[1] / span[2]:.2f}")
PY
