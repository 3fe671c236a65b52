"""Object-forecast accuracy on the logs: ``python benchmarks/forecast_accuracy.py``.

Closed-loop scores hinge on single decisions and diverge chaotically, so a forecast change is first measured here,
where nothing feeds back: at every ``--stride``-th iteration of each scenario the forecast that a planner at the
expert's pose would make (:func:`gcpgp_opt.planners.forecast.step_forecast`, the planner's own configuration) is
compared with where each moving vehicle / bicycle actually is.

Printed per forecast variant, over (step, object) pairs whose object is still valid at the horizon:

* displacement error [m] at 1, 2 and 3 s (mean and p95), and the share of pairs off by more than 2 m at 2 s;
* **flicker**: for consecutive forecasts of the same object (0.1 s apart), how far the two predictions of the
  same absolute time 2 s after the first step lie apart (mean, p95 [m]): a forecast whose lane or turn choice
  flips between steps jumps by metres although the object barely moved.

Variants: ``constant_velocity``, the shipped lane-following forecast and any ``--set KEY=VALUE`` override of the
``forecast`` section of ``configs/gcpgp_opt.yaml`` (repeatable as ``--variant NAME:KEY=VALUE,KEY=VALUE``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from gcpgp_opt.opt.config import ForecastConfig, GCPGPOptConfig, load_opt_config
from gcpgp_opt.planners.forecast import EgoBox, ForecastMemory, ObjectForecast, step_forecast_tracked
from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.scenarios.suite import load_suite
from gcpgp_opt.types import AgentTracks, AgentType

HORIZONS_S = (1.0, 2.0, 3.0)
"""[s] horizons of the displacement errors."""
FLICKER_AT_S = 2.0
"""[s] look-ahead of the flicker comparison."""


def _history(sc: Scenario, iteration: int) -> AgentTracks:
    k = sc.num_history + iteration
    sl = slice(k - sc.num_history, k + 1)
    ag = sc.agents
    return AgentTracks(
        track_id=ag.track_id,
        agent_type=ag.agent_type,
        **{f: getattr(ag, f)[:, sl] for f in ("x", "y", "heading", "vx", "vy", "length", "width", "valid")},
    )


def scenario_forecasts(
    sc: Scenario, fc: ForecastConfig, mode: str, stride: int, times: np.ndarray
) -> list[tuple[int, ObjectForecast]]:
    """(iteration, forecast) at every ``stride``-th iteration (and the one after it, for flicker) of ``sc``."""
    out: list[tuple[int, ObjectForecast]] = []
    memory = ForecastMemory()
    settings = dataclasses.replace(fc.step_settings(), mode=mode)
    ego = sc.ego
    for i in range(sc.num_iterations):
        if i % stride not in (0, 1):
            continue
        k = sc.num_history + i
        hist = _history(sc, i)
        objects, memory = step_forecast_tracked(
            sc.map,
            (),
            hist,
            (),
            EgoBox(float(ego.x[k]), float(ego.y[k]), float(ego.heading[k]), sc.ego_params.length, sc.ego_params.width),
            times,
            set(),
            settings,
            memory=memory,
        )
        if i % stride in (0, 1):
            out.append((i, objects))
    return out


def evaluate(scenarios: Sequence[Scenario], fc: ForecastConfig, mode: str, stride: int) -> dict[str, float]:
    """Displacement errors and flicker of one forecast variant over ``scenarios`` (module docstring)."""
    dt = scenarios[0].dt if scenarios else 0.1
    times = np.round(np.arange(0.0, 4.0 + 1e-9, dt), 6)
    errs: dict[float, list[float]] = {h: [] for h in HORIZONS_S}
    jumps: list[float] = []
    j_flick = int(round(FLICKER_AT_S / dt))
    for sc in scenarios:
        ag = sc.agents
        row = {int(t): n for n, t in enumerate(ag.track_id)}
        movable = np.isin(ag.agent_type, (int(AgentType.VEHICLE), int(AgentType.BICYCLE)))
        fcs = scenario_forecasts(sc, fc, mode, stride, times)
        by_iter = dict(fcs)
        for i, f in fcs:
            if i % stride:
                continue
            k = sc.num_history + i
            for o in range(f.num_objects):
                n = row.get(int(f.track_id[o]))
                if n is None or f.is_static[o] or not movable[n] or f.speed[o] < 0.5:
                    continue
                for h in HORIZONS_S:
                    j = int(round(h / dt))
                    kk = k + j
                    if kk < ag.num_steps and ag.valid[n, kk]:
                        errs[h].append(float(np.hypot(f.x[o, j] - ag.x[n, kk], f.y[o, j] - ag.y[n, kk])))
            g = by_iter.get(i + 1)
            if g is None:
                continue
            pos = {int(t): o for o, t in enumerate(g.track_id)}
            for o in range(f.num_objects):
                n = row.get(int(f.track_id[o]))
                q = pos.get(int(f.track_id[o]))
                if n is None or q is None or f.is_static[o] or not movable[n] or f.speed[o] < 0.5:
                    continue
                dx = f.x[o, j_flick] - g.x[q, j_flick - 1]
                jumps.append(float(np.hypot(dx, f.y[o, j_flick] - g.y[q, j_flick - 1])))
    out: dict[str, float] = {}
    for h in HORIZONS_S:
        e = np.asarray(errs[h])
        out[f"ade_{h:.0f}s_m"] = float(e.mean()) if e.size else float("nan")
        out[f"p95_{h:.0f}s_m"] = float(np.percentile(e, 95)) if e.size else float("nan")
    e2 = np.asarray(errs[2.0])
    out["share_over_2m_at_2s"] = float(np.mean(e2 > 2.0)) if e2.size else float("nan")
    jp = np.asarray(jumps)
    out["flicker_mean_m"] = float(jp.mean()) if jp.size else float("nan")
    out["flicker_p95_m"] = float(np.percentile(jp, 95)) if jp.size else float("nan")
    out["flicker_over_1m"] = float(np.mean(jp > 1.0)) if jp.size else float("nan")
    out["pairs_2s"] = float(e2.size)
    return out


def _parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    name, _, body = text.partition(":")
    sets: dict[str, Any] = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        sets[key.strip()] = json.loads(value) if value.strip()[:1] in '-0123456789[{tf"n' else value.strip()
    return name, sets


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="synthetic-intersections")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--num-scenarios", type=int, default=20)
    ap.add_argument("--scenario-dir", nargs="+", default=None, help="CommonRoad files / directories instead of --suite")
    ap.add_argument("--split", default="dev", choices=("all", "dev", "eval"), help="with --scenario-dir")
    ap.add_argument("--stride", type=int, default=5, help="every N-th iteration is scored")
    ap.add_argument("--config", default=None, help="gcpgp-opt YAML (default: the shipped one)")
    ap.add_argument("--variant", action="append", default=[], help="NAME:KEY=VALUE,... of the forecast section")
    args = ap.parse_args(argv)
    cfg: GCPGPOptConfig = load_opt_config(args.config) if args.config else load_opt_config()
    if args.scenario_dir:
        from pathlib import Path

        from gcpgp_opt.benchmark.runner import BenchmarkConfig, load_scenarios

        bc = BenchmarkConfig(
            planners=("log-replay",),
            num_scenarios=args.num_scenarios,
            seed=args.seed,
            scenario_dir=tuple(Path(d) for d in args.scenario_dir),
            split=args.split,
            progress=False,
        )
        scenarios = load_scenarios(bc)[0]
    else:
        scenarios = load_suite(args.suite, args.num_scenarios, args.seed)
    variants: list[tuple[str, ForecastConfig, str]] = [
        ("constant_velocity", cfg.forecast, "constant_velocity"),
        ("shipped", cfg.forecast, cfg.forecast.mode),
    ]
    for v in args.variant:
        name, sets = _parse_variant(v)
        variants.append((name, dataclasses.replace(cfg.forecast, **sets), "lane_following"))
    source = f"{' '.join(args.scenario_dir)} ({args.split})" if args.scenario_dir else args.suite
    print(f"{source} seed {args.seed}, {len(scenarios)} scenarios, every {args.stride}th iteration")
    for name, fc, mode in variants:
        r = evaluate(scenarios, fc, mode, args.stride)
        print(
            f"{name:24s} ADE 1/2/3 s {r['ade_1s_m']:.3f} / {r['ade_2s_m']:.3f} / {r['ade_3s_m']:.3f} m"
            f"  p95 2 s {r['p95_2s_m']:.2f} m  >2 m at 2 s {100 * r['share_over_2m_at_2s']:.2f} %"
            f"  flicker mean / p95 {r['flicker_mean_m']:.3f} / {r['flicker_p95_m']:.2f} m"
            f"  >1 m {100 * r['flicker_over_1m']:.2f} %  (pairs {r['pairs_2s']:.0f})"
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
