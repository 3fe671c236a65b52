"""Mean per-type score difference (x100) of planner B in run DIR_B minus planner A in run DIR_A over their
common scenarios, with the count per type.
Usage: python per_type_paired.py DIR_A PLANNER_A DIR_B PLANNER_B"""

import collections
import csv
import statistics
import sys


def scores(d: str, planner: str) -> dict[str, tuple[float, str]]:
    with open(f"{d}/scenarios.csv") as fh:
        rows = csv.DictReader(fh)
        return {
            r["scenario_id"]: (float(r["value"]), r["scenario_type"])
            for r in rows
            if r["planner"] == planner and r["metric"] == "score"
        }


a, b = scores(sys.argv[1], sys.argv[2]), scores(sys.argv[3], sys.argv[4])
by_type: dict[str, list[float]] = collections.defaultdict(list)
for sid in sorted(set(a) & set(b)):
    by_type[b[sid][1]].append(100.0 * (b[sid][0] - a[sid][0]))
print(f"{sys.argv[4]} ({sys.argv[3]}) - {sys.argv[2]} ({sys.argv[1]}), mean per type:")
for t, d in sorted(by_type.items()):
    print(f"  {t:26s} n={len(d):3d} {statistics.mean(d):+.1f}")
