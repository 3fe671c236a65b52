#!/usr/bin/env bash
# issue #18 cases, run from an empty scratch folder
R=${R:-$(cd "$(dirname "$0")/../.." && pwd)}; export PYTHONPATH=$R
V=${V:-/work/main/.venv}; G="nice -n 19 $V/bin/gcpgp-opt"
PY="nice -n 19 $V/bin/python"
S=${S:-/tmp/gcpgp-hostile}; rm -rf $S; mkdir -p $S; cd $S
B="benchmark --planners idm --num-scenarios 1 --max-iterations 10 --no-progress"
case_() { name=$1; shift; echo "=== $name"; echo "\$ $*"; "$@" > $name.out 2> $name.err; rc=$?; echo "rc=$rc"; echo "stderr ($(grep -c . $name.err) line(s)):"; cat $name.err; }
$G scenarios --suite synthetic-intersections --num 1 --out runs/scenes > /dev/null
# 1a
mkdir x && cp runs/scenes/si-s0-00000.npz x/mine.npz && sha256sum x/mine.npz > x.sha
case_ 1a $G $B --cache-dir x --out o1a; sha256sum -c x.sha; ls o1a 2>&1
# 1b
$G scenarios --suite synthetic-intersections --num 2 --out s2 > /dev/null; find s2 -type f | sort | xargs sha256sum > s2.sha
case_ 1b $G benchmark --planners idm --num-scenarios 3 --max-iterations 10 --no-progress --cache-dir s2 --out o1b; sha256sum -c --quiet s2.sha && echo "s2 untouched"
# 1c
( $G benchmark --planners idm --num-scenarios 2 --max-iterations 10 --no-progress --cache-dir c --out o1c-a > 1c-a.out 2> 1c-a.err; echo "run a rc=$?" ) &
( $G benchmark --planners idm --num-scenarios 3 --max-iterations 10 --no-progress --cache-dir c --out o1c-b > 1c-b.out 2> 1c-b.err; echo "run b rc=$?" ) &
wait; echo "=== 1c"; cat 1c-a.err 1c-b.err; ls c; grep -A1 "\"num\"" c/manifest.json | head -1
$G benchmark --planners idm --num-scenarios 3 --max-iterations 10 --no-progress --out o1c-ref > /dev/null 2>&1
cmp o1c-b/scenarios.csv o1c-ref/scenarios.csv && echo "run b scenarios.csv == an uncached run's"
grep -v si-s0-00002 o1c-ref/scenarios.csv | cmp - o1c-a/scenarios.csv && echo "run a scenarios.csv == an uncached run's (2 scenarios)"
