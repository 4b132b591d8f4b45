#!/usr/bin/env bash
# The target experiments of experiments/targets.md (issue 22), one after another: the baselines on each setting's
# 200 held-out maps, then three training seeds with their held-out evaluations. Safe to rerun: finished pieces are
# skipped, an interrupted training resumes from its last checkpoint.
#   bash experiments/targets_runs.sh [SETTING ...]        # default: target1 target1_block target5 target5_block
# TRAIN_OVERRIDES (e.g. torch_threads=1, to share the CPU with another run) go to training and evaluation.
set -euo pipefail
cd "$(dirname "$0")/.."
export GROUP=targets
read -r -a extra <<< "${TRAIN_OVERRIDES:-}"
settings=("$@")
[[ ${#settings[@]} -eq 0 ]] && settings=(target1 target1_block target5 target5_block)
for setting in "${settings[@]}"; do
  baselines=(oracle collect_pairs static_shortest_path move_to_extremum random)
  [[ $setting == *_block ]] || baselines+=(compaction)  # compaction needs pass mode
  bash experiments/nav_baselines.sh "$setting" "${baselines[@]}" -- "${extra[@]}"
  # descend under the policies' decision-time rules, into baselines/SETTING_descend_RULE.json
  rules=("norevisit eval.avoid_revisits=true")
  [[ $setting == *_block ]] || rules+=("shield eval.shield=true" "shield_norevisit eval.shield=true eval.avoid_revisits=true")
  for rule in "${rules[@]}"; do
    read -r name overrides <<< "$rule"
    read -r -a overrides <<< "$overrides"
    file=experiments/results/targets/baselines/${setting}_descend_$name.json
    [[ -f $file ]] && continue
    ${PY:-.venv/bin/python} -m swarm_ppo.evaluate experiment="$setting" eval.controller=descend eval.num_maps=200 \
      "${overrides[@]}" "${extra[@]}" eval.out="$PWD/$file" \
      hydra.run.dir="outputs/targets/eval/baselines/${setting}_descend_$name" | tail -n +3
  done
  for seed in 0 1 2; do
    bash experiments/nav_runs.sh "${setting}_seed$seed" "$setting" "$seed" "${extra[@]}"
  done
done
