#!/usr/bin/env bash
# Size, build time and drawing cost of `hybrid-sched view` pages for the largest conflict-aware instances
# (docs/view.md). Run from the repository root, optionally naming instances of instances/conflicts:
#   bash benchmarks/conflict-suites/view_sizes.sh [NAME...] > benchmarks/conflict-suites/view-sizes.txt
set -euo pipefail
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
NAMES=("$@")
[ ${#NAMES[@]} -gt 0 ] || NAMES=(cf-mai-a100-t300-s14 cf-gen-a100-t300-s24 cf-mai-a200-t400-s15 cf-gen-a200-t400-s25)
echo "# $(date -u +%FT%TZ) load: $(uptime | sed 's/.*load average: //')"
for f in "${NAMES[@]}"; do
  i=instances/conflicts/$f.json
  echo "\$ hybrid-sched solve $i --solver rule --time-limit 300 -o SOL && hybrid-sched view SOL --instance $i --output PAGE"
  hybrid-sched solve "$i" --solver rule --time-limit 300 -o "$T/$f.json" 2>&1
  /usr/bin/time -f "view: %e s wall, %U s user, %M KB peak" hybrid-sched view "$T/$f.json" --instance "$i" --output "$T/$f.html" 2>&1
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); st=sum(len(r['timed_path']) for r in d['routes']); print(f'solution {sys.argv[1].rsplit(\"/\",1)[1]}: {st} stays, status {d[\"status\"]}, conflicts {d[\"metrics\"][\"conflicts\"]}')" "$T/$f.json"
  echo "sizes: solution $(stat -c %s "$T/$f.json") bytes, page $(stat -c %s "$T/$f.html") bytes"
  echo "\$ python benchmarks/conflict-suites/view_screenshot.py SOL $i SHOT.png --html PAGE2   # offline, ms per redraw"
  python benchmarks/conflict-suites/view_screenshot.py "$T/$f.json" "$i" "$T/$f.png" --html "$T/$f.2.html" 2>&1 \
    | grep -E '"(requests|errors|ms_per_frame|played_to)"|file://|^\]' || true
done
echo "# end $(date -u +%FT%TZ) load: $(uptime | sed 's/.*load average: //')"
