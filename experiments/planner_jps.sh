#!/usr/bin/env bash
# Issue 13's speed target on 93 M-voxel maps: jump-point search beside A* on the same scenarios (they take
# turns on each), one run per map, raw JSON in experiments/results/planner/ (docs/maps.md, "Planner speed").
#   bash experiments/planner_jps.sh     # ~20 min on 2 cores, about 8 GiB of memory at the peak
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
out=experiments/results/planner
mkdir -p "$out"
run() {  # NAME ARGS...: skipped when its JSON exists
  local name=$1; shift
  [[ -f $out/$name.json ]] && { echo "$name: done"; return; }
  $PY -m swarm_ppo.bench planner --tile 4 4 4 --planner jps --beside astar "$@" --out "$out/$name.json" > /dev/null
  echo "$name: written"
}
run boxed_jps --boxes 0.2 --scenarios 200 --scipy-side 32 --scipy-scenarios 20
run boxed_jps_repeat --boxes 0.2 --scenarios 200 --scipy-side 32 --scipy-scenarios 20
run boxed_jps_seed1 --boxes 0.2 --scenarios 200 --seed 1 --scipy-side 32 --scipy-scenarios 20
run tiled_jps --scenarios 1000 --scipy-side 32 --scipy-scenarios 20
run boxed_jps_third --boxes 0.2 --scenarios 200 --scipy-side 32 --scipy-scenarios 20  # with huge_pages_gib
run boxed_jps_final --boxes 0.2 --scenarios 200 --scipy-side 32 --scipy-scenarios 20  # the committed code (runs 1-3 predate a refactor of the search loop)
