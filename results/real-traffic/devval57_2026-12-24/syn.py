import sys, json, os
os.environ.setdefault("OMP_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor
name, seed, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
over = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
def one(i):
    import torch; torch.set_num_threads(1)
    from gcpgp_opt.scenarios.suite import load_suite
    from gcpgp_opt.benchmark.runner import run_planner_on_scenario
    from gcpgp_opt.sim.simulator import SimulationMode
    sc = load_suite("synthetic-intersections", n, seed)[i]
    r = run_planner_on_scenario(sc, "gcpgp-opt", SimulationMode("closed-loop-nonreactive"), planner_options=dict(over))
    return sc.scenario_id, dict(score=r.score, type=r.scenario_type, metrics=r.metrics)
from gcpgp_opt.scenarios.suite import load_suite as _ls
_ls("synthetic-intersections", n, seed)
with ProcessPoolExecutor(2) as ex:
    res = dict(ex.map(one, range(n)))
json.dump(res, open(f"/tmp/d13/res_{name}.json", "w"))
import statistics
print(name, len(res), round(100*statistics.mean(r["score"] for r in res.values()), 2))
