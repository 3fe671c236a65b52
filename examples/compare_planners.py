"""Compare planners on a synthetic suite: the benchmark table, and a picture of the per-metric scores.

    python examples/compare_planners.py [--planners idm,pdm-closed,gcpgp-opt] [--num 5] [--out DIR]

Runs the nuPlan-style closed-loop benchmark through the Python API (``run_benchmark``) on the first ``--num``
scenarios of the suite, prints the table that ``gcpgp-opt benchmark`` prints (score, metrics, step times, plan
origins, paired differences) and draws the mean score and metric of every planner as grouped bars
(``DIR/scores.png``, in %). ``DIR`` also receives the benchmark's result files (``summary.json``, ...); a previous
run there is replaced.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

import gcpgp_opt as g
from gcpgp_opt.benchmark.report import CLOSED_LOOP_COLUMNS, format_table, summarize

MODES = (g.SimulationMode.CLOSED_LOOP_NONREACTIVE.value, g.SimulationMode.CLOSED_LOOP_REACTIVE.value)


def plot_scores(summary: Mapping[str, Any], out_png: Path) -> Path:
    """Grouped bars: per metric (and the overall score) one bar per planner, mean over the scenarios in %."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    planners = summary["planners"]
    score_title = "CLS-R" if summary["mode"] == g.SimulationMode.CLOSED_LOOP_REACTIVE.value else "CLS-NR"
    columns = [("score", score_title), *[(key, title) for key, title, _ in CLOSED_LOOP_COLUMNS]]
    fig = Figure(figsize=(10.0, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(columns))
    width = 0.8 / max(len(planners), 1)
    for j, (name, block) in enumerate(planners.items()):
        values = [block["score"] if key == "score" else block["metrics"].get(key, np.nan) for key, _ in columns]
        ax.bar(x + (j - (len(planners) - 1) / 2) * width, 100.0 * np.asarray(values, float), width, label=name)
    ax.set_xticks(x, [title for _, title in columns], fontsize=8)
    ax.set_ylabel("mean over scenarios [%]")
    ax.set_ylim(0.0, 105.0)
    ax.set_title(f"{summary['suite']}, {summary['mode']}, {summary['num_scenarios']} scenarios", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    return out_png


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planners", default="idm,pdm-closed,gcpgp-opt", help="comma-separated registry names")
    parser.add_argument("--suite", default="synthetic-intersections", help="synthetic suite")
    parser.add_argument("--num", type=int, default=5, help="number of scenarios")
    parser.add_argument("--seed", type=int, default=12, help="suite seed")
    parser.add_argument("--mode", default=MODES[0], choices=MODES)
    parser.add_argument("--max-iterations", type=int, default=None, help="simulate at most this many 0.1 s steps")
    parser.add_argument("--out", type=Path, default=Path("runs/compare"), help="output directory")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    config = g.BenchmarkConfig(
        planners=tuple(p.strip() for p in args.planners.split(",") if p.strip()),
        mode=g.SimulationMode(args.mode),
        suite=args.suite,
        num_scenarios=args.num,
        seed=args.seed,
        max_iterations=args.max_iterations,
    )
    run = g.run_benchmark(config, out_dir=args.out, overwrite=True)
    summary, timings = summarize(run)
    print(format_table(summary, timings))
    print(f"wrote {plot_scores(summary, args.out / 'scores.png')} and the result files in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
