"""Paired TPI difference B - A [m] with a bootstrap 95 % CI (5000 resamples, seed 0). Usage: python tpipair.py A B"""
import json, sys, random
a = json.load(open(f"/tmp/d13/res_{sys.argv[1]}.json")); b = json.load(open(f"/tmp/d13/res_{sys.argv[2]}.json"))
ids = [i for i in sorted(set(a) & set(b)) if a[i]["ex"].get("tpi_m") is not None and b[i]["ex"].get("tpi_m") is not None]
d = [b[i]["ex"]["tpi_m"] - a[i]["ex"]["tpi_m"] for i in ids]
m = sum(d)/len(d); rng = random.Random(0)
bs = sorted(sum(rng.choice(d) for _ in d)/len(d) for _ in range(5000))
print(f"TPI n={len(ids)} A={sum(a[i]['ex']['tpi_m'] for i in ids)/len(ids):.3f} B={sum(b[i]['ex']['tpi_m'] for i in ids)/len(ids):.3f} B-A={m:+.3f} m [{bs[125]:+.3f},{bs[-126]:+.3f}]")
