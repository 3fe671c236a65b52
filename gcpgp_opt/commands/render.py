"""``gcpgp-opt render SCENARIO --out scene.png [--k K]``: draw a scenario to a PNG.

SCENARIO is a ``.npz`` written by :func:`gcpgp_opt.scenarios.io.save_scenario`, or
``commonroad:<xml path>[#<obstacle id>]`` (a recorded vehicle of a CommonRoad file as the ego; without an id,
the first vehicle usable as the ego).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gcpgp_opt.errors import UserError
from gcpgp_opt.scenarios.scenario import Scenario

COMMONROAD_PREFIX = "commonroad:"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario .npz, or commonroad:<file.xml>[#<obstacle id>]")
    parser.add_argument("--out", type=Path, required=True, help="output PNG path")
    parser.add_argument("--k", type=int, default=None, help="time index to draw (default: iteration 0)")
    parser.add_argument("--view-radius", type=float, default=60.0, help="[m] half-size of the view (default 60)")
    parser.add_argument("--whole-map", action="store_true", help="show the whole map instead of a view window")


def load_scenario_spec(spec: str) -> Scenario:
    """A scenario from a ``.npz`` path or a ``commonroad:<xml>[#<id>]`` spec (user errors raise ValueError)."""
    if spec.startswith(COMMONROAD_PREFIX):
        from gcpgp_opt.scenarios.commonroad import load_commonroad_scenario

        path, _, oid = spec[len(COMMONROAD_PREFIX) :].partition("#")
        if not path:
            raise UserError(f"{spec!r}: expected commonroad:<xml path>[#<obstacle id>]")
        obstacle_id: int | None = None
        if oid:
            try:
                obstacle_id = int(oid)
            except ValueError:
                raise UserError(f"{spec!r}: obstacle id {oid!r} is not an integer") from None
        return load_commonroad_scenario(path, obstacle_id)
    from gcpgp_opt.scenarios.io import load_scenario

    return load_scenario(spec)


def run(args: argparse.Namespace) -> int:
    if not args.view_radius > 0:
        raise UserError(f"--view-radius must be positive, got {args.view_radius}")
    scenario = load_scenario_spec(args.scenario)
    if args.k is not None and not 0 <= args.k < scenario.num_steps:
        raise UserError(f"--k {args.k} is outside the scenario's time indices [0, {scenario.num_steps - 1}]")
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out {args.out}: expected a .png file name")
    from gcpgp_opt.render import render_scenario

    out = render_scenario(scenario, args.out, args.k, view_radius=None if args.whole_map else args.view_radius)
    print(f"wrote {out} ({scenario.scenario_id}, {scenario.source})")
    return 0
