#!/usr/bin/env bash
# A first look at the controllers under Brownian drift (issue 44's probe, now on the env's own perturbations):
# 20^3 vessels, 3 particles, the corner target, 30 held-out maps, env.brownian in {0, 0.05, 0.1, 0.2}; the shipped
# nav_scale.pt under its experiment's rules, the oracle's plan computed once and executed blind, and the oracle
# replanning every step (eval.controller=oracle_mpc, 20,000 labels per decision).
#   bash experiments/drift_probe.sh      # writes experiments/results/drift/probe/<controller>_b<p>.json
set -euo pipefail
cd "$(dirname "$0")/.."
out=experiments/results/drift/probe
mkdir -p "$out"
for p in 0 0.05 0.1 0.2; do
  for run in "nav_scale eval.checkpoint=experiments/models/nav_scale.pt" \
             "oracle eval.controller=oracle eval.shield=false eval.stack_descend=false eval.avoid_revisits=false" \
             "oracle_mpc eval.controller=oracle_mpc eval.shield=false eval.stack_descend=false eval.avoid_revisits=false"; do
    read -r name args <<< "$run"
    [ -f "$out/${name}_b$p.json" ] && continue
    # shellcheck disable=SC2086
    .venv/bin/python -m swarm_ppo.evaluate experiment=nav_scale $args data.generator=tunnels eval.particles=[3] \
      eval.num_maps=30 env.brownian=$p torch_threads=1 logger.progress=false eval.out="$PWD/$out/${name}_b$p.json" \
      hydra.run.dir=/tmp/drift_probe/${name}_b$p > /dev/null
  done
done
