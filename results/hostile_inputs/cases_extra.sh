#!/usr/bin/env bash
# The Deliver checks not in the numbered cases: planner names, a finished run without --overwrite, --resume of nothing.
R=${R:-$(cd "$(dirname "$0")/../.." && pwd)}; export PYTHONPATH=$R
V=${V:-/work/main/.venv}; G="nice -n 19 $V/bin/gcpgp-opt"
S=${S:-/tmp/gcpgp-hostile}; cd $S
case_() { name=$1; shift; echo "=== $name"; echo "\$ $*"; "$@" > $name.out 2> $name.err; rc=$?; echo "rc=$rc"; echo "stderr ($(grep -c . $name.err) line(s)):"; cat $name.err; }
B="benchmark --planners idm --num-scenarios 1 --max-iterations 10 --no-progress"
case_ x-names $G benchmark --planners idm,nope --num-scenarios 1 --max-iterations 10 --no-progress --out o-names; ls -d o-names 2>&1
find prev -type f | sort | xargs sha256sum > prev2.sha
case_ x-finished $G $B --out prev; sha256sum -c --quiet prev2.sha && echo "prev/ untouched"
case_ x-resume-nothing $G $B --out o-new --resume; ls -d o-new 2>&1
