#!/usr/bin/env bash
# Issue 11's check that the restructuring changed no behaviour: two fixed-seed smoke runs (the paper's exp1,
# and our nav1 recipe in block mode, which exercises the ego views, the shaping and the block rule) must
# give metrics.jsonl byte-identical to the files committed from the code before the restructuring
# (experiments/results/refactor/*_before.jsonl, written by this same script at commit 758ff0e).
#   bash experiments/refactor_check.sh        # ~1.5 min on 2 cores; exit 1 and a diff on any change
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
ref=experiments/results/refactor
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
common=(seed=0 ppo.total_episodes=1000 data.num_maps=100 logger.progress=false logger.tensorboard=false torch_threads=1)
status=0
for run in "exp1_smoke experiment=exp1" "nav1_block_smoke experiment=nav1 env.obstacles=block"; do
  set -- $run
  name=$1; shift
  $PY -m swarm_ppo.train "$@" "${common[@]}" hydra.run.dir="$tmp/$name" > "$tmp/$name.log" 2>&1
  cp "$tmp/$name/metrics.jsonl" "$ref/${name}_after.jsonl"
  if cmp -s "$ref/${name}_before.jsonl" "$ref/${name}_after.jsonl"; then
    echo "$name: metrics.jsonl byte-identical ($(wc -l < "$ref/${name}_after.jsonl") lines)"
  else
    echo "$name: metrics.jsonl DIFFERS"; diff "$ref/${name}_before.jsonl" "$ref/${name}_after.jsonl" | head -5
    status=1
  fi
done
exit $status
