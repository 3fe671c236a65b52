"""Which comfort signal leaves its bound, by how much and at which sample: gcpgp-opt closed loop non-reactive
(with overrides) and the recorded ego over the same window. Usage: PYTHONPATH=<tree> python comfort_probe.py
'{"dotted.key": value}' ID ... (reads /tmp/d13/dev/ID.bin)"""
import dataclasses, json, pickle, sys
from pathlib import Path
import numpy as np, torch
from gcpgp_opt.metrics.comfort import COMFORT_BOUNDS, comfort_signals
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate

torch.set_num_threads(1)
over = json.loads(sys.argv[1])
for sid in sys.argv[2:]:
    sc = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
    driven = simulate(sc, build_planner("gcpgp-opt", **over), SimulationMode.CLOSED_LOOP_NONREACTIVE).ego
    e, k = sc.ego, sc.num_history
    recorded = type(e)(**{f.name: getattr(e, f.name)[k : k + len(driven)] for f in dataclasses.fields(e)})
    for name, ego in (("gcpgp-opt", driven), ("recorded", recorded)):
        out = {}
        for key, v in comfort_signals(ego, sc.ego_params).items():
            lo, hi = COMFORT_BOUNDS[key]
            off = (v <= lo) | (v >= hi)
            if off.any():
                out[key] = (round(float(v.min()), 2), round(float(v.max()), 2), int(np.argmax(off)))
        print(sid, name, f"a0 {ego.acceleration[0]:+.2f} m/s^2, v0 {ego.velocity[0]:.2f} m/s;",
              "out of bounds (min, max, first sample):", out or "none")
