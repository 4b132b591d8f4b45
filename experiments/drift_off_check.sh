#!/usr/bin/env bash
# Issue 44's first target: with every perturbation off, evaluations are what they were before the drift existed.
# Runs the same evaluations in the checkout BEFORE (e.g. `git worktree add /tmp/before 62b96b5`) and in this one,
# and compares the eval.json files with the wall-clock fields left out (they differ run to run by design):
#   bash experiments/drift_off_check.sh /tmp/before
set -euo pipefail
cd "$(dirname "$0")/.."
before=$(cd "$1" && pwd) after=$PWD
out=${OUT:-$(mktemp -d)}
py=$after/.venv/bin/python
runs=(
  "exp1_oracle experiment=exp1 eval.controller=oracle eval.num_maps=50"
  "exp1_corner experiment=exp1 eval.controller=corner eval.num_maps=50 eval.particles=[2,5] env.start_box=3"
  "nav_scale experiment=nav_scale eval.checkpoint=$after/experiments/models/nav_scale.pt data.generator=rooms eval.num_maps=20"
)
for run in "${runs[@]}"; do
  read -r name args <<< "$run"
  for side in before after; do
    dir=$([ $side = before ] && echo "$before" || echo "$after")
    # shellcheck disable=SC2086
    (cd "$dir" && $py -m swarm_ppo.evaluate $args torch_threads=1 logger.progress=false \
       hydra.run.dir="$out/$side/$name" eval.out=eval.json > /dev/null 2>&1)
  done
done
$py - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])


def strip(d):
    """Everything but the wall-clock fields."""
    if isinstance(d, dict):
        return {k: strip(v) for k, v in d.items() if not k.startswith("seconds")}
    return [strip(v) for v in d] if isinstance(d, list) else d


def leaves(d, prefix=""):
    out = {}
    for k, v in d.items():
        out.update(leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


report = {}
for run in sorted(p.name for p in (out / "after").iterdir()):
    a, b = (strip(json.loads((out / side / run / "eval.json").read_text())) for side in ("before", "after"))
    la, lb = leaves(a), leaves(b)
    same = sorted(k for k in la.keys() & lb.keys() if la[k] == lb[k])
    report[run] = {
        "episodes": sum(len(r["episodes"]["steps"]) for r in b["rows"]),
        "every_shared_value_identical": len(same) == len(la.keys() & lb.keys()),
        "differing": sorted(k for k in la.keys() & lb.keys() if la[k] != lb[k]),
        # the config keys the drift added (each at its "off" value) and the levers that left (at theirs)
        "only_before": {k: la[k] for k in sorted(la.keys() - lb.keys())},
        "only_after": {k: lb[k] for k in sorted(lb.keys() - la.keys())},
    }
print(json.dumps(report, indent=1))
PY
