#!/usr/bin/env bash
# A trained policy under decision-time rules (eval.shield, eval.avoid_revisits), nothing retrained:
#   [CHECKPOINT=FILE] bash experiments/rule_eval.sh GROUP SETTING RUN LEVER override ...
#   bash experiments/rule_eval.sh targets target5_block target5_block_dagger1_seed0 norevisit eval.avoid_revisits=true
#   CHECKPOINT=experiments/models/target1.pt bash experiments/rule_eval.sh targets target1 target1_120k_seed0 \
#     norevisit eval.avoid_revisits=true
# evaluates outputs/GROUP/RUN/policy.pt (or CHECKPOINT) on the setting's 200 held-out maps, sampled and greedy, into
# experiments/results/GROUP/<RUN without _seedS>_LEVER_seedS, with README.txt (the command) and the run's config.yaml.
# The overrides go to evaluate: the rules, and the env.* keys the policy was trained with (e.g. env.potential_collision_cost=100).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
group=$1 setting=$2 run=$3 lever=$4; shift 4
base=${run%_seed*} seed=${run##*_seed}
checkpoint=${CHECKPOINT:-outputs/$group/$run/policy.pt}
out=experiments/results/$group/${base}_${lever}_seed$seed
mkdir -p "$out"
cp experiments/results/$group/$run/config.yaml "$out/"
cat > "$out/README.txt" <<TXT
evaluated, not trained: the $run policy ($checkpoint) under $*, $(date -u +%F)
config.yaml: the run's config (copied from $run); the rules are recorded in each eval JSON's eval section
command (MODE sampled or greedy, GREEDY false/true):
python -m swarm_ppo.evaluate experiment=$setting torch_threads=1 $* eval.checkpoint=$checkpoint eval.num_maps=200 eval.greedy=GREEDY eval.out=\$PWD/$out/eval_MODE.json
TXT
for mode in sampled greedy; do
  greedy=false; [[ $mode == greedy ]] && greedy=true
  [[ -f $out/eval_$mode.json ]] && continue
  $PY -m swarm_ppo.evaluate experiment="$setting" torch_threads=1 "$@" eval.checkpoint="$checkpoint" \
    eval.num_maps=200 eval.greedy=$greedy eval.out="$PWD/$out/eval_$mode.json" \
    hydra.run.dir="outputs/$group/eval/${base}_${lever}_seed$seed/$mode" | tail -n 3
done
