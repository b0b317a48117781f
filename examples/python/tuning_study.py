#!/usr/bin/env python3
"""Each algorithm on a shipped tuning config over several seeds at one evaluation budget:
median, best and worst J, and the evaluations each seed needed to come within 0.1 % of the
best J any run found, and each run's wall time (one thread per run; the end-of-run checks
included) (docs/algorithms.md, "Search algorithms"). Needs `cargo build --release` (or MRTUNE).

    python3 examples/python/tuning_study.py fuzzy_pid --evals 2400 --seeds 1-5 [--jobs 2]

Variants: `shipped` (the config exactly as shipped, at --evals), `ga` (the config's own [ga]
operators and polish, without restarts), `ga-local` (self-adaptive
mutation, relative stall rule, 50 % of the budget to the local CMA-ES phase), `cmaes`, `shade`.
`--wide` replaces the genome bounds by the widened ones of `configs/<name>.toml` (no-op when
the config already ships them). Writes study-<config>.json next to the working folder.
"""
import argparse, csv, json, os, re, subprocess, statistics, time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
B = os.environ.get("MRTUNE", os.path.join(ROOT, "target", "release", "mrtune"))

GA_LOCAL = {
    "mutation": 'mutation = { kind = "self-adaptive", sigma0 = 0.1, rate = 0.1 }',
    "stall": 'stall = { generations = 10, fraction = 0.3, sigma = 0.05, relative = 1e-3 }',
    "polish": 'polish = { kind = "cmaes", share = 0.5, sigma = 0.05 }',
}


def make_config(base, algo, evals, pop, out_dir, overrides):
    t = open(os.path.join(ROOT, "configs", f"{base}.toml")).read()
    t = t.replace('"../objectives/', '"' + os.path.join(ROOT, "objectives") + "/")
    t = t.replace('"rig.toml"', '"' + os.path.join(ROOT, "configs", "rig.toml") + '"')
    t = re.sub(r"(?m)^max_generations = \d+", "max_generations = 100000", t)
    t = re.sub(r"(?m)^max_evaluations = \d+.*\n", "", t)
    t = t.replace("[ga.termination]", f"[ga.termination]\nmax_evaluations = {evals}")
    t = t.replace("plots = true", "plots = false")
    if algo == "shipped":
        p = os.path.join(out_dir, f"{base}-{algo}.toml")
        open(p, "w").write(t)
        return p
    t = re.sub(r'(?m)^\[optimizer\]\nkind = "\w+"\n', "", t)
    # the other variants are single runs of one algorithm
    t = re.sub(r"(?m)^restarts = .*\n", "", t)
    if algo == "ga-local":
        for key, line in GA_LOCAL.items():
            if re.search(rf"(?m)^{key} = .*$", t):
                t = re.sub(rf"(?m)^{key} = .*$", line, t)
            else:
                t = t.replace("[ga]\n", f"[ga]\n{line}\n", 1)
    elif algo == "ga":
        pass
    else:
        t = re.sub(r"(?m)^polish = .*\n", "", t)
        t = t.replace("[genome]", f'[optimizer]\nkind = "{algo}"\n\n[genome]', 1)
    if pop:
        t = re.sub(r"(?m)^population = \d+", f"population = {pop}", t, count=1)
    for k, v in overrides.items():
        t = re.sub(rf"(?m)^{k} = .*$", f"{k} = {v}", t)
    p = os.path.join(out_dir, f"{base}-{algo}.toml")
    open(p, "w").write(t)
    return p


def run(args):
    cfg, out, seed = args
    subprocess.run(["rm", "-rf", out])
    t0 = time.perf_counter()
    r = subprocess.run([B, "tune", cfg, "--out", out, "--seed", str(seed), "--threads", "1"],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-1500:])
    hist = [(int(h["evaluations"]), float(h["best_cost"]))
            for h in csv.DictReader(open(os.path.join(out, "history.csv")))]
    best = json.load(open(os.path.join(out, "best.json")))
    return {"seed": seed, "best": best["objective"]["cost"], "evaluations": best["evaluations"],
            "hist": hist, "wall_s": wall}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("--evals", type=int, required=True)
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--algos", default="ga,ga-local,cmaes,shade")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[],
                    help="override a config line, e.g. --set 'kp_s={ lo = 0.0, hi = 100.0 }'")
    a = ap.parse_args()
    lo, hi = (int(x) for x in a.seeds.split("-"))
    seeds = range(lo, hi + 1)
    overrides = dict(s.split("=", 1) for s in a.set)
    work = os.path.abspath(f"study-{a.config}")
    os.makedirs(work, exist_ok=True)
    pops = {"cmaes": 12}
    jobs = []
    for algo in a.algos.split(","):
        cfg = make_config(a.config, algo, a.evals, pops.get(algo), work, overrides)
        for s in seeds:
            jobs.append((algo, (cfg, os.path.join(work, f"out-{algo}-{s}"), s)))
    with ThreadPoolExecutor(a.jobs) as ex:
        results = list(ex.map(lambda j: (j[0], run(j[1])), jobs))
    res = {}
    for algo, r in results:
        res.setdefault(algo, []).append(r)
    best_known = min(r["best"] for rs in res.values() for r in rs)
    print(f"{a.config}, {a.evals} evaluations, seeds {a.seeds}; best J found {best_known:.5f}")
    print("| algorithm | median J | best J | worst J | seeds within 1 % | evaluations to 0.1 % (median) | wall s per run (median) |")
    print("|---|---|---|---|---|---|---|")
    for algo, rs in res.items():
        js = sorted(r["best"] for r in rs)
        within = sum(j <= best_known * 1.01 for j in js)
        to = []
        for r in rs:
            hit = next((e for e, c in r["hist"] if c <= best_known * 1.001), None)
            if hit is None and r["best"] <= best_known * 1.001:
                hit = r["evaluations"]  # reached by the final Nelder–Mead polish
            to.append(hit)
        hits = sorted(x for x in to if x is not None)
        med = f"{statistics.median(hits):.0f} ({len(hits)}/{len(rs)} seeds)" if hits else f"– (0/{len(rs)})"
        wall = statistics.median(r["wall_s"] for r in rs)
        print(f"| {algo} | {statistics.median(js):.5f} | {js[0]:.5f} | {js[-1]:.5f} | {within}/{len(js)} | {med} | {wall:.1f} |")
    json.dump({"best_known": best_known, "results": res},
              open(os.path.join(work, "study.json"), "w"))


if __name__ == "__main__":
    main()
