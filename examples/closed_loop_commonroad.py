"""Closed loop of gcpgp-opt on a CommonRoad file of your own, drawn as an animated GIF.

    python examples/closed_loop_commonroad.py [FILE.xml] [--ego ID] [--out run.gif] [--max-iterations N]

One recorded vehicle of the file (``--ego``, default: the first usable one) becomes the ego; gcpgp-opt drives it
closed loop (the other road users replay their recording) and the run is scored with the nuPlan closed-loop
score. Each GIF frame shows the map and route, the candidates the planner scored (thin, grey), the plan it
returned (bold), the constant-velocity forecasts of the other objects (dashed), the driven path, the ego speed
and where the plan came from (a GC-PGP mode, a rule-based proposal or an emergency stop: the ``origin.*`` keys of
the step report). Without FILE, ``../shared/data/commonroad/NGSIM_Peachtree_2.xml`` is used when it exists.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gcpgp_opt as g
from gcpgp_opt.render import (
    AGENT_COLORS,
    EXECUTED_COLOR,
    PLAN_COLOR,
    draw_agents,
    draw_ego,
    draw_map,
    draw_plans,
    draw_traffic_lights,
    render_frames,
)
from gcpgp_opt.types import AgentType

DEFAULT_FILE = Path(__file__).resolve().parents[2] / "shared" / "data" / "commonroad" / "NGSIM_Peachtree_2.xml"
"""The recorded scene driven without FILE (an urban NGSIM scene of the shared data folder), when it exists."""
CANDIDATE_COLOR = "#303030"  # drawn at alpha 0.35 (draw_plans), darker than the lane lines
FORECAST_COLOR = AGENT_COLORS[AgentType.VEHICLE]
ORIGIN_NAMES = {"learned": "GC-PGP mode", "rule_based": "rule-based", "emergency": "emergency"}
"""Step-report origins (``origin.<key>``) as the frame names them."""


class RecordingPlanner(g.GCPGPOptPlanner):
    """gcpgp-opt that keeps, per step, the candidate paths and forecasts of its read-only accessors."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.steps: list[tuple[Any, Any]] = []  # per step: (K, T, 2) candidates, (N, T, 2) forecasts [m] or None

    def initialize(self, initialization: g.PlannerInitialization) -> None:
        super().initialize(initialization)
        self.steps = []

    def compute_planner_trajectory(self, current_input: g.PlannerInput) -> g.Trajectory:
        trajectory = super().compute_planner_trajectory(current_input)
        self.steps.append((self.last_candidate_paths, self.last_forecast_paths))
        return trajectory


def origin_of(report: dict[str, float]) -> str:
    """The plan origin named by a flat step report (``origin.<key>`` = 1), or ``-`` when it names none."""
    keys = [k.removeprefix("origin.") for k, v in report.items() if k.startswith("origin.") and v > 0]
    return ORIGIN_NAMES.get(keys[0], keys[0]) if keys else "-"


def legend(ax: Any) -> None:
    """The legend of the frame's layers (proxy lines: the frame artists change every frame)."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=CANDIDATE_COLOR, lw=0.8, alpha=0.35, label="scored candidates"),
        Line2D([], [], color=PLAN_COLOR, lw=2.0, label="selected plan"),
        Line2D([], [], color=FORECAST_COLOR, lw=0.8, ls="--", label="object forecasts"),
        Line2D([], [], color=EXECUTED_COLOR, lw=1.6, label="driven path"),
    ]
    ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.8)


def write_gif(history: g.SimulationHistory, steps: list[tuple[Any, Any]], out: Path, view_m: float = 40.0) -> Path:
    """One GIF frame per simulated step (10 fps, real time); ``view_m`` [m] is the view half-size around the ego."""
    scenario, ego = history.scenario, history.ego

    def setup(ax: Any) -> None:
        draw_map(ax, scenario)
        legend(ax)
        ax.set_title(f"{scenario.scenario_id}: gcpgp-opt, closed loop", fontsize=9)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)

    def frame(ax: Any, i: int) -> list[Any]:
        x, y, heading = float(ego.x[i]), float(ego.y[i]), float(ego.heading[i])
        candidates, forecasts = steps[i] if i < len(steps) else (None, None)
        arts = draw_traffic_lights(ax, scenario, scenario.num_history + i)
        arts += draw_plans(ax, candidates, color=CANDIDATE_COLOR)
        arts += draw_plans(ax, forecasts, color=FORECAST_COLOR, linestyle="--")
        arts += draw_plans(ax, history.trajectories[i])
        arts += ax.plot(ego.x[: i + 1], ego.y[: i + 1], color=EXECUTED_COLOR, lw=1.6, zorder=8.5)
        arts += draw_agents(ax, history.agents, i)
        arts += draw_ego(ax, scenario, x, y, heading)
        ax.set_xlim(x - view_m, x + view_m)
        ax.set_ylim(y - view_m, y + view_m)
        report = history.step_reports[i] if i < len(history.step_reports) else {}
        text = f"t = {i * scenario.dt:.1f} s   v = {ego.velocity[i]:.1f} m/s   plan: {origin_of(report)}"
        arts.append(ax.text(0.02, 0.97, text, transform=ax.transAxes, va="top", fontsize=8, zorder=10))
        return arts

    return render_frames(out, history.num_iterations, frame, setup=setup, fps=10.0)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", type=Path, help="CommonRoad 2020a XML (default: a shared data file)")
    parser.add_argument("--ego", type=int, default=None, help="recorded obstacle id to drive (default: first usable)")
    parser.add_argument("--out", type=Path, default=Path("run.gif"), help="GIF to write")
    parser.add_argument("--max-iterations", type=int, default=None, help="simulate at most this many 0.1 s steps")
    parser.add_argument("--config", type=Path, default=None, help="gcpgp-opt YAML (default: the shipped one)")
    args = parser.parse_args(argv)
    if args.file is None and not DEFAULT_FILE.exists():
        parser.error(f"no FILE given and {DEFAULT_FILE} does not exist")
    args.file = args.file or DEFAULT_FILE
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        scenario = g.load_commonroad_scenario(args.file, args.ego)
    except ValueError as exc:  # a malformed file, or no recorded vehicle that can be the ego
        print(f"closed_loop_commonroad: {exc}")
        return 2
    planner = RecordingPlanner.from_yaml(args.config)
    mode = g.SimulationMode.CLOSED_LOOP_NONREACTIVE
    history = g.simulate(scenario, planner, mode, max_iterations=args.max_iterations)
    if history.error is not None:
        print(f"{scenario.scenario_id}: not simulated: {history.error}")
        return 1
    result = g.score_closed_loop(history)
    print(f"{scenario.scenario_id} (ego {scenario.metadata.get('recorded_obstacle_id')}): CLS-NR {result.score:.3f}")
    print("  " + ", ".join(f"{k} {v:.2f}" for k, v in result.metrics.items()))
    print(f"wrote {write_gif(history, planner.steps, args.out)} ({history.num_iterations} frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
