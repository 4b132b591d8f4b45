#!/usr/bin/env bash
# The paper's 20^3 experiments to their 160,000 episodes (issue 23), with the fastest preset, in the background:
#   bash experiments/run_160k.sh EXPERIMENT SEED [NAME KEY=VALUE ...]
#   bash experiments/run_160k.sh exp2 0                                   # exp2, seed 0
#   bash experiments/run_160k.sh exp3_p10_20 0 once env.delivered_reward=once
#   bash experiments/run_160k.sh exp3_p5_20 0 rerun torch_threads=1         # resume it on one core
#   bash experiments/run_160k.sh exp2 1 - torch_threads=1                   # NAME "-": the experiment's own name
# starts the run, or resumes it exactly where it stopped. The run lives in outputs/NAME_160k/seedSEED (NAME is
# the experiment unless given); its config, metrics and log are copied to experiments/results/NAME_160k_seedSEED
# every minute, so a stopped session loses nothing a report quotes, and its latest checkpoint to that folder's
# checkpoint/latest.pt: a session's checkout (outputs/ is not in git) ends with the session, and a later checkout
# restores the run from that copy (commit it when a session stops with the run unfinished).
# A start from scratch where that folder already has a log keeps the old one as metrics_before_<time>.jsonl.
set -euo pipefail
cd "$(dirname "$0")/.."
experiment=$1 seed=$2
name=$experiment
if [ $# -gt 2 ] && [ "$3" != - ]; then name=${experiment}_$3; fi
extra=("${@:4}")
run=outputs/${name}_160k/seed$seed
keep=experiments/results/${name}_160k_seed$seed
mkdir -p "$keep"
source experiments/keep.sh
restore_run "$run" "$keep"
if [ -f "$run/checkpoints/latest.pt" ]; then
  args=("resume=$run" "${extra[@]}")  # on a resume only what the run may change: torch_threads, compute.*, logger.*
else
  if [ -s "$keep/metrics.jsonl" ]; then  # a restart from scratch: keep the earlier run's log beside the new one
    mv "$keep/metrics.jsonl" "$keep/metrics_before_$(date -u +%Y%m%dT%H%M%SZ).jsonl"
  fi
  args=("experiment=$experiment" compute=fast "seed=$seed" logger.progress=false "hydra.run.dir=$run" "${extra[@]}")
fi
start_copier "$run" "$keep"
echo "start $(date -u +%FT%TZ) ${args[*]}" >> "$keep/legs.txt"
status=0
/usr/bin/time -v .venv/bin/python -m swarm_ppo.train "${args[@]}" 2>&1 | tee -a "$keep/train.log" || status=$?
echo "end $(date -u +%FT%TZ) exit $status" >> "$keep/legs.txt"  # 130: stopped by SIGINT, resumable
exit $status
