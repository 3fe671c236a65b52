"""Failure counts, metric means and step times of one planner's run.
Usage: python peer_counts.py DIR PLANNER
Prints (from ``scenarios.csv`` and ``timings.json``): steps, per fallback counter the steps and egos it was non-zero in, each metric's mean over the
scenarios, and the step-time median / p95 [ms] from ``timings.json``."""

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

d, planner = sys.argv[1], sys.argv[2]
per = defaultdict(dict)
with open(f"{d}/scenarios.csv") as fh:
    for r in csv.DictReader(fh):
        if r["planner"] == planner:
            per[r["metric"]][r["scenario_id"]] = float(r["value"])
t = json.loads(Path(d, "timings.json").read_text())
print(f"{len(per['score'])} scenarios, {t['planners'][planner]['num_steps']} steps")
for m in sorted(k for k in per if k.startswith("fallback.")):
    v = per[m]
    print(f"{m}: {sum(v.values()):.0f} steps in {sum(x > 0 for x in v.values())} scenarios")
for m in sorted(k for k in per if not k.startswith("fallback.")):
    v = per[m]
    print(f"mean {m}: {sum(v.values()) / len(v):.3f}")
rt = t["planners"][planner]["runtime_ms"]
print(f"step median {rt['median']:.1f} ms, p95 {rt['p95']:.1f} ms; wall {t['wall_time_s']:.0f} s")
