# Shared helpers of benchmarks/heldout-final/run.sh and benchmarks/heldout-final2/run.sh (sourced; they set OUT).
# log: a line with the time, the tree's commit and `uptime` in $OUT/load.log; bench NAME ARGS...: one
# `hybrid-sched bench` invocation into $OUT/NAME between two log lines; cmp DIR ARGS...: hybrid against every other
# solver of DIR (`python -m hybrid_sched.bench.compare`) into DIR/compare-hybrid.md.
log() { echo "$(date -u +%FT%TZ) $* | tree $(git rev-parse --short HEAD 2>/dev/null || echo ?) | $(uptime)" >> "$OUT/load.log"; }
bench() { # name, then bench arguments
  local name=$1; shift
  log "start $name"
  hybrid-sched bench "$@" --out "$OUT/$name" --no-plots --no-progress || true
  log "end $name"
}
cmp() { # run dir, then --reference arguments
  local dir=$1; shift
  python -m hybrid_sched.bench.compare "$dir" --candidate hybrid "$@" --out "$dir/compare-hybrid.md" || true
}
