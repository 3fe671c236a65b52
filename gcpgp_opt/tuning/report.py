"""Pictures (Optuna's matplotlib visualisations) and the Markdown report of a tuning study."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gcpgp_opt.tuning.study import OBJECTIVES


def _save(out: Path, name: str, draw: Callable[[], Any], notes: list[str]) -> Path | None:
    import matplotlib.pyplot as plt

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ax = draw()
        fig = (ax.flat[0] if hasattr(ax, "flat") else ax).figure
        fig.set_size_inches(8, 5)
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        return out / name
    except Exception as exc:  # too few trials for a plot (importances need 2 complete ones): noted, not fatal
        notes.append(f"{name} not drawn: {type(exc).__name__}: {' '.join(str(exc).split())[:160]}")
        return None
    finally:
        plt.close("all")


def write_plots(study: Any, objectives: Sequence[str], out: Path) -> tuple[list[Path], list[str]]:
    """``history.png`` (first objective), ``importances.png`` (first objective), ``pareto.png`` (2-3
    objectives); returns the files written and the reasons for any not drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from optuna.visualization import matplotlib as ovm

    labels = [OBJECTIVES[o].label for o in objectives]
    multi = len(objectives) > 1
    target = (lambda t: t.values[0]) if multi else None
    notes: list[str] = []
    draws: list[tuple[str, Callable[[], Any]]] = [
        ("history.png", lambda: ovm.plot_optimization_history(study, target=target, target_name=labels[0])),
        ("importances.png", lambda: ovm.plot_param_importances(study, target=target, target_name=labels[0])),
    ]
    if multi and len(objectives) <= 3:
        draws.append(("pareto.png", lambda: ovm.plot_pareto_front(study, target_names=labels)))
    files = [p for name, draw in draws if (p := _save(out, name, draw, notes)) is not None]
    return files, notes


def _fmt(v: float) -> str:
    return f"{v:.4f}" if math.isfinite(v) else "nan"


def _trial_table(trials: Sequence[Any], objectives: Sequence[str], picked: int) -> list[str]:
    head = "| trial | " + " | ".join(OBJECTIVES[o].label for o in objectives) + " |"
    rows = [head, "|" + "---|" * (len(objectives) + 1)]
    for t in trials:
        mark = " (picked)" if t.number == picked else ""
        rows.append(f"| {t.number}{mark} | " + " | ".join(_fmt(v) for v in t.values) + " |")
    return rows


def _parallel_line(par: dict[str, Any]) -> str:
    where = f"Dask {par['dask_scheduler']}" if par["dask_scheduler"] else f"{par['workers']} worker(s)"
    if par["ratio"] is None:
        return f"- parallel ({where}): no trial ended in this invocation"
    return (
        f"- parallel ({where}): this invocation's {par['trials']} trials ran {par['trial_s_sum']:.0f} s in all over "
        f"{par['wall_s']:.0f} s of wall time: {par['ratio']:.2f}x one worker"
    )


def report_text(summary: dict[str, Any], study: Any, picked: Any, files: Sequence[Path], notes: Sequence[str]) -> str:
    """The Markdown report: study, data, trials, pruning saving, the picked config, validation, pictures."""
    objectives = summary["objectives"]
    front = study.best_trials if len(objectives) > 1 else [study.best_trial]
    counts = summary["trials"]
    lines = [
        f"# gcpgp-opt tune: study `{summary['study_name']}`",
        "",
        f"- storage: `{summary['storage']}`; objectives: {', '.join(OBJECTIVES[o].label for o in objectives)}; "
        f"sampler {summary['sampler']} (seed {summary['sampler_seed']}), pruner {summary['pruner']}",
        f"- tuning scenarios: {summary['num_tuning']} ({summary['data']}); validation: {summary['num_validation']} "
        "never in the study",
        f"- trials: {counts['complete']} complete, {counts['pruned']} pruned, {counts['fail']} failed, "
        f"{counts['running']} running/stale",
        f"- pruning: {summary['pruning']['runs_done']} of {summary['pruning']['runs_full']} scenario runs done "
        f"({summary['pruning']['saved_share'] * 100:.1f} % saved)",
        _parallel_line(summary["parallel"]),
        f"- picked (`--pick {summary['pick']}`): trial {picked.number}, written to `{summary['overlay']}`",
        "",
        "## Pareto front" if len(objectives) > 1 else "## Best trial",
        "",
        *_trial_table(front, objectives, picked.number),
        "",
        "## Picked parameters",
        "",
        *[f"- `{k}`: {v:.6g}" if isinstance(v, float) else f"- `{k}`: {v}" for k, v in picked.params.items()],
        "",
        "## Validation",
        "",
        summary["validation"]["sentence"],
        "",
        *[f"- {line}" for line in summary["validation"]["lines"]],
        "",
        "## Pictures",
        "",
        *[f"![{p.stem}]({p.name})" for p in files],
        *[f"- {n}" for n in notes],
    ]
    return "\n".join(lines) + "\n"
