#!/usr/bin/env python3
"""mrtune's NSGA-II against pymoo's NSGA-II on the same simulator and budget (docs/guide.md, "Pareto
fronts"): for each seed, `mrtune tune configs/pareto_pid.toml` with that seed, and pymoo's
NSGA-II (population 40, SBX η=15 p=0.9, polynomial mutation η=20, constrained domination,
duplicate elimination: its defaults) driving `mrtune eval` on the same genome, both stopped at
the same number of simulations. Reports the hypervolume of each final front against the
objective file's reference point, and the median over the seeds. mrtune's front is the
non-dominated set of its last parents and offspring; pymoo's is its final population's, and,
as an upper bound for pymoo, also the non-dominated set of every point it evaluated.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install pymoo numpy
    /tmp/venv/bin/python examples/python/pareto_vs_pymoo.py --seeds 1-5 [--evals 1200]

pymoo works on the genome in unit coordinates, mapped as mrtune maps them (linear, or log for
`ki`), so both search the same space. Needs `cargo build --release` (or MRTUNE=path).
"""
import argparse, csv, json, math, os, re, statistics, subprocess, tempfile

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.problem import Problem
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.optimize import minimize

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
B = os.environ.get("MRTUNE", os.path.join(ROOT, "target", "release", "mrtune"))
REF = (1.0, 1.0)


def config(seed, evals, tmp):
    t = open(os.path.join(ROOT, "configs", "pareto_pid.toml")).read()
    t = t.replace('"../objectives/', '"' + os.path.join(ROOT, "objectives") + "/")
    t = re.sub(r"(?m)^seed = \d+", f"seed = {seed}", t)
    t = re.sub(r"(?m)^max_evaluations = \d+", f"max_evaluations = {evals}", t)
    t = t.replace("plots = true", "plots = false")
    p = os.path.join(tmp, f"pareto-s{seed}.toml")
    open(p, "w").write(t)
    return p


def hv2(points, ref=REF):
    """Exact 2-D hypervolume (minimisation) of the points better than `ref`."""
    pts = sorted(p for p in points if p[0] < ref[0] and p[1] < ref[1])
    vol, y = 0.0, ref[1]
    for x, f2 in pts:
        if f2 < y:
            vol += (ref[0] - x) * (y - f2)
            y = f2
    return vol


def mrtune_run(cfg, tmp, seed):
    out = os.path.join(tmp, f"mrtune-s{seed}")
    subprocess.run([B, "tune", cfg, "--out", out], check=True, capture_output=True)
    # the whole front found: history.csv's last hypervolume (pareto.json reports a thinned
    # selection of at most `[pareto] members` of it)
    rows = list(csv.DictReader(open(os.path.join(out, "history.csv"))))
    front = json.load(open(os.path.join(out, "pareto.json")))
    return float(rows[-1]["hypervolume"]), front["front_size"]


class Tuning(Problem):
    """The genome of configs/pareto_pid.toml in unit coordinates, scored by `mrtune eval`."""

    def __init__(self, cfg):
        self.proc = subprocess.Popen([B, "eval", cfg], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        d = json.loads(subprocess.run([B, "eval", cfg, "--describe"], check=True,
                                      capture_output=True, text=True).stdout)
        self.genes = [g for g in d["genes"] if g.get("free", True)]
        self.evaluations = 0
        self.archive = []  # every feasible objective vector pymoo evaluated
        super().__init__(n_var=len(self.genes), n_obj=2, n_ieq_constr=1, xl=0.0, xu=1.0)

    def value(self, g, u):
        lo, hi = g["lo"], g["hi"]
        if g.get("scale") == "log":
            return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        return lo + u * (hi - lo)

    def _evaluate(self, X, out, *args, **kwargs):
        batch = [{"id": i, "params": {g["name"]: self.value(g, u) for g, u in zip(self.genes, x)}}
                 for i, x in enumerate(X)]
        self.proc.stdin.write(json.dumps(batch) + "\n")
        self.proc.stdin.flush()
        ans = json.loads(self.proc.stdout.readline())
        self.evaluations += len(X)
        out["F"] = np.array([a["objectives"] if a.get("objectives") else [math.inf, math.inf]
                             for a in ans])
        out["G"] = np.array([[a["violation"]] for a in ans])
        self.archive += [list(f) for f, a in zip(out["F"], ans) if a["violation"] == 0.0]


def pymoo_run(cfg, seed, evals):
    p = Tuning(cfg)
    algo = NSGA2(pop_size=40, crossover=SBX(prob=0.9, eta=15), mutation=PM(eta=20))
    res = minimize(p, algo, ("n_evals", evals), seed=seed, verbose=False)
    p.proc.stdin.close()
    p.proc.wait()
    F = [] if res.F is None else [list(f) for f in np.atleast_2d(res.F)]
    return hv2(F), len(F), p.evaluations, hv2(p.archive)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--evals", type=int, default=1200)
    a = ap.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(lo, hi + 1):
            cfg = config(seed, a.evals, tmp)
            m, mn = mrtune_run(cfg, tmp, seed)
            q, qn, qe, qa = pymoo_run(cfg, seed, a.evals)
            rows.append((seed, m, mn, q, qn, qe, qa))
            print(f"seed {seed}: mrtune HV {m:.6f} ({mn} members)   "
                  f"pymoo HV {q:.6f} ({qn} members, {qe} evaluations; "
                  f"{qa:.6f} over everything it evaluated)", flush=True)
    med = lambda k: statistics.median(r[k] for r in rows)
    print(f"median over {len(rows)} seeds: mrtune {med(1):.6f}, pymoo {med(3):.6f} "
          f"(final population), {med(6):.6f} (every point it evaluated)")


if __name__ == "__main__":
    main()
