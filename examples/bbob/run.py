#!/usr/bin/env python3
"""COCO/BBOB solved fractions for mrtune's algorithms (through `mrtune tune` with an external
objective) and pycma's IPOP-CMA-ES, at a budget of 1000·d evaluations, target f_opt + 1e-8.

    python3 -m venv .venv && .venv/bin/pip install coco-experiment cma
    .venv/bin/python examples/bbob/run.py --dims 5,10 --instances 1-5

Prints one line per (algorithm, dimension) with the solved fraction, and writes
bbob-results.json. Needs `cargo build --release` first (or MRTUNE=path/to/mrtune).
"""
import argparse, json, os, subprocess, sys, tempfile
import cocoex, cma, numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
MRTUNE = os.environ.get("MRTUNE", os.path.join(ROOT, "target", "release", "mrtune"))
WORKER = os.path.join(ROOT, "examples", "bbob", "worker.py")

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
    "cmaes": lambda d, budget: ("[optimizer]\nkind = \"cmaes\"\nsigma0 = 0.2\n",
                                f"[ga]\npopulation = {4 + int(3 * np.log(d))}\n"),
    "shade": lambda d, budget: ("[optimizer]\nkind = \"shade\"\n", "[ga]\npopulation = 50\n"),
}


def run_mrtune(algo, inst, opts, index, d, budget, tmp):
    genome = "\n".join(f"x{i:02d} = {{ lo = -5.0, hi = 5.0 }}" for i in range(d))
    optimizer, ga = ALGOS[algo](d, budget)
    cfg = f"""objective = {{ kind = "command", command = ["{sys.executable}", "{WORKER}", "{inst}", "{opts}", "{index}"], workers = 1, timeout_s = 60 }}
seed = {index + 1}
warm_start = false

{optimizer}
[genome]
{genome}

{ga}
[ga.termination]
max_evaluations = {budget}

[output]
plots = false
checkpoint_every = 1000000
"""
    path = os.path.join(tmp, f"{algo}-{index}.toml")
    with open(path, "w") as f:
        f.write(cfg)
    out = os.path.join(tmp, f"out-{algo}-{index}")
    r = subprocess.run([MRTUNE, "tune", path, "--out", out, "--threads", "1"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    best = json.load(open(os.path.join(out, "best.json")))
    return best["metrics"].get("hit", 0.0) == 1.0, best["evaluations"]


def run_pycma(problem, d, budget, seed):
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-4, 4, d)
    res = cma.fmin(problem, x0, 2.0, {"bounds": [-5, 5], "maxfevals": budget, "verbose": -9,
                                      "seed": seed}, restarts=9, incpopsize=2)
    return bool(problem.final_target_hit), res[3]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dims", default="5")
    ap.add_argument("--instances", default="1-5")
    ap.add_argument("--algos", default="ga,ga-local,cmaes,shade,pycma")
    a = ap.parse_args()
    results = {}
    for d in [int(x) for x in a.dims.split(",")]:
        inst, opts = f"instances: {a.instances}", f"dimensions: {d}"
        suite = cocoex.Suite("bbob", inst, opts)
        budget = 1000 * d
        with tempfile.TemporaryDirectory() as tmp:
            for algo in a.algos.split(","):
                solved, n = 0, 0
                for index in range(len(suite)):
                    if algo == "pycma":
                        hit, _ = run_pycma(suite[index], d, budget, index + 1)
                    else:
                        hit, _ = run_mrtune(algo, inst, opts, index, d, budget, tmp)
                    n += 1
                    solved += hit
                    results.setdefault(f"{algo}-{d}", []).append(
                        {"problem": suite[index].id, "solved": bool(hit)})
                print(f"{algo} {d}-D: solved {solved}/{n} = {100 * solved / n:.0f} %", flush=True)
    json.dump(results, open("bbob-results.json", "w"))


if __name__ == "__main__":
    main()
