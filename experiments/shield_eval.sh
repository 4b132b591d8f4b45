#!/usr/bin/env bash
# A trained policy under the one-step shield (eval.shield=true), nothing retrained: rule_eval.sh with the shield.
#   bash experiments/shield_eval.sh GROUP SETTING RUN [override ...]
#   bash experiments/shield_eval.sh targets target5 target5_dagger1_seed0
# writes experiments/results/GROUP/<RUN without _seedS>_shield_seedS (experiments/rule_eval.sh says how).
set -euo pipefail
exec bash "$(dirname "$0")/rule_eval.sh" "$1" "$2" "$3" shield eval.shield=true "${@:4}"
