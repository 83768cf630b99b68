import sys, time, csv, glob, numpy as np
from hybrid_sched.instance import load_instance
from solvers.local_search import improve
from solvers.rule import dispatch_shortest_first
from hybrid_sched.evaluator import evaluate
ref={r['instance']:float(r['optimal_objective']) for r in csv.DictReader(open('instances/tuning/small/optima.csv'))}
Ts=[0.25,0.5,1.0,1.5]
gaps={T:[] for T in Ts}
for p in sorted(glob.glob('instances/tuning/small/*.json')):
    ci=load_instance(p); name=p.split('/')[-1][:-5]
    r=dispatch_shortest_first(ci)
    row=[]
    for T in Ts:
        out=improve(ci, r, time.monotonic()+T, np.random.default_rng(0))
        g=(evaluate(ci,out).objective-ref[name])/abs(ref[name])*100
        gaps[T].append(g); row.append(round(g,2))
    if max(row)>0.01: print(name,row)
for T in Ts: print(T, 'mean',round(np.mean(gaps[T]),3),'max',round(max(gaps[T]),2), 'at opt', sum(g<1e-6 for g in gaps[T]))
