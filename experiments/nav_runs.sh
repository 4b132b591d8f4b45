#!/usr/bin/env bash
# Train and evaluate navigation-recipe runs one after another (experiments/nav.md; with GROUP=targets the target
# experiments of experiments/targets.md); safe to rerun: a run whose eval files exist is skipped, a run interrupted
# mid-training resumes from its last checkpoint.
#   [GROUP=targets] bash experiments/nav_runs.sh NAME EXPERIMENT SEED [override ...]
# Training goes to outputs/GROUP/NAME (GROUP: nav unless set); its metrics, config and held-out evaluations (200
# maps from eval.data_seed, sampled and greedy actions) are copied to experiments/results/GROUP/NAME, with
# legs.txt (when each training leg started and ended) and wall.json (the last leg's seconds); while it trains, its
# config, metrics and latest checkpoint are copied there every minute (experiments/keep.sh), and a new checkout
# resumes the run from that copy.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
name=$1 experiment=$2 seed=$3
shift 3
GROUP=${GROUP:-nav}
run=outputs/$GROUP/$name
out=experiments/results/$GROUP/$name
mkdir -p "$out"
if [[ -f $out/eval_greedy.json ]]; then echo "$name: done"; exit 0; fi
source experiments/keep.sh
restore_run "$run" "$out"
start_copier "$run" "$out"
start=$(date +%s)
echo "start $(date -u +%FT%TZ) $*" >> "$out/legs.txt"  # every leg, also one a session's end stopped
if [[ -f $run/checkpoints/latest.pt ]]; then
  $PY -m swarm_ppo.train experiment="$experiment" seed="$seed" "$@" resume="$run" logger.progress=false
else
  $PY -m swarm_ppo.train experiment="$experiment" seed="$seed" "$@" hydra.run.dir="$run" logger.progress=false
fi
echo "end $(date -u +%FT%TZ)" >> "$out/legs.txt"
echo "{\"train_wall_s\": $(( $(date +%s) - start ))}" > "$out/wall.json"
cp "$run/metrics.jsonl" "$run/config.yaml" "$out/"
for mode in sampled greedy; do
  greedy=false; [[ $mode == greedy ]] && greedy=true
  $PY -m swarm_ppo.evaluate experiment="$experiment" seed="$seed" "$@" eval.checkpoint="$run" eval.num_maps=200 \
    eval.greedy=$greedy eval.out="$PWD/$out/eval_$mode.json" hydra.run.dir="outputs/$GROUP/eval/$name/$mode" | tail -n +3
done
