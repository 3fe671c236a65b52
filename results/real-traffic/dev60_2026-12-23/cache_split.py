import sys, pickle, os
from pathlib import Path
from gcpgp_opt.benchmark.runner import BenchmarkConfig, load_scenarios
split = sys.argv[1]
cfg = BenchmarkConfig(planners=("idm",), scenario_dir=["/work/shared/data/commonroad", "/work/shared/data/commonroad-highway"], split=split, num_scenarios=100000, seed=0)
scen, notes, ds = load_scenarios(cfg)
out = Path(f"/tmp/d13/{split}"); out.mkdir(exist_ok=True)
for s in scen:
    (out / f"{s.scenario_id}.bin").write_bytes(pickle.dumps(s))
print(len(scen))
