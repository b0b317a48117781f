#!/usr/bin/env python3
"""Drive `mrtune eval` from Python: a plain loop and scipy's Nelder-Mead (if installed).

    python3 examples/python/drive_eval.py configs/quick.toml
"""
import json
import subprocess
import sys

config = sys.argv[1] if len(sys.argv) > 1 else "configs/quick.toml"
cmd = ["cargo", "run", "--release", "-q", "--", "eval", config]
proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def cost(params, _id=[0]):
    _id[0] += 1
    proc.stdin.write(json.dumps({"id": _id[0], "params": params}) + "\n")
    proc.stdin.flush()
    ans = json.loads(proc.stdout.readline())
    if ans.get("error"):
        raise ValueError(ans["error"])
    return ans["cost"] if ans["feasible"] else float("inf")


# a plain loop over Ki
for ki in (500.0, 1000.0, 2000.0, 4000.0):
    print(f"kp=10 ki={ki:6.0f}  J={cost({'kp': 10.0, 'ki': ki}):.5f}")

try:
    from scipy.optimize import minimize

    res = minimize(lambda p: cost({"kp": min(max(p[0], 0.0), 30.0), "ki": min(max(p[1], 10.0), 5000.0)}),
                   x0=[10.0, 2000.0], method="Nelder-Mead", options={"maxfev": 60})
    print("scipy Nelder-Mead:", res.x, res.fun)
except ImportError:
    print("scipy not installed; the plain loop above is the whole example")
proc.stdin.close()
proc.wait()
