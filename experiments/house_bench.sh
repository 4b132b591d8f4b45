#!/usr/bin/env bash
# Issue 43's speed check: `bench env`, an ego-view env and `bench train` (exp1; exp2 with compute=fast), the
# checkout BEFORE the package cut and this one, alternated round by round on the same machine and pinned to the
# same core (CORE, default 1: the other core's load then shares no core with the timing), one JSON per run:
#   git worktree add /tmp/before 62b96b5 && ln -s "$PWD/.venv" /tmp/before/.venv
#   bash experiments/house_bench.sh /tmp/before [ROUNDS]
# writes experiments/results/house/{before,after}_{env,ego,train}_roundN.json; `python experiments/house_bench.py`
# prints the medians and ratios side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
before=$(cd "$1" && pwd) after=$PWD rounds=${2:-2}
out=$after/experiments/results/house
mkdir -p "$out"
py="taskset -c ${CORE:-1} $after/.venv/bin/python"
for round in $(seq "$rounds"); do
  for side in before after; do
    dir=$([ $side = before ] && echo "$before" || echo "$after")
    # each side runs its own code: the checkout's folder comes first on sys.path
    (cd "$dir" && $py -m swarm_ppo.bench env --batch-sizes 64 1024 --repeats 5 --maps 20 \
       --out "$out/${side}_env_round$round.json" > /dev/null)
    (cd "$dir" && $py "$after/experiments/house_bench.py" --ego "$out/${side}_ego_round$round.json")
    (cd "$dir" && $py -m swarm_ppo.bench train --experiments exp1 --iterations 2 --variants compute=paper compute=fast \
       --out "$out/${side}_train_round$round.json" > /dev/null)
    (cd "$dir" && $py -m swarm_ppo.bench train --experiments exp2 --iterations 2 --variants compute=fast \
       --out "$out/${side}_train2_round$round.json" > /dev/null)
    echo "$side round $round done"
  done
done
$after/.venv/bin/python experiments/house_bench.py
