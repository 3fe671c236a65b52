"""Where a run loses its CLS points: multiplier failures, else each weighted metric's share (nuPlan weights), in points of
the mean over egos. Usage: python loss.py NAME [NAME ...] (reads /tmp/d13/res_NAME.json)"""
import json, sys, collections
for name in sys.argv[1:]:
    r = json.load(open(f"/tmp/d13/res_{name}.json"))
    n = len(r); loss = collections.Counter(); cnt = collections.Counter()
    mult = ["no_at_fault_collisions","drivable_area_compliance","driving_direction_compliance","ego_is_making_progress"]
    w = {"ego_progress_along_expert_route":5,"time_to_collision_within_bound":5,"speed_limit_compliance":4,"ego_is_comfortable":2}
    for k,v in r.items():
        m = v["metrics"]; s = 100*(1-v["score"])
        hit = [x for x in mult if m.get(x,1) < 1]
        if hit:
            loss["mult:"+"+".join(hit)] += s; cnt["mult:"+"+".join(hit)] += 1
        else:
            # weighted: attribute by weight*(1-m)
            tot = sum(w.values())
            for x,wx in w.items():
                l = 100*wx*(1-m[x])/tot
                if l>1e-9: loss[x]+=l; cnt[x]+=1
    print(name, "mean score", round(100*sum(v["score"] for v in r.values())/n,2))
    for k,v in loss.most_common(): print(f"  {k:60s} {v/n:6.3f} pts  n={cnt[k]}")
