"""Mean score, mean / median TPI [m] and mean progress of runs. Usage: python tpi.py NAME [NAME ...]"""
import json, sys, statistics
for n in sys.argv[1:]:
    r = json.load(open(f"/tmp/d13/res_{n}.json"))
    t = [v["ex"]["tpi_m"] for v in r.values() if v.get("ex") and v["ex"].get("tpi_m") is not None]
    prog = statistics.mean(v["metrics"]["ego_progress_along_expert_route"] for v in r.values())
    print(f"{n:10s} n={len(r)} score={100*statistics.mean(v['score'] for v in r.values()):.2f} tpi mean={statistics.mean(t):.3f} median={statistics.median(t):.3f} progress={100*prog:.2f}%")
