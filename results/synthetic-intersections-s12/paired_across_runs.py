"""Paired CLS difference of planner B in run DIR_B minus planner A in run DIR_A over their common scenarios
(x100, bootstrap 95 % CI, 5000 resamples, seed 0): for a planner that did not change between the two commits.
Usage: python paired_across_runs.py DIR_A PLANNER_A DIR_B PLANNER_B"""

import csv
import sys

import numpy as np


def scores(d: str, planner: str) -> dict[str, float]:
    with open(f"{d}/scenarios.csv") as fh:
        rows = csv.DictReader(fh)
        return {r["scenario_id"]: float(r["value"]) for r in rows if r["planner"] == planner and r["metric"] == "score"}


a, b = scores(sys.argv[1], sys.argv[2]), scores(sys.argv[3], sys.argv[4])
ids = sorted(set(a) & set(b))
d = np.array([b[i] - a[i] for i in ids]) * 100
rng = np.random.default_rng(0)
boot = d[rng.integers(0, len(d), (5000, len(d)))].mean(axis=1)
lo, hi = np.percentile(boot, [2.5, 97.5])
print(f"n={len(ids)} {sys.argv[4]}({sys.argv[3]}) - {sys.argv[2]}({sys.argv[1]}) = {d.mean():+.2f} [{lo:+.2f}, {hi:+.2f}] W{(d > 0).sum()} L{(d < 0).sum()}")
