#!/usr/bin/env python3
"""COCO/BBOB solved fractions and ERT for mrtune's algorithms (through `mrtune tune` with an
external objective) and pycma's IPOP- and BIPOP-CMA-ES, at a budget of 1000·d evaluations,
final target f_opt + 1e-8.

    python3 -m venv .venv && .venv/bin/pip install coco-experiment cma
    .venv/bin/python examples/bbob/run.py --dims 5,10 --instances 1-5

Prints, per (algorithm, dimension), the solved fraction and the ERT to the final target per
function group (separable f1–5, moderate f6–9, ill-conditioned f10–14, multi-modal f15–19,
weakly structured f20–24): ERT = evaluations spent over all runs of the group (to the first
hit, or the whole budget) / runs that hit. Writes bbob-results.json with every run. Needs
`cargo build --release` first (or MRTUNE=path/to/mrtune). `--jobs 2` runs two problems at
once (each run is serial; the results do not depend on it).
"""
import argparse, json, os, subprocess, sys, tempfile
from concurrent.futures import ThreadPoolExecutor
import cocoex, cma, numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
MRTUNE = os.environ.get("MRTUNE", os.path.join(ROOT, "target", "release", "mrtune"))
WORKER = os.path.join(ROOT, "examples", "bbob", "worker.py")
GROUPS = [("separable", 1, 5), ("moderate", 6, 9), ("ill-cond", 10, 14),
          ("multi-modal", 15, 19), ("weak-struct", 20, 24)]


def cmaes(extra="", factor=1):
    return lambda d, budget: (f"[optimizer]\nkind = \"cmaes\"\nsigma0 = 0.2\n{extra}",
                              f"[ga]\npopulation = {factor * (4 + int(3 * np.log(d)))}\n")


# (optimizer table, ga table) per algorithm
ALGOS = {
    # the baseline: configs/pid.toml operators with 10 % of the budget to the polish
    "ga": lambda d, budget: ("", f"""[ga]
population = 40
elitism = 2
selection = {{ kind = "tournament", size = 3 }}
crossover = {{ kind = "sbx", probability = 0.8, eta = 15.0 }}
mutation = {{ kind = "gaussian", sigma = 0.1, rate = 0.1 }}
polish = {{ kind = "nelder-mead", max_evaluations = {budget // 10} }}
"""),
    # the improved GA: self-adaptive mutation, stall judged by relative improvement, and
    # 80 % of the budget to the restarted local CMA-ES phase
    "ga-local": lambda d, budget: ("", """[ga]
population = 40
elitism = 2
selection = { kind = "tournament", size = 3 }
crossover = { kind = "sbx", probability = 0.8, eta = 15.0 }
mutation = { kind = "self-adaptive", sigma0 = 0.1, rate = 0.1 }
stall = { generations = 10, fraction = 0.3, sigma = 0.05, relative = 1e-3 }
polish = { kind = "cmaes", share = 0.8, sigma = 0.05 }
"""),
    # the shipped defaults
    "cmaes": cmaes(),
    # single options against the defaults (for the measurements in docs/algorithms.md)
    "cmaes-ipop": cmaes('restarts = "ipop"\n'),
    "cmaes-passive": cmaes("active = false\n"),
    "cmaes-reflect": cmaes('bounds = "reflect"\n'),
    "cmaes-bipop-passive-reflect": cmaes('active = false\nbounds = "reflect"\n'),
    "cmaes-old": cmaes('restarts = "ipop"\nactive = false\nbounds = "reflect"\n'),
    # a larger first population (the λ default's alternative)
    "cmaes-2lambda": cmaes(factor=2),
    "shade": lambda d, budget: ("[optimizer]\nkind = \"shade\"\n", "[ga]\npopulation = 50\n"),
}


def run_mrtune(algo, inst, opts, index, d, budget, tmp):
    genome = "\n".join(f"x{i:02d} = {{ lo = -5.0, hi = 5.0 }}" for i in range(d))
    optimizer, ga = ALGOS[algo](d, budget)
    count = os.path.join(tmp, f"count-{algo}-{index}.json")
    cfg = f"""objective = {{ kind = "command", command = ["{sys.executable}", "{WORKER}", "{inst}", "{opts}", "{index}", "{count}"], workers = 1, timeout_s = 60 }}
seed = {index + 1}
warm_start = false

{optimizer}
[genome]
{genome}

{ga}
[ga.termination]
max_evaluations = {budget}
target_cost = -1e299

[output]
plots = false
checkpoint_every = 1000000
"""
    path = os.path.join(tmp, f"{algo}-{index}.toml")
    with open(path, "w") as f:
        f.write(cfg)
    out = os.path.join(tmp, f"out-{algo}-{index}")
    r = subprocess.run([MRTUNE, "tune", path, "--out", out, "--threads", "1"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    c = json.load(open(count))
    return c["first_hit"], min(c["evaluations"], budget)


class Budget(Exception):
    pass


def run_pycma(problem, d, budget, seed, bipop):
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-4, 4, d)
    state = {"n": 0, "hit": None}

    def f(x):
        if state["n"] >= budget:
            raise Budget()
        state["n"] += 1
        y = problem(x)
        if state["hit"] is None and problem.final_target_hit:
            state["hit"] = state["n"]
            raise Budget()  # the run ends at its first hit, as mrtune's does
        return y

    try:
        cma.fmin(f, x0, 2.0, {"bounds": [-5, 5], "maxfevals": budget, "verbose": -9,
                              "seed": seed},
                 restarts=9, incpopsize=2, bipop=bipop)
    except Budget:
        pass
    return state["hit"], min(state["n"], budget)


def one(algo, inst, opts, index, d, budget, tmp):
    suite = cocoex.Suite("bbob", inst, opts)
    problem = suite[index]
    if algo in ("pycma", "pycma-bipop"):
        hit, n = run_pycma(problem, d, budget, index + 1, algo == "pycma-bipop")
    else:
        hit, n = run_mrtune(algo, inst, opts, index, d, budget, tmp)
    fid = int(problem.id.split("_f")[1].split("_")[0])
    spent = hit if hit is not None else n
    return {"problem": problem.id, "f": fid, "solved": hit is not None, "spent": spent}


def ert(runs):
    hits = sum(r["solved"] for r in runs)
    return sum(r["spent"] for r in runs) / hits if hits else float("inf")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dims", default="5")
    ap.add_argument("--instances", default="1-5")
    ap.add_argument("--algos", default="cmaes,pycma,pycma-bipop")
    ap.add_argument("--functions", default="1-24")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="bbob-results.json")
    a = ap.parse_args()
    lo, hi = (int(x) for x in a.functions.split("-"))
    results = {}
    for d in [int(x) for x in a.dims.split(",")]:
        inst, opts = f"instances: {a.instances}", f"dimensions: {d}"
        suite = cocoex.Suite("bbob", inst, opts)
        todo = [i for i in range(len(suite))
                if lo <= int(suite[i].id.split("_f")[1].split("_")[0]) <= hi]
        budget = 1000 * d
        with tempfile.TemporaryDirectory() as tmp:
            for algo in a.algos.split(","):
                with ThreadPoolExecutor(a.jobs) as pool:
                    runs = list(pool.map(lambda i: one(algo, inst, opts, i, d, budget, tmp), todo))
                results[f"{algo}-{d}"] = runs
                solved = sum(r["solved"] for r in runs)
                groups = "  ".join(
                    f"{g} {ert([r for r in runs if a_ <= r['f'] <= b_]):.0f}"
                    for g, a_, b_ in GROUPS if any(a_ <= r["f"] <= b_ for r in runs))
                print(f"{algo} {d}-D: solved {solved}/{len(runs)} = {100 * solved / len(runs):.0f} %"
                      f"  ERT: {groups}", flush=True)
    json.dump(results, open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
