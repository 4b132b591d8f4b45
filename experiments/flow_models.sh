#!/usr/bin/env bash
# Every shipped model (experiments/models/README.md) re-measured under drift (issue 44), each with its experiment's
# rules on its own held-out maps, as its reported row was measured, at Brownian 0.1 and at Brownian 0.1 + flow 0.5;
# and nav_scale.pt on 20^3 vessels (the issue's target: delivered fraction >= 0.95 at Brownian 0.1) with each of
# its rules taken away, to see which one assumes that nothing moves unless commanded (the hand-off's hold,
# eval.hold_hand_off, is what makes that one robust; _no_hold is the rule before it).
#   bash experiments/flow_models.sh
# writes experiments/results/flow/models/NAME_LEVEL.json (a file already there is kept);
# `python experiments/flow_report.py` prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
out=experiments/results/flow/models
mkdir -p "$out"
m=experiments/models
declare -A models=(
  [nav1]="experiment=nav1 seed=1 eval.checkpoint=$m/nav1.pt"
  [nav5]="experiment=nav5 eval.checkpoint=$m/nav5.pt"
  [nav_mixed]="experiment=nav_mixed_model seed=1 eval.checkpoint=$m/nav_mixed.pt"
  [nav_scale_rooms]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=rooms"
  [nav_scale_vessels]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=tunnels"
  [nav_scale_vessels_no_hold]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=tunnels eval.hold_hand_off=false"
  [nav_scale_vessels_no_revisit_guard]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=tunnels eval.avoid_revisits=false"
  [nav_scale_vessels_no_hand_off]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=tunnels eval.stack_descend=false"
  [nav_scale_vessels_no_shield]="experiment=nav_scale eval.checkpoint=$m/nav_scale.pt data.generator=tunnels eval.shield=false"
  [target1]="experiment=target1_model eval.checkpoint=$m/target1.pt"
  [target1_no_revisit_guard]="experiment=target1_model eval.checkpoint=$m/target1.pt eval.avoid_revisits=false"
  [target5_block]="experiment=target5_block_model eval.checkpoint=$m/target5_block.pt"
  [target5_block_no_revisit_guard]="experiment=target5_block_model eval.checkpoint=$m/target5_block.pt eval.avoid_revisits=false"
)
declare -A levels=([b0]="eval.record_dose=true" [b0.1]="env.brownian=0.1" [b0.1f0.5]="env.brownian=0.1 env.flow_strength=0.5")
for name in nav1 nav5 nav_mixed nav_scale_rooms nav_scale_vessels nav_scale_vessels_no_hold nav_scale_vessels_no_revisit_guard \
            nav_scale_vessels_no_hand_off nav_scale_vessels_no_shield target1 target1_no_revisit_guard target5_block \
            target5_block_no_revisit_guard; do
  for level in b0 b0.1 b0.1f0.5; do
    file=$out/${name}_$level.json
    if [ -f "$file" ]; then continue; fi
    echo "$(date -u +%FT%TZ) $name $level"
    # shellcheck disable=SC2086
    .venv/bin/python -m swarm_ppo.evaluate ${models[$name]} ${levels[$level]} eval.num_maps=200 torch_threads=1 \
      logger.progress=false eval.out="$PWD/$file" hydra.run.dir="/tmp/flow_models/$name/$level" > /dev/null
  done
done
