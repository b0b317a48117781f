#!/usr/bin/env python3
"""An mrtune external-objective worker serving one COCO/BBOB problem.

argv: the suite's instance string ("instances: 1-5"), its options ("dimensions: 5") and the
problem index in that suite. Answers {"id", "cost"} with cost = f(x) - f_opt, so "solved to 1e-8" is cost <= 1e-8.
"""
import json
import sys

import cocoex

suite = cocoex.Suite("bbob", sys.argv[1], sys.argv[2])
problem = suite[int(sys.argv[3])]
for line in sys.stdin:
    req = json.loads(line)
    f = problem(req["genes"])
    hit = 1.0 if problem.final_target_hit else 0.0
    print(json.dumps({"id": req["id"], "cost": f, "metrics": {"hit": hit}}), flush=True)
