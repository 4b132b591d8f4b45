#!/usr/bin/env bash
# Navigation at scale (issue 21): one ego policy, or the baselines, on held-out maps of every size and generator,
# each result one JSON file in experiments/results/nav_scale/SETTING/ (a file already there is kept):
#   bash experiments/nav_scale_eval.sh baselines [SETTING ...]           # follow_path, corner, descend, compaction, oracle
#   bash experiments/nav_scale_eval.sh NAME CHECKPOINT [SETTING ...]     # the policy, sampled and greedy
# A policy trained with other env or model keys needs them given in OVERRIDES, e.g. a policy under the one-step shield (eval.shield: no move that makes an undelivered particle collide):
#   OVERRIDES="eval.shield=true" bash experiments/nav_scale_eval.sh nav5_shield experiments/models/nav5.pt
# and the shipped nav_mixed.pt on the field it trained on, under every decision-time rule (experiments/nav_scale.md):
#   OVERRIDES="eval.shield=true env.potential_collision_cost=100 eval.stack_descend=true eval.avoid_revisits=true" \
#     bash experiments/nav_scale_eval.sh nav_mixed_shield_free_seed1_shield_sdar experiments/models/nav_mixed.pt
# Settings (all on nav5's recipe and network; the maps are generated from eval.data_seed, so every controller
# meets the same maps and start sets):
#   crowded10    nav5's own crowded 10^3 maps, 10 and 20 particles
#   blobs20      20^3, up to 60 blobs of <= 4 voxels, 3 and 10 particles
#   rooms20      20^3 buildings (data.generator=rooms), 3 and 10 particles
#   tunnels20    20^3 vessel networks (data.generator=tunnels), 3 and 10 particles
#   blobs40, rooms40, tunnels40: the same at 40^3 (blobs: up to 500), 100 maps
#   rooms40long  rooms40 with env.max_steps=400: the free path (0,0,0) -> t of a 40^3 building is a median of 199
#                moves and fits the n + m + l + 20 = 140 of rooms40 on 4 maps in 100 (experiments/nav_scale.md)
# The oracle plans within eval.oracle_budget expanded joint states per map (200,000 unless ORACLE_BUDGET is set);
# where the budget runs out it has no plan and plays the corner push; the JSON records per map whether its search
# finished (oracle_optimal) and found a plan (oracle_planned).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
if [[ $# -eq 0 || ($1 != baselines && $# -lt 2) ]]; then
  echo "usage: bash experiments/nav_scale_eval.sh baselines|NAME CHECKPOINT [SETTING ...]" >&2; exit 2
fi
name=$1; shift
checkpoint=
if [[ $name != baselines ]]; then checkpoint=$1; shift; fi
all=(crowded10 blobs20 rooms20 tunnels20 blobs40 rooms40 tunnels40 rooms40long)
if [[ $# -gt 0 ]]; then settings=("$@"); else settings=("${all[@]}"); fi

# nav5 fixes env.max_steps=50 for its 10^3 maps; the larger maps get the paper's n + m + l + 20 (80, 140)
larger="env.max_steps=null eval.particles=[3,10]"
overrides() {  # overrides SETTING: the data, particle counts and map count of a setting
  case $1 in
    crowded10) echo "eval.particles=[10,20] eval.num_maps=200" ;;
    blobs20) echo "data.size=[20,20,20] data.max_obstacles=60 $larger eval.num_maps=200" ;;
    rooms20 | tunnels20) echo "data.generator=${1%20} data.size=[20,20,20] $larger eval.num_maps=200" ;;
    blobs40) echo "data.size=[40,40,40] data.max_obstacles=500 $larger eval.num_maps=100" ;;
    rooms40 | tunnels40) echo "data.generator=${1%40} data.size=[40,40,40] $larger eval.num_maps=100" ;;
    rooms40long) echo "data.generator=rooms data.size=[40,40,40] env.max_steps=400 eval.particles=[3,10] eval.num_maps=100" ;;
    *) echo "unknown setting '$1' (known: ${all[*]})" >&2; return 2 ;;
  esac
}

evaluate() {  # evaluate SETTING FILE OVERRIDE...
  local setting=$1 file=$2; shift 2
  local out=experiments/results/nav_scale/$setting
  mkdir -p "$out"
  [[ -f $out/$file.json ]] && { echo "$setting $file: done"; return; }
  echo "== $setting $file"
  read -r -a data <<< "$(overrides "$setting") ${OVERRIDES:-}"
  $PY -m swarm_ppo.evaluate experiment=nav5 "${data[@]}" torch_threads=${THREADS:-1} "$@" \
    eval.out="$PWD/$out/$file.json" hydra.run.dir="outputs/nav_scale/eval/$setting/$file"
}

for setting in "${settings[@]}"; do overrides "$setting" > /dev/null; done  # a typo fails before hours of work
for setting in "${settings[@]}"; do
  if [[ -z $checkpoint ]]; then
    for controller in follow_path corner descend compaction oracle; do
      evaluate "$setting" "$controller" eval.controller=$controller eval.oracle_budget=${ORACLE_BUDGET:-200000}
    done
    evaluate "$setting" descend_shield eval.controller=descend eval.shield=true
  else
    evaluate "$setting" "${name}_sampled" eval.checkpoint="$checkpoint"
    evaluate "$setting" "${name}_greedy" eval.checkpoint="$checkpoint" eval.greedy=true
  fi
done
