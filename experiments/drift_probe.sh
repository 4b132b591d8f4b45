#!/usr/bin/env bash
# A first look at the controllers under Brownian drift (issue 44's probes, now on the env's own perturbations),
# env.brownian in {0, 0.05, 0.1, 0.2}, every controller on the same maps, start sets, targets and draws:
#   bash experiments/drift_probe.sh            # vessels: 20^3 tunnels, 3 particles, the corner target, 30 maps
#   bash experiments/drift_probe.sh interior   # exp1's maps, 2 particles, a random interior target, 100 maps
# writes experiments/results/drift/probe[_interior]/<controller>_b<p>.json (a file already there is kept);
# `python experiments/drift_probe_table.py [interior]` prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
setting=${1:-vessels}
no_rules="eval.shield=false eval.stack_descend=false eval.avoid_revisits=false"
if [ "$setting" = interior ]; then
  out=experiments/results/drift/probe_interior
  common="experiment=target1_model eval.num_maps=100"
  runs=("target1 eval.checkpoint=experiments/models/target1.pt"
        "oracle eval.controller=oracle eval.shield=false eval.avoid_revisits=false"
        "oracle_mpc eval.controller=oracle_mpc eval.shield=false eval.avoid_revisits=false"
        "compaction eval.controller=compaction eval.shield=false eval.avoid_revisits=false"
        "descend eval.controller=descend")
else
  out=experiments/results/drift/probe
  common="experiment=nav_scale data.generator=tunnels eval.particles=[3] eval.num_maps=30"
  runs=("nav_scale eval.checkpoint=experiments/models/nav_scale.pt"
        "nav_scale_no_hold eval.checkpoint=experiments/models/nav_scale.pt eval.hold_hand_off=false"
        "oracle eval.controller=oracle $no_rules"
        "oracle_mpc eval.controller=oracle_mpc $no_rules")
fi
mkdir -p "$out"
for p in 0 0.05 0.1 0.2; do
  for run in "${runs[@]}"; do
    read -r name args <<< "$run"
    [ -f "$out/${name}_b$p.json" ] && continue
    # shellcheck disable=SC2086
    .venv/bin/python -m swarm_ppo.evaluate $common $args env.brownian=$p torch_threads=1 logger.progress=false \
      eval.out="$PWD/$out/${name}_b$p.json" hydra.run.dir="/tmp/drift_probe/$setting/${name}_b$p" > /dev/null
  done
done
