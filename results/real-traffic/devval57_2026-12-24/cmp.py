import sys, json, random
a = json.load(open(f"/tmp/d13/res_{sys.argv[1]}.json")); b = json.load(open(f"/tmp/d13/res_{sys.argv[2]}.json"))
k = int(sys.argv[3]) if len(sys.argv) > 3 else 10
ids = sorted(set(a) & set(b))
d = [100*(b[i]["score"] - a[i]["score"]) for i in ids]
m = sum(d)/len(d)
rng = random.Random(0); bs = sorted(sum(rng.choice(d) for _ in d)/len(d) for _ in range(5000))
print(f"n={len(ids)} A={100*sum(a[i]['score'] for i in ids)/len(ids):.2f} B={100*sum(b[i]['score'] for i in ids)/len(ids):.2f} diff={m:+.2f} [{bs[125]:+.2f},{bs[-126]:+.2f}] W{sum(x>0.01 for x in d)} L{sum(x<-0.01 for x in d)}")
order = sorted(range(len(ids)), key=lambda j: d[j])
for j in order[:k] + order[-k:]:
    i = ids[j]
    print(f"{d[j]:+7.2f} {i} {a[i]['type']} A={100*a[i]['score']:.1f} B={100*b[i]['score']:.1f}")
