"""Why GC-PGP modes lose, per planner step, on dev egos (closed loop non-reactive, gcpgp-opt as shipped).

After every step: the best-scoring GC-PGP mode against the selected candidate — the gate that zeroes it, else the
term with the largest weighted deficit (``score = gates x (1 - sum w_i c_i / sum w_i)``), or "hysteresis" when it
scored at least as high and the previous plan was kept. At iteration 0 (ego = recorded state) also the 4 s travel
of every mode and of every rule-based proposal over the recorded driver's 4 s travel.
Usage (dev cache of ../../real-traffic/dev60_2026-12-23/cache_split.py):
    PYTHONPATH=<tree> python mode_losses.py IDS_FILE OUT.json [WORKERS]
"""
import sys, os, json, pickle, collections
os.environ.setdefault("OMP_NUM_THREADS", "1")
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
import numpy as np

K4 = 40  # 4 s on the 0.1 s grid


def one(sid):
    import torch; torch.set_num_threads(1)
    from gcpgp_opt.planners.registry import build_planner
    from gcpgp_opt.sim.history import SimulationMode
    from gcpgp_opt.sim.simulator import simulate
    from gcpgp_opt.opt.candidates import CandidateKind
    s = pickle.loads(Path(f"/tmp/d13/dev/{sid}.bin").read_bytes())
    pl = build_planner("gcpgp-opt")
    w = {n: getattr(pl.config.cost.weights, n) for n in ("progress", "ttc", "comfort", "speed_limit", "route_deviation", "mode_probability", "consistency")}
    wsum = sum(w.values())
    out = collections.Counter(); ratios = {"mode": [], "rule_based": [], "best_mode": [], "best_rule_based": []}
    orig = pl.compute_planner_trajectory
    it = [0]
    t0 = int(np.argmin(np.abs(s.ego.time_s)))
    exp4 = float(np.sum(np.hypot(np.diff(s.ego.x[t0:t0 + K4 + 1]), np.diff(s.ego.y[t0:t0 + K4 + 1]))))
    def wrap(inp):
        t = orig(inp)
        c, sc, se = pl.last_candidates, pl.last_scores, pl.last_selection
        rep = pl.step_report()
        out["steps"] += 1
        out["origin." + max(("learned", "rule_based", "emergency"), key=lambda o: rep.get(f"origin.{o}", 0.0))] += 1
        modes = np.flatnonzero(c.kind == int(CandidateKind.PREDICTOR))
        if it[0] == 0 and exp4 > 2.0 and len(s.ego.x) > t0 + K4:
            travel = np.sum(np.hypot(np.diff(c.x[:, :K4 + 1], axis=1), np.diff(c.y[:, :K4 + 1], axis=1)), axis=1) / exp4
            rb = np.flatnonzero(c.kind == int(CandidateKind.RULE_BASED))
            ratios["mode"] += travel[modes].tolist(); ratios["rule_based"] += travel[rb].tolist()
            if modes.size: ratios["best_mode"].append(float(travel[modes[np.argmax(sc.score[modes])]]))
            if rb.size: ratios["best_rule_based"].append(float(travel[rb[np.argmax(sc.score[rb])]]))
        it[0] += 1
        if not modes.size:
            out["no_modes"] += 1; return t
        m = int(modes[np.argmax(sc.score[modes])]); j = se.index
        if int(c.kind[j]) == int(CandidateKind.PREDICTOR):
            out["mode_selected"] += 1; return t
        out["mode_lost_to." + CandidateKind(int(c.kind[j])).name.lower()] += 1
        if sc.score[m] <= 0:
            out["lost.gate." + "+".join(sorted(n for n, g in sc.gates.items() if g[m] <= 0))] += 1
        elif sc.score[m] >= sc.score[j]:
            out["lost.hysteresis"] += 1
        elif sc.gate[m] < sc.gate[j]:
            out["lost.partial_gate." + "+".join(sorted(n for n, g in sc.gates.items() if g[m] < 1))] += 1
        else:
            d = {n: w[n] * (sc.terms[n][m] - sc.terms[n][j]) / wsum for n in w}
            out["lost.term." + max(d, key=d.get)] += 1
        return t
    pl.compute_planner_trajectory = wrap
    simulate(s, pl, SimulationMode.CLOSED_LOOP_NONREACTIVE)
    return sid, dict(out), ratios


if __name__ == "__main__":
    ids = [l.strip() for l in open(sys.argv[1]) if l.strip()]
    with ProcessPoolExecutor(int(sys.argv[3]) if len(sys.argv) > 3 else 2) as ex:
        rows = list(ex.map(one, ids))
    tot = collections.Counter(); rat = collections.defaultdict(list)
    for _, c, r in rows:
        tot.update(c)
        for k, v in r.items(): rat[k] += v
    summary = {"egos": len(rows), "counts": dict(sorted(tot.items())),
               "travel_4s_over_recorded": {k: {"n": len(v), "median": float(np.median(v)) if v else None,
                                               "p25": float(np.percentile(v, 25)) if v else None,
                                               "p75": float(np.percentile(v, 75)) if v else None,
                                               "share_below_0.9": float(np.mean(np.asarray(v) < 0.9)) if v else None} for k, v in rat.items()}}
    json.dump({"summary": summary, "per_ego": {sid: c for sid, c, _ in rows}}, open(sys.argv[2], "w"), indent=1)
    print(json.dumps(summary, indent=1))
