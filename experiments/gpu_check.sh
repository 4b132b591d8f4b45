#!/usr/bin/env bash
# The GPU check of issue 14, prepared to run as ONE call of the device tool (at most 10 minutes):
#   1. a venv with the CUDA build of torch and this package (`pip install -e '.[dev]'`),
#   2. the CUDA tests (`pytest -m cuda`, tests/test_cuda.py),
#   3. the host syncs of one rollout and one update, counted (torch.cuda.set_sync_debug_mode),
#   4. `bench train` (exp1, exp2; rates, then the --profile time split) and `bench env` (B = 4,096 and
#      65,536) on the GPU, then the same on the CPU of the same machine, so ratios are side by side,
#   5. experiment 2 (the paper's settings) trained on the GPU for whatever time is left, stopped with
#      SIGTERM (the trainer checkpoints and exits 143), its metrics.jsonl and a rate/extrapolation summary.
# Everything comes back under $OUT (default ./gpu_out): 8 files on CUDA, the most the device tool returns.
#
# On the device machine (which reaches no package index: carry wheels and point WHEEL_DIR at them, or
# use the image's own CUDA torch with TORCH_SPEC=system):
#   OUT=$OUT WHEEL_DIR=.whl TORCH_SPEC=system bash experiments/gpu_check.sh
# On a CPU-only machine, to try the script itself (tiny sizes, the project's .venv, no install):
#   DEVICE=cpu SMOKE=1 SKIP_INSTALL=1 bash experiments/gpu_check.sh
#
# Knobs (environment variables): DEVICE (cuda | cpu), OUT, SMOKE (1: tiny sizes), SKIP_INSTALL (1: use
# $PYTHON as it is), PYTHON (default .venv/bin/python when SKIP_INSTALL=1, else the new venv's), VENV,
# TORCH_SPEC (pip arguments for torch; "system": keep the interpreter's torch via --system-site-packages),
# WHEEL_DIR (offline install from these wheels), EXTRAS (default [dev]; empty: the run-time dependencies
# only, fewer wheels to carry; pytest then comes from the image), TOTAL_SECONDS (the whole script's
# budget, default 540), GPU_TRAIN_SECONDS (the exp2 run's limit; default: what TOTAL_SECONDS leaves),
# TRAIN_OVERRIDES (extra Hydra overrides for the exp2 run), BENCH_VARIANTS / BENCH_ITERATIONS (device bench train; variants are words, each an override),
# CPU_BENCH_VARIANTS / CPU_BENCH_ITERATIONS / CPU_ENV_STEPS (the CPU side-by-side runs, kept short),
# STEPS (which of "tests syncs bench train" to run: a second, shorter call can train exp2 alone).
set -euo pipefail

cd "$(dirname "$0")/.."  # the repository root, wherever the script is called from
SECONDS=0                # bash's own clock: the exp2 run gets what the steps before it left

DEVICE=${DEVICE:-cuda}
OUT=${OUT:-./gpu_out}
SMOKE=${SMOKE:-0}
SKIP_INSTALL=${SKIP_INSTALL:-0}
TORCH_SPEC=${TORCH_SPEC:-"torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"}
WHEEL_DIR=${WHEEL_DIR:-}
VENV=${VENV:-/tmp/gpu_check_venv}
TOTAL_SECONDS=${TOTAL_SECONDS:-540}  # 10-minute call limit less a minute for the machine's transfers
TRAIN_OVERRIDES=${TRAIN_OVERRIDES:-}
STEPS=${STEPS:-tests syncs bench train}
wants() { [[ " $STEPS " == *" $1 "* ]]; }
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)  # absolute: the trainer's run directory and pytest's log are written from here

case "$DEVICE" in
  cuda | cuda:* | cpu) ;;
  *) echo "gpu_check.sh: DEVICE=$DEVICE is not allowed; choose cuda, cuda:N or cpu" >&2; exit 2 ;;
esac

# ---------------------------------------------------------------- sizes: the real check, or the smoke test
if [[ "$SMOKE" == 1 ]]; then
  # A few seconds per step on 2 loaded cores: proves the script's plumbing, measures nothing.
  TRAIN_BENCH=(--experiments exp1 --variants compute=paper --iterations 1 --repeats 1)
  CPU_TRAIN_BENCH=("${TRAIN_BENCH[@]}")
  ENV_BENCH=(--batch-sizes 64 --steps 5 --repeats 1 --maps 5)
  CPU_ENV_BENCH=("${ENV_BENCH[@]}")
  # The learning-test sizes of tests/test_train.py (SMOKE there), with an episode target the time limit
  # reaches first, so the SIGTERM stop and its checkpoint are exercised.
  SIZE_OVERRIDES=(ppo.total_episodes=1000000 ppo.num_envs=8 ppo.rollout_steps=16 ppo.epochs=1 ppo.minibatches=2
                  env.max_steps=10 data.num_maps=16 logger.log_every_episodes=8)
  DEFAULT_TRAIN_SECONDS=60
  SYNC_OVERRIDES=(ppo.num_envs=8 ppo.rollout_steps=16 ppo.epochs=1 ppo.minibatches=2 env.max_steps=10)
else
  TRAIN_BENCH=(--experiments exp1 exp2 --variants ${BENCH_VARIANTS:-compute=paper compute.precision=bf16}
               --iterations "${BENCH_ITERATIONS:-3}")
  # The CPU runs are the baseline the GPU is compared with, not the object of study: one variant, fewer
  # iterations and env steps, so that both fit beside the GPU work in one call.
  CPU_TRAIN_BENCH=(--experiments exp1 exp2 --profile --variants ${CPU_BENCH_VARIANTS:-compute=paper}
                   --iterations "${CPU_BENCH_ITERATIONS:-2}" --repeats 3)
  ENV_BENCH=(--batch-sizes 4096 65536)
  CPU_ENV_BENCH=(--batch-sizes 4096 65536 --steps "${CPU_ENV_STEPS:-20}" --repeats 3 --maps 20)
  SIZE_OVERRIDES=()  # the paper's settings: experiment=exp2 as it stands (160,000 episodes)
  DEFAULT_TRAIN_SECONDS=
  SYNC_OVERRIDES=()  # the paper's sizes: 64 envs x 64 steps, 4 epochs x 4 minibatches
fi

# ---------------------------------------------------------------- 1. the environment
if [[ "$SKIP_INSTALL" == 1 ]]; then
  PY=${PYTHON:-.venv/bin/python}
else
  PIP_SOURCE=()
  if [[ -n "$WHEEL_DIR" ]]; then
    # no index can be reached: resolve everything from the carried wheels
    PIP_SOURCE=(--no-index --find-links "$WHEEL_DIR")
  fi
  if [[ "$TORCH_SPEC" == system ]]; then
    # the image's interpreter already holds a CUDA torch (several hundred MB, too big to carry)
    python3 -m venv --system-site-packages "$VENV"
  else
    python3 -m venv "$VENV"
    # shellcheck disable=SC2086  # TORCH_SPEC is a list of pip arguments on purpose
    "$VENV/bin/python" -m pip install --quiet "${PIP_SOURCE[@]}" $TORCH_SPEC
  fi
  # No build isolation: the isolated build would fetch setuptools from an index the machine cannot reach;
  # the venv's own setuptools builds the editable install instead (pyproject.toml asks for >= 68).
  "$VENV/bin/python" -c 'import setuptools, sys; sys.exit(int(setuptools.__version__.split(".")[0]) < 68)' \
    || "$VENV/bin/python" -m pip install --quiet "${PIP_SOURCE[@]}" 'setuptools>=68'
  "$VENV/bin/python" -m pip install --quiet --no-build-isolation "${PIP_SOURCE[@]}" -e ".${EXTRAS-[dev]}"
  PY=$VENV/bin/python
fi
export PYTHONUNBUFFERED=1  # the device tool returns the output's tail; keep it in order
"$PY" - "$DEVICE" <<'EOF'
import sys, torch
device = sys.argv[1]
print(f"torch {torch.__version__}, CUDA build {torch.version.cuda}, cuda available: {torch.cuda.is_available()}")
if device.startswith("cuda"):
    if not torch.cuda.is_available():
        sys.exit("gpu_check.sh: DEVICE=cuda but torch sees no GPU; use DEVICE=cpu")
    print("gpu:", torch.cuda.get_device_name(torch.device(device)))
EOF

# Each step's exit status is recorded, not fatal: one failing step must not cost the rest of the call.
declare -A STATUS
step() {  # step NAME COMMAND...: run it, log its time and status
  local name=$1 rc=0 t0=$SECONDS
  shift
  echo "=== $name ($((SECONDS)) s into the script)"
  "$@" || rc=$?
  STATUS[$name]=$rc
  echo "=== $name: exit $rc after $((SECONDS - t0)) s"
}

# ---------------------------------------------------------------- 2. the CUDA tests
# -m cuda replaces the default `-m 'not slow'`; without a GPU every one of them reports skipped.
wants tests && step pytest_cuda bash -c "set -o pipefail; '$PY' -m pytest -m cuda -rs -q tests/test_cuda.py 2>&1 \
  | tee '$OUT/pytest_cuda.log'"

# ---------------------------------------------------------------- 3. host syncs of the hot loop
# One Trainer.collect() and one Trainer.update() per experiment (after a warm-up iteration), counted two ways:
# torch.cuda.set_sync_debug_mode("warn") (CUDA only: every sync the device saw, by the Python line that
# raised it), and a dispatch mode that sees each aten op that must read device memory back (any device: on
# CPU it lists where CUDA would wait), by the innermost swarm_ppo/ frame. The counts go into summary.json;
# docs/performance.md ("GPU path (issue 14)") lists the sites from the code.
SYNCS_JSON=$(mktemp /tmp/gpu_check_syncs.XXXXXX)
wants syncs && step syncs "$PY" - "$DEVICE" "$SYNCS_JSON" "${SYNC_OVERRIDES[@]}" <<'PYTHON'
import collections, json, sys, tempfile, traceback, warnings
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torch.utils._python_dispatch import TorchDispatchMode

from swarm_ppo.core.cli import CONFIG_DIR
from swarm_ppo.core.config import validate
from swarm_ppo.learn.train import Trainer

device, out, sizes = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
READ_BACK = {"_local_scalar_dense", "nonzero", "masked_select", "_unique2", "equal"}  # .item(), bool(t), masks


class ReadBacks(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.sites = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func._schema.name.split("::")[-1]
        to_host = name in ("_to_copy", "copy_") and any(isinstance(a, torch.Tensor) and a.is_cuda for a in args) \
            and "cpu" in str(kwargs or "") + str([a.device for a in args if isinstance(a, torch.Tensor)])
        # on CUDA only reads of device memory wait (Adam keeps its step counts on the host); on CPU every
        # read-back op is listed, as the place CUDA would wait
        on_device = device == "cpu" or any(isinstance(a, torch.Tensor) and a.is_cuda for a in args)
        if (name in READ_BACK and on_device) or to_host:
            ours = [f for f in traceback.extract_stack() if "/swarm_ppo/" in f.filename]
            where = f"{Path(ours[-1].filename).name}:{ours[-1].lineno}" if ours else "elsewhere"
            self.sites[f"{name} {where}"] += 1
        return func(*args, **(kwargs or {}))


result = {}
for experiment in ("exp1", "exp2"):
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        config = validate(compose("config", overrides=[f"experiment={experiment}", f"device={device}",
                                                       "data.num_maps=64", "logger.progress=false", *sizes]))
    trainer = Trainer(config, Path(tempfile.mkdtemp()))
    trainer.collect(), trainer.update()  # warm-up: first-call allocations and cuDNN's algorithm choice
    for phase, fn in (("collect", trainer.collect), ("update", trainer.update)):
        with warnings.catch_warnings(record=True) as caught, ReadBacks() as read_backs:
            warnings.simplefilter("always")
            if device.startswith("cuda"):
                torch.cuda.set_sync_debug_mode("warn")
            try:
                fn()
            finally:
                if device.startswith("cuda"):
                    torch.cuda.set_sync_debug_mode("default")
        synced = collections.Counter(f"{Path(w.filename).name}:{w.lineno}" for w in caught
                                     if "synchroniz" in str(w.message))
        result[f"{experiment}/{phase}"] = {
            "rollout_steps": config.ppo.rollout_steps, "minibatches": config.ppo.epochs * config.ppo.minibatches,
            "cuda_sync_debug_warnings": sum(synced.values()) if device.startswith("cuda") else None,
            "cuda_sync_debug_sites": dict(synced.most_common()),
            "read_back_ops": dict(read_backs.sites.most_common())}
text = json.dumps(result, indent=1)
out.write_text(text)
print(text)
PYTHON

# ---------------------------------------------------------------- 4. benchmarks, device then CPU
# On CUDA --profile waits for the device at the end of every section (some 300 synchronisations per
# iteration): the rates come from a run without it, the time split from a second run with it.
if wants bench; then
  step bench_train_"$DEVICE" "$PY" -m swarm_ppo.bench train --device "$DEVICE" "${TRAIN_BENCH[@]}" \
    --out "$OUT/bench_train_$DEVICE.json"
  if [[ "$DEVICE" != cpu ]]; then
    step bench_train_"$DEVICE"_profile "$PY" -m swarm_ppo.bench train --device "$DEVICE" "${TRAIN_BENCH[@]}" \
      --profile --out "$OUT/bench_train_${DEVICE}_profile.json"
  fi
  step bench_env_"$DEVICE" "$PY" -m swarm_ppo.bench env --device "$DEVICE" "${ENV_BENCH[@]}" \
    --out "$OUT/bench_env_$DEVICE.json"
  if [[ "$DEVICE" != cpu ]]; then
    step bench_train_cpu "$PY" -m swarm_ppo.bench train --device cpu "${CPU_TRAIN_BENCH[@]}" \
      --out "$OUT/bench_train_cpu.json"
    step bench_env_cpu "$PY" -m swarm_ppo.bench env --device cpu "${CPU_ENV_BENCH[@]}" \
      --out "$OUT/bench_env_cpu.json"
  fi
fi

# ---------------------------------------------------------------- 5. experiment 2, as far as the time goes
# The run gets what is left of TOTAL_SECONDS, less 45 s for the stop (the trainer finishes its current
# update and writes a checkpoint) and the summary below.
TRAIN_SECONDS=${GPU_TRAIN_SECONDS:-${DEFAULT_TRAIN_SECONDS:-$((TOTAL_SECONDS - SECONDS - 45))}}
RUN_DIR=$(mktemp -d /tmp/gpu_check_exp2.XXXXXX)
if ! wants train; then
  STATUS[train_exp2]=skipped
elif ((TRAIN_SECONDS < 30)); then
  echo "=== exp2 training skipped: only ${TRAIN_SECONDS} s left of TOTAL_SECONDS=$TOTAL_SECONDS"
  STATUS[train_exp2]=skipped
else
  # SIGTERM at the limit, SIGKILL 60 s later if an update hangs; timeout exits 124 when it sent the TERM.
  # shellcheck disable=SC2086  # TRAIN_OVERRIDES is a list of overrides on purpose
  step train_exp2 timeout --signal=TERM --kill-after=60 "$TRAIN_SECONDS" \
    "$PY" -m swarm_ppo.train experiment=exp2 device="$DEVICE" logger.progress=false logger.tensorboard=false \
    "${SIZE_OVERRIDES[@]}" $TRAIN_OVERRIDES hydra.run.dir="$RUN_DIR"
fi
TRAIN_RC=${STATUS[train_exp2]}
if [[ -f "$RUN_DIR/metrics.jsonl" ]]; then
  cp "$RUN_DIR/metrics.jsonl" "$OUT/exp2_metrics.jsonl"
fi

# ---------------------------------------------------------------- the summary: statuses, rate, extrapolation
STATUS_LINES=$(for k in "${!STATUS[@]}"; do echo "$k=${STATUS[$k]}"; done)
"$PY" - "$OUT" "$DEVICE" "${TRAIN_SECONDS}" "$STATUS_LINES" "$SYNCS_JSON" <<'EOF'
import json, sys
from pathlib import Path

import torch

out, device, train_seconds, status_lines, syncs = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3]), sys.argv[4], \
    Path(sys.argv[5])
status = dict(line.split("=", 1) for line in status_lines.splitlines() if line)
summary = {"device": device, "torch": torch.__version__, "torch_cuda": torch.version.cuda,
           "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
           "exit_status": status, "exp2": None,
           "host_syncs": json.loads(syncs.read_text()) if syncs.stat().st_size else None}
metrics = out / "exp2_metrics.jsonl"
rows = [json.loads(line) for line in metrics.read_text().splitlines()] if metrics.exists() else []
if rows:
    last = rows[-1]
    # the time limit includes start-up (imports, map generation): the rate is a lower bound
    episodes_per_s = last["episodes"] / train_seconds
    summary["exp2"] = {"time_limit_s": train_seconds, "metric_lines": len(rows), "episodes": last["episodes"],
                       "env_steps": last["env_steps"], "episodes_per_s_lower_bound": episodes_per_s,
                       "env_steps_per_s_lower_bound": last["env_steps"] / train_seconds,
                       "minutes_for_160000_episodes_at_that_rate": 160000 / episodes_per_s / 60,
                       "last_reached_all_rate": last["reached_all_rate"],
                       "last_collision_free_rate": last["collision_free_rate"]}
text = json.dumps(summary, indent=1)
(out / "summary.json").write_text(text + "\n")
print(text)
EOF

rm -f "$SYNCS_JSON"  # now in summary.json

# The script fails if any step failed; a training run stopped by the time limit (124) is the plan.
failed=0
for name in "${!STATUS[@]}"; do
  rc=${STATUS[$name]}
  if [[ "$rc" != 0 && "$rc" != skipped && ! ("$name" == train_exp2 && "$rc" == 124) ]]; then
    echo "gpu_check.sh: step $name failed (exit $rc)" >&2
    failed=1
  fi
done
if [[ "$TRAIN_RC" != skipped && ! -f "$OUT/exp2_metrics.jsonl" ]]; then
  echo "gpu_check.sh: the exp2 run wrote no metrics.jsonl" >&2
  failed=1
fi
echo "results under $OUT: $(ls "$OUT" | tr '\n' ' ')"
exit "$failed"
