"""k-means and Ward ranking alone on the samples of the trained checkpoint: 12 forwards (4 scenarios of
synthetic-diverse seed 0, iterations 0 / 40 / 80, gcpgp planner features, K = 1000), each clustered 3 times, one
thread; prints the medians. Usage from the repository root of the tree to time:
PYTHONPATH=. python results/speed/kmeans_timing.py"""
import time

import numpy as np
import torch

import benchmarks.model_timing as mt
from gcpgp_opt.predict.clustering import batched_kmeans, ward_ranks
from gcpgp_opt.predict.planners import PGPPlanner
from gcpgp_opt.scenarios.suite import load_suite

torch.set_num_threads(1)
model, fcfg = mt._load_model(None)
feats = []
for sc in load_suite("synthetic-diverse", 4, 0):
    pl = PGPPlanner(model, fcfg, name="gcpgp", route_conditioning="hard", seed=0)
    pl.initialize(mt.PlannerInitialization(sc.map, sc.route, sc.mission_goal, sc.ego_params, sc.dt))
    for it in (0, 40, 80):
        b = pl._features(mt.planner_input(sc, it))
        with torch.inference_mode():
            out = model(b, generator=torch.Generator().manual_seed(0), route_conditioning="hard", return_samples=True)
        feats.append(out.samples[:, :, :: model.config.cluster_time_stride].reshape(1, 1000, -1).clone())
tk, tw, its = [], [], []
for f in feats:
    for _ in range(3):
        t0 = time.perf_counter()
        km = batched_kmeans(f, 10, torch.Generator().manual_seed(0))
        t1 = time.perf_counter()
        ward_ranks(km.centroids, km.counts)
        tk.append(t1 - t0)
        tw.append(time.perf_counter() - t1)
        its.append(km.iterations)
print(f"k-means median {1e3 * np.median(tk):.2f} ms, Ward {1e3 * np.median(tw):.2f} ms, "
      f"Lloyd iterations median {np.median(its):.1f} (max {max(its)}), {len(feats)} forwards")
