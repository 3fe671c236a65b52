"""Per-ego ceiling of the dev 200 runs: the mean over egos of the best score any of the given runs reached, against
the baseline. Usage (from this folder): python ceiling.py BASELINE RUN [RUN ...] (paths to res_*.json)."""
import json
import statistics
import sys

base = json.load(open(sys.argv[1]))
runs = [json.load(open(p)) for p in sys.argv[2:]]
ids = sorted(i for i in base if all(i in r for r in runs))
best = [max([base[i]["score"]] + [r[i]["score"] for r in runs]) for i in ids]
print(f"n={len(ids)} baseline {100 * statistics.mean(base[i]['score'] for i in ids):.2f} "
      f"per-ego best of {len(runs) + 1} runs {100 * statistics.mean(best):.2f}")
