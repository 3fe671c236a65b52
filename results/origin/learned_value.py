"""What the learned proposer adds (issue #24): gcpgp-opt minus its rules-only ablation over the common scenarios of
two benchmark runs, overall and per scenario type (x100, bootstrap 95 % CI, 5000 resamples, seed 0), each
metric's mean for both, and where a log-replay run is given, the recorded driver beside them (the part of the
score a planner that imitates the recorded driver can reach).
Usage: python learned_value.py DIR_RULES PLANNER_RULES DIR_OPT PLANNER_OPT [DIR_LOG_REPLAY]"""

import csv
import sys
from collections import defaultdict

import numpy as np


def table(d: str, planner: str) -> tuple[dict[str, dict[str, float]], dict[str, str]]:
    vals: dict[str, dict[str, float]] = defaultdict(dict)
    types: dict[str, str] = {}
    with open(f"{d}/scenarios.csv") as fh:
        for r in csv.DictReader(fh):
            if r["planner"] == planner:
                vals[r["scenario_id"]][r["metric"]] = float(r["value"])
                types[r["scenario_id"]] = r["scenario_type"]
    return vals, types


def ci(d: np.ndarray) -> str:
    rng = np.random.default_rng(0)
    boot = d[rng.integers(0, len(d), (5000, len(d)))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return f"{d.mean():+6.2f} [{lo:+6.2f}, {hi:+6.2f}] W{(d > 0).sum():3d} L{(d < 0).sum():3d}"


rules, types = table(sys.argv[1], sys.argv[2])
opt, _ = table(sys.argv[3], sys.argv[4])
lr = table(sys.argv[5], "log-replay")[0] if len(sys.argv) > 5 else {}
ids = sorted(set(rules) & set(opt) & (set(lr) if lr else set(opt)))
print(f"{len(ids)} common scenarios; score x100: rules-only {100 * np.mean([rules[i]['score'] for i in ids]):.2f}, "
      f"gcpgp-opt {100 * np.mean([opt[i]['score'] for i in ids]):.2f}"
      + (f", log-replay {100 * np.mean([lr[i]['score'] for i in ids]):.2f}" if lr else ""))
d = np.array([opt[i]["score"] - rules[i]["score"] for i in ids]) * 100
print(f"gcpgp-opt - rules-only: {ci(d)}")
if lr:
    print(f"log-replay - rules-only: {ci(np.array([lr[i]['score'] - rules[i]['score'] for i in ids]) * 100)}")
    print(f"gcpgp-opt - log-replay: {ci(np.array([opt[i]['score'] - lr[i]['score'] for i in ids]) * 100)}")
print("\nby type                      n  gcpgp-opt - rules-only" + ("            log-replay - rules-only" if lr else ""))
for t in sorted(set(types[i] for i in ids)):
    sel = [i for i in ids if types[i] == t]
    row = f"{t:26s} {len(sel):3d}  {ci(np.array([opt[i]['score'] - rules[i]['score'] for i in sel]) * 100)}"
    if lr:
        row += f"  {ci(np.array([lr[i]['score'] - rules[i]['score'] for i in sel]) * 100)}"
    print(row)
metrics = [m for m in opt[ids[0]] if m != "score"]
print("\nmetric means          rules-only  gcpgp-opt" + ("  log-replay" if lr else ""))
for m in metrics:
    row = f"{m:34s} {np.mean([rules[i].get(m, np.nan) for i in ids]):.4f}  {np.mean([opt[i].get(m, np.nan) for i in ids]):.4f}"
    if lr:
        row += f"  {np.mean([lr[i].get(m, np.nan) for i in ids]):.4f}"
    print(row)
