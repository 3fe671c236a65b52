#!/usr/bin/env bash
R=${R:-$(cd "$(dirname "$0")/../.." && pwd)}; export PYTHONPATH=$R
V=${V:-/work/main/.venv}; G="nice -n 19 $V/bin/gcpgp-opt"
PY="nice -n 19 $V/bin/python"
S=${S:-/tmp/gcpgp-hostile}; cd $S
case_() { name=$1; shift; echo "=== $name"; echo "\$ $*"; "$@" > $name.out 2> $name.err; rc=$?; echo "rc=$rc"; echo "stderr ($(grep -c . $name.err) line(s)):"; cat $name.err; }
B="benchmark --planners gcpgp-opt --num-scenarios 1 --max-iterations 10 --no-progress"
# a previous good run whose files must survive
$G $B --out prev > /dev/null 2>&1; echo "prev rc=$?"; find prev -type f | sort | xargs sha256sum > prev.sha
printf 'no_such_section:\n  x: 1\n' > unknown.yaml
printf 'predictor:\n  max_modes: six\n' > wrongtype.yaml
printf 'predictor:\n  probability_floor: .inf\n' > inf.yaml
printf 'predictor:\n  variant: \xff\xfe gcpgp\n' > latin1.yaml
for c in unknown wrongtype inf latin1; do case_ 2-$c $G $B --overwrite --planner-config gcpgp-opt=$c.yaml --out prev; done
case_ 2-idm $G benchmark --planners idm --num-scenarios 1 --max-iterations 10 --no-progress --overwrite --planner-config idm=$R/configs/gcpgp_opt.yaml --out prev
case_ 2-pgp $G $B --overwrite --planner-config gcpgp-opt=$R/configs/pgp.yaml --out prev
sha256sum -c --quiet prev.sha && echo "prev/ untouched (summary.json, scenarios.csv, results.jsonl, run.json)"
# 3 checkpoints
printf '\x00garbage%.0s' {1..100} > corrupt.pt
$PY -c "import torch; torch.save({'format': 'something-else'}, 'other.pt')"
for k in nope corrupt other; do printf "predictor:\n  checkpoint: $S/$k.pt\n" > ck-$k.yaml; case_ 3-$k $G $B --planner-config gcpgp-opt=ck-$k.yaml --out o3-$k; ls -d o3-$k 2>/dev/null; done
case_ 3-fallback $G $B --planner-config gcpgp-opt=ck-nope.yaml --allow-predictor-fallback --out o3-fb
grep -i "rule-based\|gcpgp-opt \*" 3-fallback.out | head -5
$V/bin/python -c "import json; d=json.load(open('o3-fb/summary.json')); b=d['planners']['gcpgp-opt']; print('notes', d['notes']); print('fallbacks', {k:v for k,v in b['fallbacks'].items() if 'predictor' in k})"
