#!/usr/bin/env bash
# Block mode on N held-out maps (issue 15: "above the best baseline"): on 200 maps the policy and
# move_to_extremum both sit at the ceiling, so this retrains the three nav1 block-mode seeds (the same
# commands as nav_runs.sh; checked against the committed metrics) and evaluates them and the baselines on
# the first N maps of eval.data_seed, for a paired per-map comparison (nav_report.py).
#   bash experiments/nav_block1000.sh          # N = 1,000: ~15 min on 2 cores
#   MAPS=10000 bash experiments/nav_block1000.sh   # the 10,000-map rerun, trained seeds reused
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
maps=${MAPS:-1000}
out=experiments/results/nav/block$maps
mkdir -p "$out"
for seed in 0 1 2; do
  run=outputs/nav/nav1_block_seed$seed
  if [[ ! -f $run/checkpoints/latest.pt ]]; then
    $PY -m swarm_ppo.train experiment=nav1 env.obstacles=block seed=$seed torch_threads=1 hydra.run.dir="$run" \
      logger.progress=false | tail -n 1
  fi
  if cmp -s "$run/metrics.jsonl" "experiments/results/nav/nav1_block_seed$seed/metrics.jsonl"; then
    echo "seed $seed: retrained, metrics.jsonl identical to the committed run"
  else
    echo "seed $seed: retrained, metrics.jsonl DIFFERS from the committed run"
  fi
  for mode in sampled greedy; do
    greedy=false; [[ $mode == greedy ]] && greedy=true
    [[ -f $out/seed${seed}_$mode.json ]] && continue
    $PY -m swarm_ppo.evaluate experiment=nav1 env.obstacles=block seed=$seed eval.checkpoint="$run" eval.num_maps=$maps \
      eval.greedy=$greedy eval.out="$PWD/$out/seed${seed}_$mode.json" hydra.run.dir="outputs/nav/eval/block$maps/$seed$mode" \
      logger.progress=false | tail -n +3
  done
done
TAG=nav1_block$maps bash experiments/nav_baselines.sh nav1 move_to_extremum static_shortest_path corner oracle -- \
  env.obstacles=block eval.num_maps=$maps logger.progress=false
