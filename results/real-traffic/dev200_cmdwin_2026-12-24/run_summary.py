"""Per run of this folder (res_NAME.json): mean CLS-NR, the metric means the README quotes, egos with any
executed-plan violation, the median of the egos' step-time medians; then the egos that fail comfort in each.
Usage (from this folder): python run_summary.py base winA winC [../../dev200_2026-12-23/res_pdm200.json ...]"""

import json
import statistics as st
import sys

METRICS = ("ego_is_comfortable", "ego_progress_along_expert_route", "time_to_collision_within_bound",
           "speed_limit_compliance")
for name in sys.argv[1:]:
    res = json.load(open(name if name.endswith(".json") else f"res_{name}.json"))
    means = {m: round(st.mean(r["metrics"][m] for r in res.values()), 4) for m in METRICS}
    viol = sum(sum(r["viol"].values()) > 0 for r in res.values())
    rts = [r["rt"] for r in res.values() if r.get("rt") is not None]
    rt = round(st.median(rts), 1) if rts else None
    uncomfortable = sorted(k for k, r in res.items() if r["metrics"]["ego_is_comfortable"] < 1)
    print(f"{name}: n={len(res)} CLS-NR {100 * st.mean(r['score'] for r in res.values()):.2f} {means} "
          f"violation egos {viol} step median {rt} ms")
    print(f"  uncomfortable ({len(uncomfortable)}): {' '.join(uncomfortable)}")
