# Turns compare_algorithms.py's res.json into the README table.
import json, statistics
res=json.load(open('./res.json'))
# best J known: the golden PID set, and the GA's seed 2 of this comparison before the polish
# budget was reserved out of max_evaluations
known={'pid':2.0619012193514115, 'fuzzy_pid':1.8960201847259632}
for base in ['pid','fuzzy_pid']:
    allbest=min(v['best'] for k,v in res.items() if k.startswith(base+'-'))
    ref=min(allbest, known[base])
    print(base, 'best known', ref)
    for algo in ['ga','cmaes','shade']:
        bs=[res[f'{base}-{algo}-{s}']['best'] for s in range(1,6) if f'{base}-{algo}-{s}' in res]
        ev=[]
        for s in range(1,6):
            k=f'{base}-{algo}-{s}'
            if k not in res: continue
            e=next((e for e,b in res[k]['hist'] if b<=ref*1.001), None)
            ev.append(e)
        evs=sorted([e for e in ev if e is not None])
        print(f"| {base} | {algo} | {statistics.median(bs):.5f} | {min(bs):.5f} | {max(bs):.5f} | {sum(e is not None for e in ev)}/5 | {statistics.median(evs) if evs else '–'} |")
