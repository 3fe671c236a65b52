"""Benchmark of one planning-step PGP feature build (``python benchmarks/feature_timing.py``).

Scene (default): a procedural grid of two-lane bidirectional roads (block ``--block`` m, ``--grid`` x ``--grid`` blocks)
with straight / left / right lane connectors at every intersection, crosswalks and stop lines, and
``--vehicles`` vehicles + ``--vrus`` pedestrians around the ego; ``--family NAME`` uses a map of
:mod:`gcpgp_opt.scenarios.synthetic_maps` instead. When the synthetic scenario suite
(:mod:`gcpgp_opt.scenarios.suite`) is available, ``--suite NAME`` benchmarks on generated scenarios instead.

Prints the median / p90 per-step time of :func:`~gcpgp_opt.predict.features.build_sample` (features only,
node cache warm), the node / edge / agent counts, and the one-off map-cache build time.
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon

from gcpgp_opt.maps.builders import lane_from_centerline, link_lanes, straight
from gcpgp_opt.maps.lane_graph import Crosswalk, Lane, LaneGraph, StopLine, StopLineKind
from gcpgp_opt.maps.route import Route, route_from_lane_path
from gcpgp_opt.predict.features import FeatureConfig, MapNodeCache, build_map_nodes, build_sample
from gcpgp_opt.types import AgentTracks, AgentType, EgoStates


def grid_map(n_blocks: int = 4, block_m: float = 120.0, lane_w: float = 3.5, map_id: str = "bench-grid") -> LaneGraph:
    """A grid of bidirectional single-lane roads with connectors at every intersection."""
    lanes: dict[str, Lane] = {}
    half = 8.0  # [m] intersection half-size
    nodes = [(i * block_m, j * block_m) for i in range(n_blocks + 1) for j in range(n_blocks + 1)]
    node_set = set(nodes)
    dirs = {"E": (1, 0), "W": (-1, 0), "N": (0, 1), "S": (0, -1)}
    crosswalks: list[Crosswalk] = []
    stops: list[StopLine] = []
    # road lanes: from node a towards neighbour b, offset to the right of the driving direction
    for a in nodes:
        for dname, (dx, dy) in dirs.items():
            b = (a[0] + dx * block_m, a[1] + dy * block_m)
            if b not in node_set:
                continue
            nx, ny = dy, -dx  # right normal
            off = lane_w / 2
            p0 = (a[0] + dx * half + nx * off, a[1] + dy * half + ny * off)
            p1 = (b[0] - dx * half + nx * off, b[1] - dy * half + ny * off)
            lid = f"L{a[0]:.0f}_{a[1]:.0f}_{dname}"
            lanes[lid] = lane_from_centerline(
                lid, straight(p0, p1), lane_w, roadblock_id=f"RB{lid}", speed_limit_mps=13.9
            )
            ex, ey = p1
            stops.append(
                StopLine(
                    f"S{lid}",
                    Polygon([(ex - 1, ey - 1), (ex + 1, ey - 1), (ex + 1, ey + 1), (ex - 1, ey + 1)]),
                    StopLineKind.TRAFFIC_LIGHT,
                    (lid,),
                )
            )
    for a in nodes:
        x, y = a
        crosswalks.append(
            Crosswalk(
                f"C{x:.0f}_{y:.0f}",
                Polygon(
                    [(x - half, y + half), (x + half, y + half), (x + half, y + half + 3), (x - half, y + half + 3)]
                ),
            )
        )
    # connectors at each node: incoming lane end -> outgoing lane start (straight, left, right)
    succ: dict[str, list[str]] = {lid: [] for lid in lanes}
    for lid_in, lane_in in list(lanes.items()):
        end = lane_in.centerline[-1]
        node = min(nodes, key=lambda p: np.hypot(p[0] - end[0], p[1] - end[1]))
        for lid_out, lane_out in list(lanes.items()):
            if not lid_out.startswith(f"L{node[0]:.0f}_{node[1]:.0f}_"):
                continue
            start = lane_out.centerline[0]
            d_in = lane_in.centerline[-1] - lane_in.centerline[-2]
            d_out = lane_out.centerline[1] - lane_out.centerline[0]
            if np.dot(d_in, d_out) < -0.5 * np.linalg.norm(d_in) * np.linalg.norm(d_out):
                continue  # no U-turns
            ctrl = np.array(node, float)
            tt = np.linspace(0, 1, 12)[:, None]
            curve = (1 - tt) ** 2 * end + 2 * (1 - tt) * tt * ctrl + tt**2 * start
            if abs(d_in[0] * d_out[1] - d_in[1] * d_out[0]) < 1e-6:
                curve = np.linspace(end, start, 12)
            cid = f"C_{lid_in}_{lid_out}"
            lanes[cid] = lane_from_centerline(
                cid,
                curve,
                lane_w,
                successors=(lid_out,),
                roadblock_id=f"RBC_{lid_in}_{lid_out}",
                is_connector=True,
                has_traffic_light=True,
            )
            succ[lid_in].append(cid)
    from dataclasses import replace

    lanes = {lid: (replace(lane, successors=tuple(succ[lid])) if lid in succ else lane) for lid, lane in lanes.items()}
    return LaneGraph(lanes=link_lanes(lanes), stop_lines=tuple(stops), crosswalks=tuple(crosswalks), map_id=map_id)


def _scene(
    graph: LaneGraph, rng: np.random.Generator, n_vehicles: int, n_vrus: int
) -> tuple[Route, EgoStates, AgentTracks, EgoStates, frozenset[str]]:
    lane_ids = [lid for lid, ln in graph.lanes.items() if not ln.is_connector]
    lane = graph.lanes[lane_ids[int(rng.integers(len(lane_ids)))]]
    s_now = float(rng.uniform(0.2 * lane.length, 0.8 * lane.length))
    v = 8.0
    t = np.arange(-20, 81) * 0.1
    s = np.clip(s_now + v * t, 0.0, lane.length)
    xy, h = lane.interpolate(s)
    ego_all = EgoStates.from_kinematics(t, xy[:, 0], xy[:, 1], h, np.full(len(t), v))
    hist, fut = ego_all.slice(slice(0, 21)), ego_all.slice(slice(21, None))
    route = route_from_lane_path(graph, [lane.id])
    n = n_vehicles + n_vrus
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = rng.uniform(5.0, 60.0, n)
    cx = xy[20, 0] + rad * np.cos(ang)
    cy = xy[20, 1] + rad * np.sin(ang)
    hd = rng.uniform(-np.pi, np.pi, n)
    sp = rng.uniform(0.0, 10.0, n)
    tt = t[:21]
    x = cx[:, None] + (sp * np.cos(hd))[:, None] * tt[None]
    y = cy[:, None] + (sp * np.sin(hd))[:, None] * tt[None]
    ones = np.ones((n, 21))
    agents = AgentTracks(
        track_id=np.arange(n, dtype=np.int64),
        agent_type=np.array([int(AgentType.VEHICLE)] * n_vehicles + [int(AgentType.PEDESTRIAN)] * n_vrus, np.int64),
        x=x,
        y=y,
        heading=hd[:, None] * ones,
        vx=(sp * np.cos(hd))[:, None] * ones,
        vy=(sp * np.sin(hd))[:, None] * ones,
        length=4.5 * ones,
        width=2.0 * ones,
        valid=np.ones((n, 21), bool),
    )
    conn = [lid for lid, ln in graph.lanes.items() if ln.is_connector]
    red = frozenset(conn[::3])
    return route, hist, agents, fut, red


def _summary(name: str, times_ms: Sequence[float], counts: np.ndarray) -> None:
    a = np.asarray(times_ms)
    print(
        f"{name}: median {np.median(a):.2f} ms, p90 {np.percentile(a, 90):.2f} ms over {len(a)} steps; "
        f"nodes median {np.median(counts[:, 0]):.0f} (max {counts[:, 0].max()}), "
        f"edge slots E+1 median {np.median(counts[:, 1]):.0f}, agents median {np.median(counts[:, 2]):.0f}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="planning steps timed")
    ap.add_argument("--grid", type=int, default=8, help="grid blocks per side")
    ap.add_argument("--block", type=float, default=40.0, help="[m] block length")
    ap.add_argument("--vehicles", type=int, default=30)
    ap.add_argument("--vrus", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--future", action="store_true", help="also build the GT traversal (training path)")
    ap.add_argument("--suite", default=None, help="benchmark on generated scenarios of this suite instead")
    ap.add_argument(
        "--family", default=None, help="use a synthetic map family (e.g. four_way_signal) instead of the grid"
    )
    args = ap.parse_args(argv)
    cfg = FeatureConfig()
    rng = np.random.default_rng(args.seed)
    cache = MapNodeCache()
    times: list[float] = []
    counts: list[tuple[int, int, int]] = []
    if args.suite:
        suite_mod = importlib.import_module("gcpgp_opt.scenarios.suite")
        from gcpgp_opt.predict.features import sample_from_scenario

        for i in range(max(1, args.steps // 15)):
            sc = suite_mod.generate_scenario(args.suite, args.seed, i)
            for it in range(0, sc.num_iterations, 10):
                t0 = time.perf_counter()
                smp = sample_from_scenario(sc, it, cfg, cache)
                times.append((time.perf_counter() - t0) * 1e3)
                counts.append((smp.node_feats.shape[0], smp.s_next.shape[1], smp.agent_feats.shape[0]))
        _summary(f"sample_from_scenario ({args.suite}, incl. GT traversal)", times, np.asarray(counts))
        return 0
    if args.family:
        synth = importlib.import_module("gcpgp_opt.scenarios.synthetic_maps")
        graph = synth.build_map(np.random.default_rng(args.seed), synth.MapFamily(args.family)).graph
    else:
        graph = grid_map(args.grid, args.block)
    t0 = time.perf_counter()
    nodes = build_map_nodes(graph, cfg)
    print(
        f"map: {len(graph.lanes)} lanes -> {nodes.num_nodes} nodes, {len(nodes.succ)} successor / "
        f"{len(nodes.prox)} proximal edges; node cache build {(time.perf_counter() - t0) * 1e3:.0f} ms (once per map)"
    )
    scenes = [_scene(graph, rng, args.vehicles, args.vrus) for _ in range(min(args.steps, 50))]
    for k in range(3):  # warm-up
        route, hist, agents, fut, red = scenes[k % len(scenes)]
        build_sample(graph, route, hist, agents, red, cfg, cache)
    for k in range(args.steps):
        route, hist, agents, fut, red = scenes[k % len(scenes)]
        t0 = time.perf_counter()
        smp = build_sample(graph, route, hist, agents, red, cfg, cache, future=fut if args.future else None)
        times.append((time.perf_counter() - t0) * 1e3)
        counts.append((smp.node_feats.shape[0], smp.s_next.shape[1], smp.agent_feats.shape[0]))
    _summary(
        "build_sample" + (" (with GT traversal)" if args.future else " (features only)"), times, np.asarray(counts)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
