#!/usr/bin/env bash
# A trained policy under the one-step shield (eval.shield=true), nothing retrained:
#   bash experiments/shield_eval.sh GROUP SETTING RUN [override ...]
#   bash experiments/shield_eval.sh targets target5 target5_dagger1_seed0
# evaluates outputs/GROUP/RUN/policy.pt on the setting's 200 held-out maps, sampled and greedy, into
# experiments/results/GROUP/<RUN without _seedS>_shield_seedS, with README.txt (the command) and the run's config.yaml.
# Overrides are passed to evaluate (the env.* keys the policy was trained with, e.g. env.ego_position=true).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
group=$1 setting=$2 run=$3; shift 3
base=${run%_seed*} seed=${run##*_seed}
out=experiments/results/$group/${base}_shield_seed$seed
mkdir -p "$out"
cp experiments/results/$group/$run/config.yaml "$out/"
cat > "$out/README.txt" <<TXT
evaluated, not trained: the $run clone (outputs/$group/$run/policy.pt, not committed) under eval.shield=true, $(date -u +%F)
config.yaml: the imitation run's config (copied from $run); the shield is recorded in each eval JSON's eval.shield
command (MODE sampled or greedy, GREEDY false/true):
python -m swarm_ppo.evaluate experiment=$setting torch_threads=1 $* eval.checkpoint=outputs/$group/$run/policy.pt eval.shield=true eval.num_maps=200 eval.greedy=GREEDY eval.out=\$PWD/$out/eval_MODE.json
TXT
for mode in sampled greedy; do
  greedy=false; [[ $mode == greedy ]] && greedy=true
  [[ -f $out/eval_$mode.json ]] && continue
  $PY -m swarm_ppo.evaluate experiment="$setting" torch_threads=1 "$@" eval.checkpoint="outputs/$group/$run/policy.pt" \
    eval.shield=true eval.num_maps=200 eval.greedy=$greedy eval.out="$PWD/$out/eval_$mode.json" \
    hydra.run.dir="outputs/$group/eval/${base}_shield_seed$seed/$mode" | tail -n 3
done
