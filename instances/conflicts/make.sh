#!/usr/bin/env bash
# Rebuild the conflict-aware suite (see README.md). Run from the repository root.
set -euo pipefail
D=${MAPF_WAREHOUSE:-../shared/benchmarks/mapf_warehouse}
MAP=$D/warehouse-10-20-10-2-1.map
S=$D/scen-random/warehouse-10-20-10-2-1-random
HERE=instances/conflicts
OUT=${OUT:-$HERE}  # OUT=DIR writes the files elsewhere (to compare a rebuild)
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
avoid() { python "$HERE/avoid.py" "$@"; }
# MovingAI warehouse map: tasks from scenario rows, AGV starts from the next rows (distinct cells)
mai() {  # mai SCEN AGVS TASKS SEED CLEARANCE NAME
  hybrid-sched convert-movingai "$MAP" "$S-$1.scen" --agvs "$2" --tasks "$3" --seed "$4" --name "$6" --out "$TMP/$6.json"
  avoid "$TMP/$6.json" "$OUT/$6.json" --name "$6" --clearance "$5"
}
# generated warehouse grids (the paper preset, one depot per AGV so that the starts differ; releases over
# H = tasks / AGVs x ((rows + cols) / 2 + 4), about the time the fleet needs for them)
gen() {  # gen ROWS COLS AGVS TASKS SEED CLEARANCE NAME [more generate options]
  local h=$(( $4 * ( ($1 + $2) / 2 + 4 ) / $3 ))
  hybrid-sched generate --preset paper --rows "$1" --cols "$2" --agvs "$3" --depots "$3" --tasks "$4" --seed "$5" \
    --release-horizon "$h" --name "$7" --output "$TMP/$7.json" "${@:8}"
  avoid "$TMP/$7.json" "$OUT/$7.json" --name "$7" --clearance "$6"
}
mai 11  10  30 11 1   cf-mai-a10-t30-s11
mai 12  25  75 12 1   cf-mai-a25-t75-s12
mai 13  50 150 13 1   cf-mai-a50-t150-s13
mai 14 100 300 14 1   cf-mai-a100-t300-s14
mai 15 200 400 15 1   cf-mai-a200-t400-s15
mai 16  25  75 16 2   cf-mai-a25-t75-s16-c2
gen  30  40  10  30 21 1   cf-gen-a10-t30-s21
gen  40  60  25  75 22 1   cf-gen-a25-t75-s22
gen  60  80  50 150 23 1   cf-gen-a50-t150-s23
gen  80 120 100 300 24 1   cf-gen-a100-t300-s24
gen 100 160 200 400 25 1   cf-gen-a200-t400-s25
gen  40  60  25  75 26 0.5 cf-gen-a25-t75-s26-c0.5-speeds --speed 0.5,1.5
hybrid-sched validate $OUT/cf-*.json
