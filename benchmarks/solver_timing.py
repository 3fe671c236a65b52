"""Warm-start timing of the solver stages: ``python benchmarks/solver_timing.py`` (prints median / p95 ms per stage).

Includes the CasADi kinematic-bicycle refinement (IPOPT, N = 40, warm-started).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def _time(fn: Callable[[int], object], n: int = 200, warmup: int = 5) -> tuple[float, float]:
    for i in range(warmup):
        fn(i)
    ts = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts)), float(np.percentile(ts, 95))


def main() -> None:
    """Run every stage on a small fixed scenario, with per-cycle perturbations of the initial state."""
    from solvers.path_qp import PathQP, PathQPProblem
    from solvers.reference_path import ReferencePath
    from solvers.ruckig_profile import RuckigProfiler
    from solvers.speed_qp import SpeedQP, SpeedQPProblem, st_upper_bound

    rng = np.random.default_rng(0)
    # 1. path QP, 41 knots at 1 m
    n, ds = 41, 1.0
    s = ds * np.arange(n)
    hi = np.where((s > 10) & (s < 20), -0.5, 1.5)
    path = PathQP(n, ds)
    l0 = rng.uniform(-0.2, 0.2, 1000)

    def path_step(i: int) -> object:
        prob = PathQPProblem(ds, np.full(n, -1.5), hi, np.full(n, 0.01), np.zeros(n), init=(float(l0[i]), 0, 0))
        return path.solve(prob)

    # 2. speed QP, 81 knots at 0.1 s, lead vehicle
    speed = SpeedQP()
    t = speed.t
    v0s = rng.uniform(9.5, 10.5, 1000)

    def speed_step(i: int) -> object:
        prob = SpeedQPProblem(
            np.full(81, 15.0),
            st_upper_bound(t, 40.0, 5.0),
            np.full(81, -np.inf),
            12.0 * t,
            np.full(81, 12.0),
            init=(0.0, float(v0s[i]), 0.0),
        )
        return speed.solve(prob)

    # 3. ruckig profile (cruise and stop), 81 samples
    prof = RuckigProfiler()

    def ruckig_step(i: int) -> object:
        return prof.cruise(float(v0s[i]), 0.3, 14.0) if i % 2 else prof.stop_at(float(v0s[i]), 0.0, 40.0)

    # 4. Frenet projection of 32 candidates x 80 points
    th = np.linspace(0, np.pi / 2, 40)
    ref = ReferencePath.from_polyline(np.column_stack([50 * np.sin(th), 50 * (1 - np.cos(th))]))
    pts = rng.uniform(0, 50, (32 * 80, 2))

    # 5. CasADi bicycle refinement, N = 40, warm-started, circle reference with a perturbed start
    from solvers.casadi_refine import BicycleRefiner

    refiner = BicycleRefiner(horizon=40)
    tk = np.arange(41) * 0.1
    ang = 8.0 * tk / 30.0
    circle = (30 * np.sin(ang), 30 * (1 - np.cos(ang)), ang, np.full(41, 8.0))

    def casadi_step(i: int) -> object:
        return refiner.solve([0.0, float(l0[i]), 0.0, 8.0, 0.0, 0.0], *circle)

    stages = {
        "path QP (41 knots, warm)": path_step,
        "speed QP (81 knots, warm)": speed_step,
        "ruckig profile (81 samples)": ruckig_step,
        "Frenet projection (2560 pts)": lambda i: ref.project(pts),
        "CasADi refine (N=40, warm)": casadi_step,
    }
    print(f"{'stage':32s} {'median ms':>10s} {'p95 ms':>8s}")
    for name, fn in stages.items():
        med, p95 = _time(fn)
        print(f"{name:32s} {med:10.3f} {p95:8.3f}")


if __name__ == "__main__":
    main()
