#!/bin/bash
# usage: TREE=/tmp/wt_L queue.sh NAME JSON [NAME JSON ...]
cd /tmp/d13
while pgrep -f "var.py" >/dev/null; do sleep 10; done
while [ $# -ge 2 ]; do
  n=$1; j=$2; shift 2
  SPLIT=dev W=2 PYTHONPATH=${TREE:-/tmp/wt_L} ${PY:-python} var.py $n dev200.txt "$j" > log_$n.txt 2>&1
  tail -1 log_$n.txt >> queue.log
done
