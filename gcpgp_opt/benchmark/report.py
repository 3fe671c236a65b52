"""Benchmark outputs: ``summary.json``, ``timings.json``, ``scenarios.csv``, the printed table, GIF renders.

The file layouts are specified in ``docs/results_schema.md``. ``summary.json`` is deterministic for a given
request except its ``runtime_ms`` blocks (wall clock); :func:`deterministic_view` strips them for comparisons.
Every other wall-clock number lives in ``timings.json``.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcpgp_opt.benchmark.compare import comparisons_block, format_difference, verdict
from gcpgp_opt.benchmark.compare import json_safe as _json_safe
from gcpgp_opt.benchmark.results import BenchmarkRun, ScenarioResult, finite_mean
from gcpgp_opt.sim.history import SimulationHistory, SimulationMode

CLOSED_LOOP_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("no_at_fault_collisions", "Coll", 100.0),
    ("drivable_area_compliance", "Driv", 100.0),
    ("driving_direction_compliance", "Dir", 100.0),
    ("ego_is_making_progress", "Mak", 100.0),
    ("ego_progress_along_expert_route", "Prog", 100.0),
    ("time_to_collision_within_bound", "TTC", 100.0),
    ("speed_limit_compliance", "Speed", 100.0),
    ("ego_is_comfortable", "Comf", 100.0),
)
"""(metric key, column title, display scale): nuPlan reports scores x 100."""

OPEN_LOOP_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("ade", "ADE", 100.0),
    ("fde", "FDE", 100.0),
    ("ahe", "AHE", 100.0),
    ("fhe", "FHE", 100.0),
    ("miss_rate", "MR", 100.0),
    ("ade_8s", "ADE8s[m]", 1.0),
    ("fde_8s", "FDE8s[m]", 1.0),
    ("mr_8s", "MR8s[%]", 100.0),
    ("tpi_m", "TPI[m]", 1.0),
)

RUNTIME_KEY = "runtime_ms"

ORIGIN_NAMES = ("learned", "rule_based", "emergency")
"""Plan origins of the ``origin.*`` step counters (gcpgp-opt's :data:`~gcpgp_opt.opt.report.ORIGINS`)."""


def _metric_keys(mode: SimulationMode) -> tuple[str, ...]:
    from gcpgp_opt.metrics.aggregate import CLOSED_LOOP_KEYS, OPEN_LOOP_KEYS

    return tuple(OPEN_LOOP_KEYS if mode == SimulationMode.OPEN_LOOP else CLOSED_LOOP_KEYS)


def _percentiles(values: Sequence[float]) -> dict[str, float]:
    arr = np.asarray(values, np.float64)
    arr = arr[np.isfinite(arr)]
    if not arr.size:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(arr)), "p95": float(np.percentile(arr, 95))}


def _by_planner(run: BenchmarkRun) -> dict[str, list[ScenarioResult]]:
    out: dict[str, list[ScenarioResult]] = {p: [] for p in run.config.planners}
    for r in run.results:
        out[r.planner].append(r)
    return out


def _by_type(rows: Sequence[ScenarioResult], keys: Sequence[str]) -> dict[str, Any]:
    """{scenario_type: {"score", "num_scenarios", "metrics"}} of one planner's rows, sorted by type name."""
    groups: dict[str, list[ScenarioResult]] = {}
    for r in rows:
        groups.setdefault(r.scenario_type, []).append(r)
    return {
        t: {
            "score": float(np.mean([r.score for r in g])),
            "num_scenarios": len(g),
            "metrics": {k: finite_mean(r.metrics.get(k, float("nan")) for r in g) for k in keys},
        }
        for t, g in sorted(groups.items())
    }


def origin_shares(counters: Mapping[str, float]) -> dict[str, float] | None:
    """``{"steps": N, "learned": share, "rule_based": share, "emergency": share}`` of summed ``origin.*`` step
    counters (shares of the N steps that report an origin); None when there are none (planners without
    origins)."""
    counts = {o: float(counters.get(f"origin.{o}", 0.0)) for o in ORIGIN_NAMES}
    steps = sum(counts.values())
    if steps <= 0:
        return None
    return {"steps": steps, **{o: c / steps for o, c in counts.items()}}


def summarize(run: BenchmarkRun) -> tuple[dict[str, Any], dict[str, Any]]:
    """(summary, timings) documents of a run (``docs/results_schema.md``)."""
    cfg = run.config
    keys = _metric_keys(cfg.mode)
    num = len({r.index for r in run.results})
    planners: dict[str, Any] = {}
    timings_pl: dict[str, Any] = {}
    errors: list[dict[str, str]] = []
    by_planner = _by_planner(run)
    for name, rows in by_planner.items():
        runtimes = [v for r in rows for v in r.runtimes_ms]
        fallbacks: dict[str, float] = {}
        violations: dict[str, float] = {}
        origins: dict[str, float] = {}
        stages: dict[str, list[float]] = {}
        for r in rows:
            for k, v in r.fallbacks.items():
                fallbacks[k] = fallbacks.get(k, 0.0) + v
            for k, v in r.violations.items():
                violations[k] = violations.get(k, 0.0) + v
            for k, v in r.origins.items():
                origins[k] = origins.get(k, 0.0) + v
            for k, vals in r.stage_ms.items():
                stages.setdefault(k, []).extend(vals)
            if r.failed:
                errors.append({"planner": name, "scenario_id": r.scenario_id, "reason": r.failure or "failed"})
        planners[name] = {
            "score": float(np.mean([r.score for r in rows])) if rows else float("nan"),
            "metrics": {k: finite_mean(r.metrics.get(k, float("nan")) for r in rows) for k in keys},
            RUNTIME_KEY: _percentiles(runtimes),
            "failures": int(sum(r.failed for r in rows)),
            "simulation_errors": int(sum(r.error is not None for r in rows)),
            "fallbacks": dict(sorted(fallbacks.items())),
            "violations": dict(sorted(violations.items())),
            "origins": origin_shares(origins),
            "extras": {
                k: finite_mean(r.extras.get(k, float("nan")) for r in rows)
                for k in sorted({k for r in rows for k in r.extras})
            },
            "by_type": _by_type(rows, keys),
            "notes": list(run.planner_notes.get(name, [])),
        }
        timings_pl[name] = {
            RUNTIME_KEY: _percentiles(runtimes),
            "stage_ms": {k: _percentiles(v)["median"] for k, v in sorted(stages.items())},
            "metrics_ms_per_scenario": _percentiles([r.metrics_ms for r in rows]),
            "simulate_s_per_scenario": _percentiles([r.simulate_s for r in rows]),
            "num_steps": len(runtimes),
        }
    summary = {
        "suite": cfg.suite_name,
        "mode": cfg.mode.value,
        "partial": bool(run.partial),
        "num_scenarios": num,
        "seed": cfg.seed,
        "planners": planners,
        "requested_scenarios": cfg.num_scenarios,
        "max_iterations": cfg.max_iterations,
        "planner_options": {k: {o: str(v) for o, v in sorted(opts.items())} for k, opts in cfg.planner_options.items()},
        "scenario_ids": [r.scenario_id for r in run.results if r.planner == cfg.planners[0]],
        "errors": errors,
        "notes": list(run.notes),
        "dataset": dict(run.dataset),
    }
    if len(by_planner) >= 2 and num > 0:
        # results are sorted by scenario index: every planner's scores are in the same scenario order
        summary["comparisons"] = comparisons_block(
            {name: [r.score for r in sorted(rows, key=lambda r: r.index)] for name, rows in by_planner.items()}
        )
    all_metrics_ms = [r.metrics_ms for r in run.results if r.error is None]
    timings = {
        "wall_time_s": run.wall_time_s,
        "load_time_s": run.load_time_s,
        "workers": cfg.workers,
        "dask_scheduler": cfg.dask_scheduler,
        "metrics_ms_per_scenario": _percentiles(all_metrics_ms),
        "planners": timings_pl,
    }
    return summary, timings


def deterministic_view(summary: Mapping[str, Any]) -> dict[str, Any]:
    """``summary`` without its wall-clock blocks (``planners.*.runtime_ms``): equal across identical runs."""
    out = json.loads(json.dumps(_json_safe(summary)))
    for block in out.get("planners", {}).values():
        block.pop(RUNTIME_KEY, None)
    return out


def _write_json(path: Path, doc: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_json_safe(doc), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)


def write_outputs(run: BenchmarkRun, out_dir: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Write ``summary.json``, ``timings.json`` and ``scenarios.csv`` into ``out_dir``; returns the documents."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary, timings = summarize(run)
    _write_json(out / "summary.json", summary)
    _write_json(out / "timings.json", timings)
    keys = _metric_keys(run.config.mode)
    tmp = out / "scenarios.csv.tmp"
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["planner", "scenario_id", "scenario_type", "metric", "value"])
        for r in run.results:
            w.writerow([r.planner, r.scenario_id, r.scenario_type, "score", repr(float(r.score))])
            for k in keys:
                v = float(r.metrics.get(k, float("nan")))
                w.writerow([r.planner, r.scenario_id, r.scenario_type, k, repr(v) if math.isfinite(v) else "nan"])
            # per-scenario step counters (planners that report them): which scenario fell back / broke a limit
            for k, v in sorted({**r.fallbacks, **r.violations}.items()):
                w.writerow([r.planner, r.scenario_id, r.scenario_type, k, repr(float(v))])
            # where the scenario's returned plans came from (planners that report origins): shares of its steps
            shares = origin_shares(r.origins) or {}
            for o in ORIGIN_NAMES if shares else ():
                w.writerow([r.planner, r.scenario_id, r.scenario_type, f"origin_share.{o}", repr(float(shares[o]))])
    os.replace(tmp, out / "scenarios.csv")
    return summary, timings


def _fmt(v: float | None, scale: float) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v * scale:.1f}" if scale != 1.0 else f"{v:.2f}"


def format_table(summary: Mapping[str, Any], timings: Mapping[str, Any] | None = None) -> str:
    """Paper-style table: planners as rows, score and metric columns (x100 where nuPlan reports x100)."""
    mode = SimulationMode(summary["mode"])
    cols = OPEN_LOOP_COLUMNS if mode == SimulationMode.OPEN_LOOP else CLOSED_LOOP_COLUMNS
    score_title = {
        SimulationMode.OPEN_LOOP: "OLS",
        SimulationMode.CLOSED_LOOP_NONREACTIVE: "CLS-NR",
        SimulationMode.CLOSED_LOOP_REACTIVE: "CLS-R",
    }[mode]
    head = ["Planner", score_title, *[c[1] for c in cols], "ms", "p95", "Fail"]
    rows = [head]
    for name, block in summary["planners"].items():
        rt = block.get(RUNTIME_KEY) or (timings or {}).get("planners", {}).get(name, {}).get(RUNTIME_KEY, {})
        rows.append(
            [
                f"{name} *" if block.get("notes") else name,
                _fmt(block["score"], 100.0),
                *[_fmt(block["metrics"].get(k), s) for k, _, s in cols],
                _fmt(rt.get("median"), 1.0),
                _fmt(rt.get("p95"), 1.0),
                str(block["failures"]),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = []
    for j, r in enumerate(rows):
        lines.append("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    title = f"{summary['suite']}  {summary['mode']}  {summary['num_scenarios']} scenarios  seed {summary['seed']}"
    if summary.get("partial"):
        title += f"  PARTIAL (of {summary.get('requested_scenarios')} requested)"
    text = title + "\n" + "\n".join(lines)
    marks = [f"* {name}: {n}" for name, block in summary["planners"].items() for n in block.get("notes", [])]
    if marks:
        text += "\n" + "\n".join(marks)
    origins = _format_origins(summary)
    if origins:
        text += "\n\n" + origins
    by_type = _format_by_type(summary, score_title)
    if by_type:
        text += "\n\n" + by_type
    pairs = _format_comparisons(summary)
    if pairs:
        text += "\n\n" + pairs
    return text


def _format_origins(summary: Mapping[str, Any]) -> str:
    """Per planner the shares of steps whose returned plan came from a GC-PGP mode / rule-based proposal /
    emergency stop (n/a for planners without origins); "" when no planner reports them."""
    planners = summary["planners"]
    if not any(block.get("origins") for block in planners.values()):
        return ""
    lines = ["plan origin [% of steps] learned / rule-based / emergency (a kept plan counts as its first candidate):"]
    for name, block in planners.items():
        o = block.get("origins")
        shares = " / ".join(f"{o[k] * 100:.1f}" for k in ORIGIN_NAMES) + f" ({o['steps']:.0f} steps)" if o else "n/a"
        lines.append(f"  {name}: {shares}")
    return "\n".join(lines)


def _format_by_type(summary: Mapping[str, Any], score_title: str) -> str:
    """Scenario types as rows (with their counts), planners as columns, the mean score x100; "" for one type."""
    planners = summary["planners"]
    types = sorted({t for block in planners.values() for t in block.get("by_type", {})})
    if len(types) < 2:
        return ""
    names = list(planners)
    rows = [[f"{score_title} by type", "n", *names]]
    for t in types:
        counts = [block["by_type"][t]["num_scenarios"] for block in planners.values() if t in block.get("by_type", {})]
        rows.append(
            [
                t,
                str(max(counts)),
                *[_fmt(planners[p].get("by_type", {}).get(t, {}).get("score"), 100.0) for p in names],
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for j, r in enumerate(rows):
        lines.append("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _format_comparisons(summary: Mapping[str, Any]) -> str:
    """One line per planner pair: ``A - B: +1.23 [-0.40, +2.91] tie (W 12 / L 9 / T 79)`` (x100)."""
    block = summary.get("comparisons")
    if not block or not block.get("pairs"):
        return ""
    method = block.get("method", {})
    conf = method.get("confidence")
    ci = f"{conf * 100:g} % bootstrap CI" if isinstance(conf, (int, float)) else "bootstrap CI"
    names = list(summary["planners"])
    lines = [f"paired score differences x100 [{ci}] (W / L / T: scenarios the first planner wins / loses / ties):"]
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = block["pairs"].get(f"{a} vs {b}")
            if d is None:
                continue
            lines.append(
                f"  {a} - {b}: {format_difference(d)} {verdict(d, f'{a} better', f'{b} better')}"
                f" (W {d['wins']} / L {d['losses']} / T {d['ties']})"
            )
    return "\n".join(lines)


def format_timings(timings: Mapping[str, Any]) -> str:
    """Wall time, per-planner runtime median / p95, stage medians and metrics ms per scenario."""
    lines = [f"wall time {timings['wall_time_s']:.1f} s (scenario loading {timings['load_time_s']:.1f} s)"]
    m = timings["metrics_ms_per_scenario"]
    lines.append(f"metrics ms per scenario: median {_fmt(m['median'], 1.0)}, p95 {_fmt(m['p95'], 1.0)}")
    for name, block in timings["planners"].items():
        rt = block[RUNTIME_KEY]
        stages = ", ".join(f"{k} {v:.2f}" for k, v in block["stage_ms"].items() if v is not None and math.isfinite(v))
        lines.append(
            f"{name}: step runtime median {_fmt(rt['median'], 1.0)} ms, p95 {_fmt(rt['p95'], 1.0)} ms"
            + (f"; stage medians [ms]: {stages}" if stages else "")
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ renders
def render_history(history: SimulationHistory, out_gif: str | os.PathLike[str], stride: int = 2) -> Path:
    """Animated GIF of a simulated history: map, agents as observed, the plan at each step, the executed path.

    Every ``stride``-th iteration becomes a frame (played at 10 / stride fps, i.e. real time).
    """
    from gcpgp_opt.render import render_animation

    if stride < 1:
        raise ValueError("stride must be >= 1")
    ego = history.ego
    idx = np.arange(0, history.num_iterations, stride)
    poses = np.stack([ego.x[idx], ego.y[idx], ego.heading[idx]], axis=-1)
    ag = history.agents
    boxes = []
    for i in idx:
        v = ag.valid[:, i]
        boxes.append(
            np.stack(
                [ag.x[v, i], ag.y[v, i], ag.heading[v, i], ag.length[v, i], ag.width[v, i], ag.agent_type[v]], axis=-1
            ).astype(np.float64)
        )
    plans = [history.trajectories[int(i)].xy() for i in idx]
    return render_animation(
        history.scenario,
        out_gif,
        poses,
        frame_k=[history.scenario.num_history + int(i) for i in idx],
        agent_boxes=boxes,
        plans_xy=plans,
        fps=10.0 / stride,
    )
