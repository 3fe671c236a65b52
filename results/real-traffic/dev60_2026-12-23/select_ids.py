import pickle, random
from pathlib import Path
from gcpgp_opt.benchmark.runner import select_balanced
sc = [pickle.loads(p.read_bytes()) for p in sorted(Path("/tmp/d13/dev").glob("*.bin"))]
d200 = [s.scenario_id for s in select_balanced(sc, 200, 0)]
d60 = random.Random(1).sample(d200, 60)
open("/tmp/d13/dev200.txt","w").write("\n".join(d200)); open("/tmp/d13/dev60.txt","w").write("\n".join(d60))
open("/tmp/d13/dev140.txt","w").write("\n".join(i for i in d200 if i not in d60))
print(len(d200), len(d60))
