#!/usr/bin/env bash
# The paper's experiment 2 to its 160,000 episodes (issue 23), with the fastest preset, in the background:
#   bash experiments/run_exp2_160k.sh SEED            # starts, or resumes the run of that seed where it stopped
# The run lives in outputs/exp2_160k/seedSEED (checkpoints stay out of git); its config and metrics are copied
# to experiments/results/exp2_160k_seedSEED every minute, so a stopped session loses nothing that a report quotes.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:-0}
run=outputs/exp2_160k/seed$seed
keep=experiments/results/exp2_160k_seed$seed
mkdir -p "$keep"
if [ -f "$run/checkpoints/latest.pt" ]; then
  args=("resume=$run")
else
  args=(experiment=exp2 compute=fast seed="$seed" logger.progress=false "hydra.run.dir=$run")
fi
( while sleep 60; do cp "$run/config.yaml" "$run/metrics.jsonl" "$keep/" 2>/dev/null || true; done ) &
copier=$!
trap 'kill $copier' EXIT
/usr/bin/time -v .venv/bin/python -m swarm_ppo.train "${args[@]}" 2>&1 | tee -a "$keep/train.log"
cp "$run/config.yaml" "$run/metrics.jsonl" "$keep/"
