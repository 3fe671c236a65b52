"""Plan hashes: a SHA-256 per (planner, scenario, mode) over the rounded executed trajectories.

A behaviour-preserving change (a refactor, removing an option that the shipped config leaves off) keeps every
hash; compare two runs with ``--compare``::

    python benchmarks/plan_hashes.py --out /tmp/plan_hashes_before.json
    python benchmarks/plan_hashes.py --compare /tmp/plan_hashes_before.json

Scenarios: the first ``--num-synthetic`` of the embedded ``synthetic-diverse`` suite (seed ``--seed``) and the
first recorded ego of one scene from ``../shared/data/commonroad`` and one from
``../shared/data/commonroad-highway`` (a missing folder is skipped with a message). Modes: closed loop
non-reactive and open loop, ``--max-iterations`` steps each. Per run the hash covers the driven ego states
(closed loop) and every planned trajectory, rounded to ``--decimals``; ``report`` is a second hash over the
planner's step reports: the fallback and violation counters, the selected kind and score, the number of candidates.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
REAL = ("commonroad/NGSIM_Peachtree_2.xml", "commonroad-highway/NGSIM_US101_0.xml")
PLANNERS = ("gcpgp-opt", "pdm-closed", "idm", "gcpgp")
_EGO = ("x", "y", "heading", "velocity", "acceleration")
_TRAJ = ("time_s", "x", "y", "heading", "velocity", "acceleration")
# step-report keys in the report hash: the counters the benchmark sums and the selection (no timings)
_REPORT = ("fallback.", "violations.", "selected.kind", "selected.score", "num_candidates")


def _scenarios(num_synthetic: int, seed: int, data: Path) -> list[Any]:
    from gcpgp_opt.scenarios.commonroad import load_commonroad_scenarios
    from gcpgp_opt.scenarios.suite import generate_scenario

    out = [generate_scenario("synthetic-diverse", seed, i) for i in range(num_synthetic)]
    for name in REAL:
        path = data / name
        if not path.exists():
            print(f"plan_hashes: {path} not found: skipped", file=sys.stderr)
            continue
        scenarios, _ = load_commonroad_scenarios(path, max_per_file=1, seed=seed)
        out.extend(scenarios[:1])
    return out


def _digest(arrays: list[np.ndarray], decimals: int) -> str:
    h = hashlib.sha256()
    for a in arrays:
        r = np.round(np.asarray(a, np.float64), decimals) + 0.0  # (+ 0.0: -0.0 and 0.0 hash alike)
        h.update(str(r.shape).encode())
        h.update(np.ascontiguousarray(r).tobytes())
    return h.hexdigest()


def _run(scenario: Any, planner_name: str, mode: Any, max_iterations: int, decimals: int) -> dict[str, Any]:
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate

    planner = build_planner(planner_name)
    t0 = time.perf_counter()
    history = simulate(scenario, planner, mode, max_iterations=max_iterations)
    arrays: list[np.ndarray] = []
    if mode != SimulationMode.OPEN_LOOP:
        arrays += [getattr(history.ego, f) for f in _EGO]
    for traj in history.trajectories:
        arrays += [getattr(traj, f) for f in _TRAJ]
    reports = [{k: v for k, v in sorted(r.items()) if k.startswith(_REPORT)} for r in history.step_reports]
    report = hashlib.sha256(json.dumps(reports, sort_keys=True).encode()).hexdigest()
    return {
        "plan": _digest(arrays, decimals),
        "report": report,
        "iterations": history.num_iterations,
        "failures": len(history.failures),
        "error": history.error,
        "seconds": round(time.perf_counter() - t0, 2),
    }


def compute(
    planners: list[str], num_synthetic: int, seed: int, max_iterations: int, decimals: int, data: Path
) -> dict[str, Any]:
    from gcpgp_opt.sim.history import SimulationMode

    modes = (SimulationMode.CLOSED_LOOP_NONREACTIVE, SimulationMode.OPEN_LOOP)
    hashes: dict[str, Any] = {}
    for sc in _scenarios(num_synthetic, seed, data):
        for mode in modes:
            for name in planners:
                key = f"{name}|{sc.scenario_id}|{mode.value}"
                hashes[key] = _run(sc, name, mode, max_iterations, decimals)
                print(f"{key}: {hashes[key]['plan'][:16]} ({hashes[key]['seconds']} s)", flush=True)
    return {
        "settings": {
            "num_synthetic": num_synthetic,
            "seed": seed,
            "max_iterations": max_iterations,
            "decimals": decimals,
        },
        "hashes": hashes,
    }


def compare(old: dict[str, Any], new: dict[str, Any]) -> int:
    """Prints one line per differing run of ``new`` and a summary; returns the number of differences."""
    diff = 0
    for key in sorted(new["hashes"]):
        a, b = old["hashes"].get(key), new["hashes"].get(key)
        for field in ("plan", "report"):
            if a is None or b is None or a[field] != b[field]:
                diff += 1
                print(f"DIFFERENT {field}: {key}")
    n = len(new["hashes"])
    print(f"{n} runs ({2 * n} hashes): {'all identical' if diff == 0 else f'{diff} different'}")
    return diff


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--planners", default=",".join(PLANNERS))
    p.add_argument("--num-synthetic", type=int, default=6)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iterations", type=int, default=40)
    p.add_argument("--decimals", type=int, default=6)
    p.add_argument("--data", type=Path, default=DATA, help=f"shared data folder (default {DATA})")
    p.add_argument("--out", type=Path, default=None, help="write the JSON here")
    p.add_argument(
        "--compare", type=Path, default=None, help="a previous JSON (a superset of the runs): exit 1 if a hash differs"
    )
    args = p.parse_args(argv)
    planners = [s for s in args.planners.split(",") if s]
    result = compute(planners, args.num_synthetic, args.seed, args.max_iterations, args.decimals, args.data)
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    if args.compare is not None:
        old = json.loads(args.compare.read_text())
        if old["settings"] != result["settings"]:
            print(f"settings differ: {old['settings']} vs {result['settings']}")
            return 1
        return 1 if compare(old, result) else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
