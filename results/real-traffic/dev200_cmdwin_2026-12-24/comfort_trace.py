"""Where a closed-loop run breaks the comfort bounds: per signal, the sample indices and values outside
(nuPlan's filtered signals), plus the driven and the recorded driver's speed and acceleration (every 0.2 s).
Usage: PYTHONPATH=<worktree> python comfort_trace.py PLANNER '{"dotted.key": value}' SCENARIO_ID ...
(scene pickles: /tmp/d13/dev)"""

import json
import pickle
import sys
from pathlib import Path

import numpy as np
import torch

from gcpgp_opt.metrics.aggregate import score_closed_loop
from gcpgp_opt.metrics.comfort import COMFORT_BOUNDS, comfort_signals
from gcpgp_opt.planners.registry import build_planner
from gcpgp_opt.sim.simulator import SimulationMode, simulate

torch.set_num_threads(1)
planner, over = sys.argv[1], json.loads(sys.argv[2])
for sid in sys.argv[3:]:
    scene = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
    h = simulate(scene, build_planner(planner, **over), SimulationMode.CLOSED_LOOP_NONREACTIVE)
    print(sid, round(100 * score_closed_loop(h).score, 1))
    sig = comfort_signals(h.ego, scene.ego_params)
    for k, (lo, hi) in COMFORT_BOUNDS.items():
        bad = np.flatnonzero(~((sig[k] > lo) & (sig[k] < hi)))
        if bad.size:
            print(f"  {k}: samples {bad[:20].tolist()} values {np.round(sig[k][bad][:8], 2).tolist()}")
    print("  v", np.round(h.ego.velocity[:40:2], 2).tolist())
    print("  a", np.round(h.ego.acceleration[:40:2], 2).tolist())
    rec = slice(scene.num_history, scene.num_history + min(40, len(h.ego.velocity)), 2)
    print("  recorded v", np.round(scene.ego.velocity[rec], 2).tolist())
    print("  recorded a", np.round(scene.ego.acceleration[rec], 2).tolist())
