"""The end of a tuning run: the picked config against the base on validation scenarios, and the output files.

The comparison runs both configs on the same validation scenarios through the benchmark's executors and
compares them per objective with :func:`gcpgp_opt.benchmark.compare.paired_bootstrap` (tuned - base, 95 %
percentile bootstrap over scenarios). The tuned config is called better only when the interval of the first
objective lies entirely on its better side.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from datetime import datetime
from typing import Any

from gcpgp_opt.benchmark.cluster import local_workers
from gcpgp_opt.opt.config import DEFAULT_CONFIG_PATH
from gcpgp_opt.tuning import output, report
from gcpgp_opt.tuning import study as st
from gcpgp_opt.tuning.config import TuneConfig, TuneResult, bench_config, summary_json

MIN_VALIDATION = 10
"""Fewer validation scenarios than this: the verdict says the interval means little."""


def _label(cfg: TuneConfig) -> str:
    return "shipped" if cfg.base.resolve() == DEFAULT_CONFIG_PATH.resolve() else "base"


def _run_both(cfg: TuneConfig, val: Sequence[Any], params: dict[str, Any]) -> dict[str, dict[str, list[Any]]]:
    """mode value -> {"tuned": results, "base": results}, each in validation-scenario order."""
    from gcpgp_opt.benchmark.runner import _execute, make_tasks

    # a LocalCluster of the trials (local:N) is closed by now: validation runs on N local processes instead
    local = local_workers(cfg.dask_scheduler, cfg.workers) if cfg.dask_scheduler is not None else None
    dask = cfg.dask_scheduler if local is None else None
    out: dict[str, dict[str, list[Any]]] = {}
    n = len(val)
    for mode in st.modes_of(cfg.objectives):
        bench = bench_config(cfg, mode=mode, workers=local or cfg.workers, dask_scheduler=dask)
        tuned = make_tasks(
            dataclasses.replace(bench, planner_options={st.PLANNER: {"config": str(cfg.base), **params}}), val, None
        )
        base = make_tasks(
            dataclasses.replace(bench, planner_options={st.PLANNER: {"config": str(cfg.base)}}), val, None
        )
        tasks = tuned + [dataclasses.replace(t, index=t.index + n) for t in base]
        got = dict(_execute(bench, tasks))
        out[mode.value] = {"tuned": [got[i][0] for i in range(n)], "base": [got[n + i][0] for i in range(n)]}
    return out


def _values(name: str, results: Sequence[Any]) -> list[float]:
    return [float(r.extras.get("tpi_m", math.nan)) if name == "tpi" else float(r.score) for r in results]


def _compare(cfg: TuneConfig, runs: dict[str, dict[str, list[Any]]]) -> dict[str, Any]:
    from gcpgp_opt.benchmark.compare import format_difference, method_description, paired_bootstrap, verdict

    label = _label(cfg)
    pairs: dict[str, Any] = {}
    lines = []
    for name in cfg.objectives:
        obj = st.OBJECTIVES[name]
        r = runs[obj.mode.value]
        a, b = _values(name, r["tuned"]), _values(name, r["base"])
        keep = [i for i in range(len(a)) if math.isfinite(a[i]) and math.isfinite(b[i])]
        if not keep:
            continue
        diff = paired_bootstrap([a[i] for i in keep], [b[i] for i in keep])
        better, worse = ("tuned", label) if obj.direction == "maximize" else (label, "tuned")
        who = verdict(diff, better, worse)
        scale = 1.0 if name == "tpi" else 100.0
        pairs[name] = {**diff.to_dict(), "verdict": who}
        lines.append(f"{obj.label}: tuned - {label} {format_difference(diff, scale)} over {len(keep)} scenarios: {who}")
    return {"method": method_description(), "pairs": pairs, "lines": lines}


def validate(cfg: TuneConfig, val: Sequence[Any], params: dict[str, Any]) -> dict[str, Any]:
    """Run and compare (module docstring); ``sentence`` says plainly whether the tuned config is better."""
    label = _label(cfg)
    if not val:
        return {
            "better": False,
            "num_scenarios": 0,
            "pairs": {},
            "lines": [],
            "sentence": f"No validation scenarios: nothing shows whether the tuned config beats the {label} one.",
        }
    doc = _compare(cfg, _run_both(cfg, val, params))
    first = cfg.objectives[0]
    pair = doc["pairs"].get(first)
    obj = st.OBJECTIVES[first]
    where = f"{len(val)} validation scenarios the study never saw (95 % paired bootstrap CI)"
    if pair is None:
        sentence = f"{obj.label} could not be computed on the validation scenarios: no verdict."
    elif pair["verdict"] == "tuned":
        sentence = f"The tuned config is BETTER than the {label} one on {obj.label} beyond the CI, on {where}."
    elif pair["verdict"] == "tie":
        sentence = (
            f"The tuned config is NOT better than the {label} one on {obj.label} (a tie within the CI), on {where}."
        )
    else:
        sentence = f"The tuned config is WORSE than the {label} one on {obj.label} beyond the CI, on {where}."
    if len(val) < MIN_VALIDATION:
        sentence += f" Only {len(val)} scenarios: the interval says little; validate on {MIN_VALIDATION} or more."
    return {**doc, "better": bool(pair and pair["verdict"] == "tuned"), "num_scenarios": len(val), "sentence": sentence}


def _counts(study: Any, num_tuning: int) -> tuple[dict[str, int], dict[str, Any]]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    counts = {s.name.lower(): sum(t.state == s for t in trials) for s in TrialState}
    ended = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    done = sum(int(t.user_attrs.get("scenarios_run", num_tuning)) for t in ended)
    full = len(ended) * num_tuning
    pruning = {"runs_done": done, "runs_full": full, "saved_share": 1.0 - done / full if full else 0.0}
    return counts, pruning


def parallel_share(study: Any, since: datetime) -> dict[str, Any]:
    """The trials that ended in this invocation (started at or after ``since``): their summed run time [s] (what
    one worker would have needed, measured in this run), the wall span from the first start to the last end [s]
    and the ratio of the two (the speed-up of the workers over one; ``None`` without a finished trial)."""
    from optuna.trial import TrialState

    ended = [
        t
        for t in study.get_trials(deepcopy=False)
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
        and t.datetime_start is not None
        and t.datetime_complete is not None
        and t.datetime_start >= since
    ]
    if not ended:
        return {"trials": 0, "trial_s_sum": 0.0, "wall_s": 0.0, "ratio": None}
    busy = sum((t.datetime_complete - t.datetime_start).total_seconds() for t in ended)
    span = (max(t.datetime_complete for t in ended) - min(t.datetime_start for t in ended)).total_seconds()
    return {"trials": len(ended), "trial_s_sum": busy, "wall_s": span, "ratio": busy / span if span > 0 else None}


def write_outputs(
    cfg: TuneConfig,
    study: Any,
    picked: Any,
    verdict: dict[str, Any],
    data: tuple[str, int, int],
    since: datetime,
) -> TuneResult:
    """Overlay, pictures, report.md and the summary in tune.json; returns the :class:`TuneResult`.

    ``data``: (description, tuning scenarios, validation scenarios); ``since``: when this invocation's trials began.
    """
    what, num_tuning, num_val = data
    values = ", ".join(f"{st.OBJECTIVES[o].label} {v:.4f}" for o, v in zip(cfg.objectives, picked.values, strict=True))
    header = [
        f"tuned by `gcpgp-opt tune`: study {cfg.study_name}, trial {picked.number} ({values}) on {what}",
        f"use: gcpgp-opt benchmark --planners gcpgp-opt --planner-config gcpgp-opt={cfg.out / output.OVERLAY_FILE}",
        verdict["sentence"],
    ]
    overlay = output.write_overlay(cfg.out / output.OVERLAY_FILE, cfg.base, dict(picked.params), header)
    files, notes = report.write_plots(study, cfg.objectives, cfg.out) if cfg.plots else ([], [])
    counts, pruning = _counts(study, num_tuning)
    summary = {
        "study_name": cfg.study_name,
        "storage": cfg.storage_url,
        "objectives": list(cfg.objectives),
        "sampler": cfg.sampler,
        "sampler_seed": cfg.sampler_seed,
        "pruner": cfg.pruner,
        "pick": cfg.pick,
        "num_tuning": num_tuning,
        "num_validation": num_val,
        "data": what,
        "trials": counts,
        "pruning": pruning,
        "parallel": {"workers": cfg.workers, "dask_scheduler": cfg.dask_scheduler, **parallel_share(study, since)},
        "overlay": overlay.name,
        "picked": {"trial": picked.number, "values": list(picked.values), "params": picked.params},
        "validation": verdict,
    }
    (cfg.out / output.REPORT_FILE).write_text(report.report_text(summary, study, picked, files, notes))
    summary_json(cfg.out, {"result": summary})
    return TuneResult(
        out=cfg.out,
        overlay=overlay,
        trial=picked.number,
        values=tuple(picked.values),
        params=dict(picked.params),
        validation=verdict,
        files=(overlay, *files, cfg.out / output.REPORT_FILE),
    )
