"""Paired TPI difference [m] of one planner between two benchmark runs (bootstrap 95 % CI, 5000 resamples, seed 0), from
each run's per-scenario TPI: ``tpi_m.json`` (planner -> scenario -> TPI, written from ``results.jsonl`` when a run is
committed) or its ``results.jsonl``. Usage: python tpi_runs.py RUN_A RUN_B [PLANNER]"""
import json, os, random, sys


def load(d, name):
    if os.path.exists(f"{d}/tpi_m.json"):
        return {k: v for k, v in json.load(open(f"{d}/tpi_m.json"))[name].items() if v is not None}
    out = {}
    for line in open(f"{d}/results.jsonl"):
        r = json.loads(line)
        for p in r["results"]:
            t = (p.get("extras") or {}).get("tpi_m")
            if p["planner"] == name and t is not None:
                out[r["scenario_id"]] = t
    return out


name = sys.argv[3] if len(sys.argv) > 3 else "gcpgp-opt"
a, b = load(sys.argv[1], name), load(sys.argv[2], name)
ids = sorted(set(a) & set(b))
d = [b[i] - a[i] for i in ids]
rng = random.Random(0)
bs = sorted(sum(rng.choice(d) for _ in d) / len(d) for _ in range(5000))
print(f"TPI n={len(ids)} A={sum(a[i] for i in ids)/len(ids):.3f} B={sum(b[i] for i in ids)/len(ids):.3f} "
      f"B-A={sum(d)/len(d):+.3f} m [{bs[125]:+.3f}, {bs[-126]:+.3f}]")
