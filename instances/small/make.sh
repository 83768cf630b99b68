#!/usr/bin/env bash
# Regenerates every instance of instances/small (run from the repository root).
# 8-12 tasks, 2-4 AGVs; warehouse grids mostly, some graph and euclidean maps; soft balance mostly.
set -euo pipefail
G="hybrid-sched generate --out-dir instances/small"
W1="--map warehouse --rows 12 --cols 16 --release-horizon 40"
W2="--map warehouse --rows 16 --cols 20 --release-horizon 50"
W3="--map warehouse --rows 20 --cols 20 --release-horizon 60"
GR="--map graph --nodes 20 --extent 50 --release-horizon 60"
EU="--map euclidean --nodes 15 --extent 50 --release-horizon 60"
$G $W1 --tasks 8  --agvs 2 --seed 100 --name small-01-wh12x16-t8a2
$G $W1 --tasks 8  --agvs 3 --seed 101 --zeta 1.2 --name small-02-wh12x16-t8a3
$G $W1 --tasks 10 --agvs 3 --seed 102 --storage-fraction 0.4 --name small-03-wh12x16-t10a3-storage
$G $W1 --tasks 10 --agvs 2 --seed 103 --k 2 --zeta 1.2 --penalty-a 2 --penalty-b 2 --name small-04-wh12x16-t10a2-k2
$G $W1 --tasks 12 --agvs 4 --seed 104 --return-to-start --name small-05-wh12x16-t12a4-return
$G $W2 --tasks 8  --agvs 2 --seed 105 --w-mean-completion 0.5 --name small-06-wh16x20-t8a2-meancompl
$G $W2 --tasks 10 --agvs 3 --seed 106 --speed 0.8,1.2 --name small-07-wh16x20-t10a3-speeds
$G $W2 --tasks 10 --agvs 4 --seed 107 --available-at 0,15 --storage-fraction 0.5 --name small-08-wh16x20-t10a4-avail
$G $W2 --tasks 12 --agvs 3 --seed 108 --deadlines hard --tightness 4,8 --name small-09-wh16x20-t12a3-harddue
$G $W2 --tasks 12 --agvs 2 --seed 109 --weight 1,3 --name small-10-wh16x20-t12a2-weights
$G $W3 --tasks 8  --agvs 4 --seed 110 --zeta 1.2 --k 2 --penalty-a 2 --penalty-b 2 --name small-11-wh20x20-t8a4-paperlike
$G $W3 --tasks 10 --agvs 3 --seed 111 --zeta 1.2 --k 2 --penalty-a 2 --penalty-b 2 --name small-12-wh20x20-t10a3-paperlike
$G $W3 --tasks 12 --agvs 4 --seed 112 --balance hard --zeta 1.5 --name small-13-wh20x20-t12a4-hardbal
$G $W3 --tasks 12 --agvs 3 --seed 113 --max-distance 150 --w-distance 0.1 --name small-14-wh20x20-t12a3-range
$G $W3 --tasks 9  --agvs 2 --seed 114 --balance off --return-to-start --name small-15-wh20x20-t9a2-baloff
$G $GR --tasks 8  --agvs 2 --seed 115 --name small-16-graph-t8a2
$G $GR --tasks 10 --agvs 3 --seed 116 --one-way 0.2 --detour 1,1.3 --name small-17-graph-t10a3-oneway
$G $GR --tasks 12 --agvs 4 --seed 117 --k 2 --zeta 1.2 --name small-18-graph-t12a4-k2
$G $EU --tasks 8  --agvs 3 --seed 118 --name small-19-euclid-t8a3
$G $EU --tasks 10 --agvs 2 --seed 119 --w-distance 0.05 --deadlines off --name small-20-euclid-t10a2-nodue
$G $EU --tasks 12 --agvs 3 --seed 120 --speed 0.8,1.2 --return-to-start --name small-21-euclid-t12a3-return
$G $W2 --tasks 11 --agvs 3 --seed 121 --shelf-density 0.35 --storage-fraction 0.3 --name small-22-wh16x20-t11a3-dense
