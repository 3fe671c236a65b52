import sys, json, pickle, os
os.environ.setdefault("OMP_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
name, ids_file = sys.argv[1], sys.argv[2]
over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
planner = sys.argv[4] if len(sys.argv) > 4 else "gcpgp-opt"
mode = sys.argv[5] if len(sys.argv) > 5 else "closed-loop-nonreactive"
split = os.environ.get("SPLIT", "dev")
ids = [l.strip() for l in open(ids_file) if l.strip()]
def one(sid):
    import torch; torch.set_num_threads(1)
    from gcpgp_opt.benchmark.runner import run_planner_on_scenario
    from gcpgp_opt.sim.simulator import SimulationMode
    s = pickle.loads(Path(f"/tmp/d13/{split}/{sid}.bin").read_bytes())
    r = run_planner_on_scenario(s, planner, SimulationMode(mode), planner_options=dict(over))
    return sid, dict(score=r.score, type=r.scenario_type, failed=r.failed, failure=r.failure, metrics=r.metrics, viol=r.violations, fb=r.fallbacks, ex=r.extras, rt=sorted(r.runtimes_ms)[len(r.runtimes_ms)//2] if r.runtimes_ms else None)
with ProcessPoolExecutor(int(os.environ.get("W", "2"))) as ex:
    res = dict(ex.map(one, ids))
json.dump(res, open(f"/tmp/d13/res_{name}.json", "w"))
import statistics
print(name, len(res), round(100*statistics.mean(r["score"] for r in res.values()), 2))
