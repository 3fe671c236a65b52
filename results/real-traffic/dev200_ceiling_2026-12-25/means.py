"""Metric means [%] of dev 200 runs. Usage: python means.py RES.json [RES.json ...]"""
import json
import sys

for path in sys.argv[1:]:
    res = json.load(open(path))
    names = list(next(iter(res.values()))["metrics"])
    means = {m: 100 * sum(r["metrics"][m] for r in res.values()) / len(res) for m in names}
    print(path, " ".join(f"{m}={v:.2f}" for m, v in means.items()))
