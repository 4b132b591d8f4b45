#!/usr/bin/env bash
# The intensity grids of experiments/flow.md (issue 44): every controller on the same held-out maps, start sets,
# targets and draws, one perturbation at a time and the issue's combined setting, at fixed intensities:
#   bash experiments/flow_grid.sh EXPERIMENT [corner|interior|against] [CONTROLLER ...]   # default: interior, all
#   bash experiments/flow_grid.sh flow_vessels                    # 20^3 vessels, 10 particles, interior targets
#   bash experiments/flow_grid.sh flow_vessels corner             # the same on the paper's corner t
#   bash experiments/flow_grid.sh flow_vessels against            # interior targets, the flow reversed (inlet at t)
# writes experiments/results/flow/grid/EXPERIMENT[_corner|_against]/CONTROLLER/LEVEL.json (a file already there is
# kept, so an interrupted grid continues where it stopped); MAPS=200 held-out maps unless set, LEVELS="none b0.1f0.5 ..." a
# subset of the levels. The table and the figure:
# `python experiments/flow_report.py --write`.
set -euo pipefail
cd "$(dirname "$0")/.."
experiment=$1 target=interior
shift
if [ "${1:-}" = corner ] || [ "${1:-}" = interior ] || [ "${1:-}" = against ]; then target=$1; shift; fi
MAPS=${MAPS:-200}
out=experiments/results/flow/grid/$experiment
where=""
if [ "$target" = corner ]; then out=${out}_corner where="env.target=corner"; fi
if [ "$target" = against ]; then out=${out}_against where="env.flow_inlet=target"; fi
no_rules="eval.shield=false eval.stack_descend=false eval.avoid_revisits=false"
declare -A runs=(
  [oracle]="eval.controller=oracle $no_rules"
  [oracle_mpc]="eval.controller=oracle_mpc $no_rules"
  [compaction]="eval.controller=compaction $no_rules"
  [compaction_mpc]="eval.controller=compaction_mpc $no_rules"
  [descend]="eval.controller=descend $no_rules"
  [drift_descend]="eval.controller=drift_descend $no_rules"
  [drift_track]="eval.controller=drift_track $no_rules"
  [drift_track_blind]="eval.controller=drift_track eval.drift_aware=false $no_rules"  # the field's ablation
  [drift_track_shield]="eval.controller=drift_track eval.shield=true eval.stack_descend=false eval.avoid_revisits=false"
  [static_shortest_path]="eval.controller=static_shortest_path $no_rules"
  [move_to_extremum]="eval.controller=move_to_extremum $no_rules"
  [nav_scale]="eval.checkpoint=experiments/models/nav_scale.pt env.ego_flow=false"  # zero-shot, its own rules
  # the same without the hand-off's hold (eval.hold_hand_off=false): a split stack goes back to the network
  [nav_scale_no_hold]="eval.checkpoint=experiments/models/nav_scale.pt env.ego_flow=false eval.hold_hand_off=false"
)
# the policies trained under drift, once trained: every run RUNS/EXPERIMENT_*seed* (PPO: its latest checkpoint;
# imitate: its policy.pt); RUNS=outputs/flow (GROUP=flow nav_runs.sh / imitate_runs.sh) unless set
# (RUNS=experiments/results/flow: the committed copies, checkpoint/latest.pt and policy.pt). They run
# with their experiment's decision-time rules and sampled actions; RULES=none runs them with no rule, as
# NAME_no_rules (a clone of a teacher that runs with none: imitate.teacher=drift_track), GREEDY=true greedy, as
# NAME[_no_rules]_greedy
for run in "${RUNS:-outputs/flow}/${experiment}_"*seed*; do
  name=$(basename "$run") rules="" owner=""
  # a run of an experiment whose name extends this one's (flow_blobs_against_* under flow_blobs) is that one's
  for conf in conf/experiment/"${experiment}"_*.yaml; do
    longer=$(basename "$conf" .yaml)
    if [[ $name == "${longer}"_* ]]; then owner=$longer; fi
  done
  if [ -n "$owner" ]; then continue; fi
  if [ "${RULES:-}" = none ]; then name=${name}_no_rules rules=$no_rules; fi
  if [ "${GREEDY:-}" = true ]; then name=${name}_greedy rules="$rules eval.greedy=true"; fi
  if [ -f "$run/checkpoints/latest.pt" ]; then runs[$name]="eval.checkpoint=$run $rules"; fi
  if [ -f "$run/checkpoint/latest.pt" ]; then runs[$name]="eval.checkpoint=$run/checkpoint/latest.pt $rules"; fi
  if [ -f "$run/policy.pt" ]; then runs[$name]="eval.checkpoint=$run/policy.pt $rules"; fi
done
controllers=("$@")
if [ ${#controllers[@]} -eq 0 ]; then
  controllers=(oracle oracle_mpc compaction compaction_mpc descend drift_descend drift_track drift_track_shield
               static_shortest_path move_to_extremum nav_scale nav_scale_no_hold)
  for name in "${!runs[@]}"; do
    if [[ $name == ${experiment}_*seed*${RULES:+_no_rules}${GREEDY:+_greedy} ]]; then controllers+=("$name"); fi
  done
fi
declare -A levels=(
  [none]="env.flow_strength=0 env.brownian=0 env.actuation_error=0"
  [f0.25]="env.flow_strength=0.25 env.brownian=0 env.actuation_error=0"
  [f0.5]="env.flow_strength=0.5 env.brownian=0 env.actuation_error=0"
  [f1]="env.flow_strength=1 env.brownian=0 env.actuation_error=0"
  [b0.05]="env.flow_strength=0 env.brownian=0.05 env.actuation_error=0"
  [b0.1]="env.flow_strength=0 env.brownian=0.1 env.actuation_error=0"
  [b0.2]="env.flow_strength=0 env.brownian=0.2 env.actuation_error=0"
  [a0.1]="env.flow_strength=0 env.brownian=0 env.actuation_error=0.1"
  [b0.1f0.5]="env.flow_strength=0.5 env.brownian=0.1 env.actuation_error=0"
)
read -r -a order <<< "${LEVELS:-none b0.1f0.5 f0.25 f0.5 f1 b0.05 b0.1 b0.2 a0.1}"  # LEVELS: a subset
for level in "${order[@]}"; do
  for name in "${controllers[@]}"; do
    if [ -z "${runs[$name]:-}" ] || [ -f "$out/$name/$level.json" ]; then continue; fi
    file=$out/$name/$level.json
    mkdir -p "$out/$name"
    echo "$(date -u +%FT%TZ) $experiment $target $name $level"
    # shellcheck disable=SC2086
    .venv/bin/python -m swarm_ppo.evaluate experiment="$experiment" ${runs[$name]} ${levels[$level]} $where \
      env.drift_randomise=false eval.num_maps="$MAPS" torch_threads=1 logger.progress=false \
      eval.out="$PWD/$file" hydra.run.dir="/tmp/flow_grid/$experiment$target/$name/$level" > /dev/null
  done
done
