"""CLS of several (run folder, planner) rows over their common scenarios, and the paired difference of the first
row minus each other row (x100, bootstrap 95 % CI, 5000 resamples, seed 0), plus each row's step-time median over its own run (``timings.json``).
Usage: python peers_table.py DIR:PLANNER DIR:PLANNER ...   (the first row is the reference)"""

import csv
import json
import sys
from pathlib import Path

import numpy as np


def scores(d: str, planner: str) -> dict[str, float]:
    with open(f"{d}/scenarios.csv") as fh:
        rows = csv.DictReader(fh)
        return {r["scenario_id"]: float(r["value"]) for r in rows if r["planner"] == planner and r["metric"] == "score"}


def step_ms(d: str, planner: str) -> str:
    """The planner's step-time median over its whole run (``timings.json``), or "-"."""
    path = Path(d) / "timings.json"
    if not path.exists():
        return "-"
    med = json.loads(path.read_text())["planners"].get(planner, {}).get("runtime_ms", {}).get("median")
    return f"{med:.1f}" if isinstance(med, (int, float)) else "-"


pairs = [a.rsplit(":", 1) for a in sys.argv[1:]]
table = {f"{p} ({Path(d).name})": scores(d, p) for d, p in pairs}
ids = sorted(set.intersection(*(set(v) for v in table.values())))
names = list(table)
ref = np.array([table[names[0]][i] for i in ids]) * 100
print(f"{len(ids)} common scenarios; reference row: {names[0]}")
print("| row | CLS | step median [ms] | reference - row [95 % CI] | W / L |")
print("|---|---|---|---|---|")
for (d, p), n in zip(pairs, names):
    x = np.array([table[n][i] for i in ids]) * 100
    diff = ref - x
    rng = np.random.default_rng(0)
    boot = diff[rng.integers(0, len(diff), (5000, len(diff)))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    cmp = "-" if n == names[0] else f"{diff.mean():+.2f} [{lo:+.2f}, {hi:+.2f}]"
    wl = "-" if n == names[0] else f"{(diff > 0).sum()} / {(diff < 0).sum()}"
    print(f"| {n} | {x.mean():.1f} | {step_ms(d, p)} | {cmp} | {wl} |")
