#!/usr/bin/env bash
# Regenerates every instance of instances/tiny (run from the repository root).
# Each line is one `hybrid-sched generate` call; the name says map, sizes and what it exercises.
set -euo pipefail
G="hybrid-sched generate --out-dir instances/tiny"
WH="--map warehouse --rows 8 --cols 10 --stations 3 --release-horizon 20"
GR="--map graph --nodes 12 --extent 30 --release-horizon 20"
EU="--map euclidean --nodes 10 --extent 30 --release-horizon 20"
$G $WH --tasks 3 --agvs 1 --seed 0 --name tiny-01-wh-t3a1
$G $WH --tasks 4 --agvs 2 --seed 1 --name tiny-02-wh-t4a2
$G $WH --tasks 5 --agvs 2 --seed 2 --balance hard --zeta 1.3 --name tiny-03-wh-t5a2-hardbal
$G $WH --tasks 6 --agvs 2 --seed 3 --balance off --k 2 --name tiny-04-wh-t6a2-baloff-k2
$G $WH --tasks 5 --agvs 3 --seed 4 --return-to-start --name tiny-05-wh-t5a3-return
$G --map warehouse --rows 10 --cols 10 --release-horizon 20 --tasks 6 --agvs 3 --seed 5 --k 2 --zeta 1.2 \
   --penalty-a 2 --penalty-b 2 --name tiny-06-wh-t6a3-paperlike
$G $WH --tasks 4 --agvs 2 --seed 6 --deadlines hard --tightness 3,5 --name tiny-07-wh-t4a2-harddue
$G $WH --tasks 4 --agvs 2 --seed 7 --speed 0.5,1.5 --name tiny-08-wh-t4a2-speeds
$G $WH --tasks 4 --agvs 2 --seed 8 --max-distance 40 --name tiny-09-wh-t4a2-range
$G $WH --tasks 5 --agvs 1 --seed 9 --w-makespan 0 --w-mean-completion 1 --name tiny-10-wh-t5a1-meancompl
$G $WH --tasks 4 --agvs 3 --seed 10 --available-at 0,20 --storage-fraction 0.5 --name tiny-11-wh-t4a3-avail-storage
$G $WH --tasks 6 --agvs 3 --seed 11 --balance hard --zeta 1.5 --w-mean-completion 0.5 --deadlines off \
   --name tiny-12-wh-t6a3-hardbal-nodue
$G $GR --tasks 3 --agvs 1 --seed 12 --name tiny-13-graph-t3a1
$G $GR --tasks 4 --agvs 2 --seed 13 --one-way 0.3 --detour 1,1.4 --name tiny-14-graph-t4a2-oneway
$G $GR --tasks 5 --agvs 2 --seed 14 --k 2 --balance hard --zeta 1.5 --name tiny-15-graph-t5a2-hardbal-k2
$G $GR --tasks 6 --agvs 1 --seed 15 --weight 1,3 --name tiny-16-graph-t6a1-weights
$G $GR --tasks 5 --agvs 3 --seed 16 --return-to-start --speed 0.8,1.2 --name tiny-17-graph-t5a3-return-speeds
$G $EU --tasks 3 --agvs 2 --seed 17 --name tiny-18-euclid-t3a2
$G $EU --tasks 4 --agvs 2 --seed 18 --weight 1,3 --k 2 --name tiny-19-euclid-t4a2-k2
$G $EU --tasks 5 --agvs 2 --seed 19 --deadlines off --w-distance 0.1 --name tiny-20-euclid-t5a2-nodue-dist
$G $EU --tasks 6 --agvs 2 --seed 20 --balance off --return-to-start --name tiny-21-euclid-t6a2-baloff-return
$G $EU --tasks 5 --agvs 3 --seed 21 --max-distance 40 --w-distance 0.05 --name tiny-22-euclid-t5a3-range
# Proven infeasible: with hard balance and zeta 1, an idle AGV (T_a = 0 < T_max) always breaks T_max <= T_avg.
$G $WH --tasks 2 --agvs 3 --seed 22 --balance hard --zeta 1 --name tiny-23-wh-t2a3-infeasible-balance
# Proven infeasible: due < release + own minimum service time for every task (tightness below 1).
$G $GR --tasks 4 --agvs 2 --seed 23 --deadlines hard --tightness 0.5,0.9 --name tiny-24-graph-t4a2-infeasible-due
