"""Metric timing benchmark: ``python benchmarks/metric_timing.py [--iterations 150] [--agents 30] [--repeats 20]``.

Builds a synthetic history (``benchmark_history`` of ``tests/handbuilt.py``: hand-built two-lane map,
moving agents) and prints the median wall time [ms] of each stage and of the full closed- and open-loop scoring.
Map spatial indices are built once before timing (they are cached per map in real runs too).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gcpgp_opt.metrics.aggregate import (
    build_closed_loop_inputs,
    closed_loop_registry,
    score_closed_loop,
    score_open_loop,
)
from gcpgp_opt.metrics.planning import temporal_plan_instability


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(out))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=150)
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from handbuilt import benchmark_history

    hist = benchmark_history(args.iterations, args.agents)
    score_closed_loop(hist)  # warm the map's spatial indices
    inputs = build_closed_loop_inputs(hist)
    rows: list[tuple[str, float]] = [
        (
            "shared inputs (route objects, collisions, progress)",
            _median_ms(lambda: build_closed_loop_inputs(hist), args.repeats),
        )
    ]
    for spec in closed_loop_registry():
        rows.append((spec.name, _median_ms(functools.partial(spec.fn, inputs), args.repeats)))
    rows.append(("tpi", _median_ms(lambda: temporal_plan_instability(hist.trajectories, hist.dt), args.repeats)))
    rows.append(("score_closed_loop (total)", _median_ms(lambda: score_closed_loop(hist), args.repeats)))
    rows.append(("score_open_loop (total)", _median_ms(lambda: score_open_loop(hist), args.repeats)))
    print(f"{args.iterations} iterations, {args.agents} agents, median of {args.repeats} runs")
    for name, ms in rows:
        print(f"  {name:55s} {ms:8.2f} ms")
    res = score_closed_loop(hist)
    print(f"  CLS {res.score:.3f}  " + " ".join(f"{k}={v:.2f}" for k, v in res.metrics.items()))


if __name__ == "__main__":
    main()
