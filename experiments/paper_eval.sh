#!/usr/bin/env bash
# Held-out evaluation of a paper experiment (issue 23): baselines and a trained run on the same 200 maps and
# start sets, each result one JSON file in experiments/results/NAME_eval/ (a file already there is kept):
#   bash experiments/paper_eval.sh EXPERIMENT NAME [RUN_DIR] [-- override ...]
#   bash experiments/paper_eval.sh exp3_p10_20 exp3_p10_20_160k outputs/exp3_p10_20_160k/seed0 -- eval.particles=[5,10]
# Without RUN_DIR only the baselines run (corner, follow_path, oracle, random); with it also the policy,
# sampled and greedy, and the state-dependence measurement (replay).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
experiment=$1 name=$2; shift 2
run=
if [[ $# -gt 0 && $1 != -- ]]; then run=$1; shift; fi
[[ $# -gt 0 ]] && shift
out=experiments/results/${name}_eval
mkdir -p "$out"
common=(experiment="$experiment" eval.num_maps=200 torch_threads=${THREADS:-1} "$@")
evaluate() {  # evaluate FILE OVERRIDE...
  local file=$1; shift
  [[ -f $out/$file.json ]] && { echo "$name $file: done"; return; }
  $PY -m swarm_ppo.evaluate "${common[@]}" "$@" eval.out="$PWD/$out/$file.json" \
    hydra.run.dir="outputs/${name}_eval/$file" | tail -n +3
}
for controller in corner follow_path oracle random; do
  evaluate "$controller" eval.controller="$controller"
done
if [[ -n $run ]]; then
  evaluate policy_sampled eval.checkpoint="$run"
  evaluate policy_greedy eval.checkpoint="$run" eval.greedy=true
  if [[ ! -f $out/replay.json ]]; then
    $PY -m swarm_ppo.replay "${common[@]}" eval.checkpoint="$run" eval.out="$PWD/$out/replay.json" \
      hydra.run.dir="outputs/${name}_eval/replay" | tail -n +3
  fi
fi
