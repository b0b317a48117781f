# Runs each algorithm on configs/pid.toml and configs/fuzzy_pid.toml over 5 seeds at the GA's
# evaluation budget (README, "Search algorithms"); run from any folder after `cargo build --release` (or set MRTUNE). Writes res.json.

import subprocess, csv, re, sys, json, os
ROOT=os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
B=os.environ.get('MRTUNE', os.path.join(ROOT, 'target/release/mrtune'))
OUT=os.path.abspath('compare-out'); os.makedirs(OUT, exist_ok=True)
def cfg(base, algo, pop, evals, name):
    t=open(os.path.join(ROOT, f'configs/{base}.toml')).read()
    t=t.replace('"../objectives/','"'+os.path.join(ROOT,'objectives')+'/')
    t=re.sub(r'population = \d+', f'population = {pop}', t, count=1)
    t=re.sub(r'max_generations = \d+', 'max_generations = 100000', t)
    t=t.replace('[ga.termination]', f'[ga.termination]\nmax_evaluations = {evals}')
    t=t.replace('plots = true','plots = false')
    if algo!='ga':
        t=t.replace('[genome]', f'[optimizer]\nkind = "{algo}"\n\n[genome]',1)
    p=os.path.join(OUT, f'{name}.toml'); open(p,'w').write(t); return p
res={}
for base,evals in [('pid',950),('fuzzy_pid',2240)]:
    for algo,pop in [('ga',40),('cmaes',12),('shade',40)]:
        for seed in range(1,6):
            name=f'{base}-{algo}-{seed}'
            p=cfg(base,algo,pop,evals,f'{base}-{algo}')
            out=os.path.join(OUT, f'out-{name}')
            subprocess.run(['rm','-rf',out])
            r=subprocess.run([B,'tune',p,'--out',out,'--seed',str(seed)],capture_output=True,text=True)
            if r.returncode!=0: print(name, r.stderr[-500:]); continue
            hist=list(csv.DictReader(open(f'{out}/history.csv')))
            best=json.load(open(f'{out}/best.json'))['objective']['cost']
            res[name]={'best':best,'hist':[(int(h['evaluations']),float(h['best_cost'])) for h in hist]}
            print(name, best, flush=True)
json.dump(res,open('res.json','w'))
