#!/usr/bin/env bash
# Learning from the oracle (the imitation levers of experiments/targets.md):
#   [GROUP=targets] bash experiments/imitate_runs.sh SETTING LEVER SEED [imitate override ...]
#   GROUP=targets bash experiments/imitate_runs.sh target5 dagger2 0 imitate.dagger_rounds=2
# (env.* and model.* overrides are passed on to the evaluation too: the policy's inputs depend on them)
# `python -m swarm_ppo.imitate experiment=SETTING` into outputs/GROUP/SETTING_LEVER_seedSEED; its policy is
# evaluated on the 200 held-out maps (sampled and greedy) into experiments/results/GROUP/SETTING_LEVER_seedSEED.
# Safe to rerun: finished pieces are skipped (an interrupted imitation starts over).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
setting=$1 lever=$2 seed=$3
shift 3
export GROUP=${GROUP:-nav}
name=${setting}_${lever}_seed$seed
run=outputs/$GROUP/$name
out=experiments/results/$GROUP/$name
mkdir -p "$out"
threads=(torch_threads=${THREADS:-1})
network=()  # the env.* and model.* overrides: what the policy reads and is, which its evaluation must repeat
for arg in "$@"; do [[ $arg == env.* || $arg == model.* ]] && network+=("$arg"); done
if [[ ! -f $out/metrics.jsonl ]]; then
  start=$(date +%s)
  rm -rf "$run"  # imitate keeps no checkpoint between rounds
  $PY -m swarm_ppo.imitate experiment="$setting" seed="$seed" "${threads[@]}" "$@" hydra.run.dir="$run" \
    logger.progress=false
  echo "{\"imitate_wall_s\": $(( $(date +%s) - start ))}" > "$out/wall.json"
  cp "$run/metrics.jsonl" "$run/.hydra/config.yaml" "$out/"
fi
for mode in sampled greedy; do
  greedy=false; [[ $mode == greedy ]] && greedy=true
  [[ -f $out/eval_$mode.json ]] && continue
  $PY -m swarm_ppo.evaluate experiment="$setting" "${threads[@]}" "${network[@]}" eval.checkpoint="$run/policy.pt" \
    eval.num_maps=200 eval.greedy=$greedy eval.out="$PWD/$out/eval_$mode.json" \
    hydra.run.dir="outputs/$GROUP/eval/$name/$mode" | tail -n +3
done
