import sys, json, random, math
a = json.load(open(f"/tmp/d13/res_{sys.argv[1]}.json")); b = json.load(open(f"/tmp/d13/res_{sys.argv[2]}.json"))
ids = sorted(set(a) & set(b))
def cont(r):
    m = r["metrics"]; return 100*(m["ade"] + m["fde"] + 2*m["ahe"] + 2*m["fhe"]) / 6
def ci(d):
    rng = random.Random(0); bs = sorted(sum(rng.choice(d) for _ in d)/len(d) for _ in range(4000)); return bs[100], bs[-101]
for name, f in (("OLS", lambda r: 100*r["score"]), ("cont", cont), ("MR", lambda r: 100*r["metrics"]["miss_rate"]),
                ("ade_m", lambda r: r["ex"].get("ade_m", float("nan"))), ("fde_m", lambda r: r["ex"].get("fde_m", float("nan"))), ("tpi", lambda r: r["metrics"]["tpi_m"])):
    d = [f(b[i]) - f(a[i]) for i in ids]
    d = [x for x in d if math.isfinite(x)]
    if not d: continue
    lo, hi = ci(d)
    print(f"{name:6s} A={sum(f(a[i]) for i in ids)/len(ids):7.3f} B={sum(f(b[i]) for i in ids)/len(ids):7.3f} diff={sum(d)/len(d):+.3f} [{lo:+.3f},{hi:+.3f}]")
