# 60-trial study on 20 dev egos + 20 synthetic (seed 7), Dask local:2, killed once midway and resumed.
cd /work/tunewt
export PYTHONPATH=/work/tunewt
OUT=/tmp/d19/tune/run60
CMD="/work/main/.venv/bin/gcpgp-opt tune --out $OUT --scenario-dir ../shared/data/commonroad ../shared/data/commonroad-highway --split dev --num-scenarios 20 --suite synthetic-intersections --seed 7 --num-synthetic 20 --validation 20 --max-iterations 30 --chunk-size 5 --trials 60 --objectives cls_nr --sampler tpe --pruner median --sampler-seed 0 --dask-scheduler local:2 --no-progress"
echo "$CMD" > /tmp/d19/tune/cmd.txt
date +%s > /tmp/d19/tune/t_start
setsid bash -c "$CMD" > /tmp/d19/tune/part1.out 2> /tmp/d19/tune/part1.err &
PID=$!
echo $PID > /tmp/d19/tune/pid
# kill the whole session once 24 trials have finished (a crash midway)
while true; do
  sleep 20
  n=$(/work/main/.venv/bin/python - <<'PY'
import optuna, sys
try:
    st = optuna.storages.RDBStorage("sqlite:////tmp/d19/tune/run60/study.db", skip_table_creation=True, skip_compatibility_check=True)
    s = optuna.load_study(study_name="gcpgp-opt-tune", storage=st)
    print(sum(t.state.is_finished() for t in s.get_trials(deepcopy=False)))
except Exception:
    print(0)
PY
)
  echo "$(date +%T) finished=$n" >> /tmp/d19/tune/watch.log
  if [ "$n" -ge 24 ]; then kill -9 -- -$PID; break; fi
  if ! kill -0 $PID 2>/dev/null; then echo "ended early" >> /tmp/d19/tune/watch.log; break; fi
done
sleep 3
pgrep -f "distributed" >> /tmp/d19/tune/watch.log && echo "leftover dask processes" >> /tmp/d19/tune/watch.log
date +%s > /tmp/d19/tune/t_kill
bash -c "$CMD" > /tmp/d19/tune/part2.out 2> /tmp/d19/tune/part2.err
echo "rc=$?" >> /tmp/d19/tune/watch.log
date +%s > /tmp/d19/tune/t_end
