"""Closed-loop iterations of the dev 200 egos (dev cache of ../dev60_2026-12-23/cache_split.py): min / median / max
and the share with at most 30 (3 s). Usage: PYTHONPATH=<tree> python windows.py ../dev200_2026-12-23/dev200.txt"""
import pickle
import sys

import numpy as np

ids = [line.strip() for line in open(sys.argv[1]) if line.strip()]
it = np.array([pickle.load(open(f"/tmp/d13/dev/{i}.bin", "rb")).num_iterations for i in ids])
print(f"{len(it)} egos: iterations min {it.min()} median {np.median(it):.0f} max {it.max()}, "
      f"share <= 30: {(it <= 30).mean():.3f}")
