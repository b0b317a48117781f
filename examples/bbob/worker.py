#!/usr/bin/env python3
"""An mrtune external-objective worker serving one COCO/BBOB problem.

argv: the suite's instance string ("instances: 1-5"), its options ("dimensions: 5"), the
problem index in that suite, and a file to write the evaluation count of the first hit to.
Answers {"id", "cost"} with cost = f(x), or -1e300 once the final target f_opt + 1e-8 is hit
(this cocoex does not expose f_opt), so that `target_cost = -1e299` ends the run at its first
hit.
"""
import json
import sys

import cocoex

suite = cocoex.Suite("bbob", sys.argv[1], sys.argv[2])
problem = suite[int(sys.argv[3])]
count, first_hit, best = 0, None, float("inf")
for line in sys.stdin:
    req = json.loads(line)
    f = problem(req["genes"])
    count += 1
    best = min(best, f)
    if problem.final_target_hit:
        if first_hit is None:
            first_hit = count
        f = -1e300
    print(json.dumps({"id": req["id"], "cost": f}), flush=True)
    if len(sys.argv) > 4:
        with open(sys.argv[4], "w") as out:
            json.dump({"evaluations": count, "first_hit": first_hit, "best": best}, out)
