import json,csv,sys
ref={r['instance']:float(r['optimal_objective']) for r in csv.DictReader(open(sys.argv[1]))}
for d in sys.argv[2:]:
    rows=[json.loads(l) for l in open(d+'/results.jsonl')]
    for solver in sorted({r['solver'] for r in rows}):
        rs=[r for r in rows if r['solver']==solver]
        g=[(r['objective']-ref[r['instance']])/abs(ref[r['instance']])*100 for r in rs]
        print(d, solver, len(g), 'mean %.3f max %.2f optimal %d' % (sum(g)/len(g), max(g), sum(r['status']=='optimal' for r in rs)), [round(x,1) for x in g if x>0.01])
