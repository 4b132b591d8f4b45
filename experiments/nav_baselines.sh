#!/usr/bin/env bash
# Baseline controllers on the navigation recipe's held-out maps (the same 200 maps, start sets and targets as
# experiments/nav_runs.sh evaluates on):
#   [GROUP=targets] bash experiments/nav_baselines.sh EXPERIMENT CONTROLLER... [-- override ...]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
experiment=$1; shift
controllers=()
while [[ $# -gt 0 && $1 != -- ]]; do controllers+=("$1"); shift; done
[[ $# -gt 0 ]] && shift
tag=${TAG:-$experiment}
GROUP=${GROUP:-nav}
out=experiments/results/$GROUP/baselines
mkdir -p "$out"
for c in "${controllers[@]}"; do
  [[ -f $out/${tag}_$c.json ]] && { echo "$tag $c: done"; continue; }
  $PY -m swarm_ppo.evaluate experiment="$experiment" eval.controller="$c" eval.num_maps=200 "$@" \
    eval.out="$PWD/$out/${tag}_$c.json" hydra.run.dir="outputs/$GROUP/eval/baselines/${tag}_$c" | tail -n +3
done
