#!/usr/bin/env bash
# Block mode on exp1's maps, trained twice as long (60,000 episodes, the one lever changed): do the three
# nav1 block-mode seeds then beat move_to_extremum on the 10,000 maps of nav_block1000.sh (MAPS=10000)?
#   bash experiments/nav_block60k.sh      # ~30 min on 2 cores (two seeds train side by side)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
maps=${MAPS:-10000}
out=experiments/results/nav/block${maps}_60k
mkdir -p "$out"
train() { OMP_NUM_THREADS=1 bash experiments/nav_runs.sh "nav1_block60k_seed$1" nav1 "$1" env.obstacles=block \
  ppo.total_episodes=60000 torch_threads=1; }
train 0 & train 1 & wait
train 2
for seed in 0 1 2; do
  for mode in sampled greedy; do
    greedy=false; [[ $mode == greedy ]] && greedy=true
    [[ -f $out/seed${seed}_$mode.json ]] && continue
    $PY -m swarm_ppo.evaluate experiment=nav1 env.obstacles=block seed=$seed ppo.total_episodes=60000 \
      eval.checkpoint="outputs/nav/nav1_block60k_seed$seed" eval.num_maps=$maps eval.greedy=$greedy \
      eval.out="$PWD/$out/seed${seed}_$mode.json" hydra.run.dir="outputs/nav/eval/block${maps}_60k/$seed$mode" \
      logger.progress=false | tail -n +3
  done
done
