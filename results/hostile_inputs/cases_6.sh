#!/usr/bin/env bash
R=${R:-$(cd "$(dirname "$0")/../.." && pwd)}; export PYTHONPATH=$R
V=${V:-/work/main/.venv}; G="nice -n 19 $V/bin/gcpgp-opt"
PY="nice -n 19 $V/bin/python"
S=${S:-/tmp/gcpgp-hostile}; cd $S
case_() { name=$1; shift; echo "=== $name"; echo "\$ $*"; "$@" > $name.out 2> $name.err; rc=$?; echo "rc=$rc"; echo "stderr ($(grep -c . $name.err) line(s)):"; cat $name.err; }
case_ 6-num $G benchmark --planners idm --num-scenarios 1000000000 --max-iterations 10 --no-progress --out o6n
for i in 2 3; do case_ 6-iter$i $G benchmark --planners idm --num-scenarios 1 --max-iterations $i --no-progress --out o6i$i; done
ls -d o6n o6i2 o6i3 2>&1 | head -3
$PY - <<'PY'
import numpy as np, zipfile
from gcpgp_opt.scenarios.io import MAX_MEMBER_BYTES, load_scenario
n = MAX_MEMBER_BYTES // 8 + 1024
with zipfile.ZipFile("bomb.npz", "w", compression=zipfile.ZIP_DEFLATED) as zf, zf.open("ego.x.npy", "w", force_zip64=True) as fh:
    np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
    left, chunk = n * 8, bytes(1 << 20)
    while left > 0:
        fh.write(chunk[: min(left, len(chunk))]); left -= len(chunk)
sc = load_scenario("runs/scenes/si-s0-00000.npz")
with np.load("runs/scenes/si-s0-00000.npz") as z:
    arrays = {k: z[k] for k in z.files}
t = arrays["ego.time_s"].copy(); t[5], t[6] = t[6], t[5]; arrays["ego.time_s"] = t
np.savez_compressed("backwards.npz", **arrays)
import os; print("bomb.npz", os.path.getsize("bomb.npz"), "bytes; member limit", MAX_MEMBER_BYTES)
PY
case_ 6-npz-bomb /usr/bin/time -f "maxrss %M kB" $G render bomb.npz --out bomb.png
case_ 6-time $G render backwards.npz --out backwards.png
ls bomb.png backwards.png 2>&1
mkdir -p cr && cp ${CR:-$R/../shared/data/commonroad}/NGSIM_Peachtree_2.xml cr/ && printf '<commonRoad><lanelet' > cr/broken.xml
case_ 6-cr $G benchmark --planners idm --scenario-dir cr --num-scenarios 1 --max-iterations 10 --no-progress --out o6cr
grep -i "broken" 6-cr.out | head -3
$V/bin/python -c "import json; d=json.load(open('o6cr/summary.json')); print([n for n in d['notes'] if 'broken' in n]); print(d.get('dataset', {}).get('files_failed'))"
case_ 6-cr-strict $G benchmark --planners idm --scenario-dir cr --num-scenarios 1 --max-iterations 10 --no-progress --strict --out o6crs
ls -d o6crs 2>&1
