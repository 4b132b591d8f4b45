#!/usr/bin/env bash
# bash experiments/shield_eval.sh GROUP SETTING RUN [override ...]: (the *_shield_seedS result directories) evaluate outputs/GROUP/RUN/policy.pt under eval.shield into
# experiments/results/GROUP/<RUN without _seedS>_shield_seedS (sampled and greedy), with README.txt and config.yaml
set -euo pipefail
cd "$(dirname "$0")/.."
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
  .venv/bin/python -m swarm_ppo.evaluate experiment="$setting" torch_threads=1 "$@" eval.checkpoint="outputs/$group/$run/policy.pt" \
    eval.shield=true eval.num_maps=200 eval.greedy=$greedy eval.out="$PWD/$out/eval_$mode.json" \
    hydra.run.dir="outputs/$group/eval/${base}_shield_seed$seed/$mode" | tail -n 3
done
