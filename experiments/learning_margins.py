"""Measures the learning regression tests' outcomes over seeds and perturbed float rounding (issue 20).

    python experiments/learning_margins.py nav1 --seeds 0 1 2 3 4 --perturb none
    python experiments/learning_margins.py nav1 --seeds 0 1 2 --perturb mkldnn_off threads1 bf16
    python experiments/learning_margins.py target1_model --perturb none           # a shipped model, seeds 0-4
    python experiments/learning_margins.py target1_model --seeds 0 --perturb mkldnn_off threads1 bf16
    (the same two for target5_block_model, nav_mixed_model, nav_mixed_hybrid_model, nav_scale_model,
    nav_scale_drift_model and flow_track_model)
    python experiments/learning_margins.py summary   # the table of docs/reliability.md

Each run appends one JSON line {test, seed, perturb, outcome, seconds} to
experiments/results/learning_margins/<test>.jsonl; docs/reliability.md tabulates them and derives the tests'
bounds. `mkldnn_off` runs the convolutions through PyTorch's native kernels instead of oneDNN, `threads1` sums
in another order on one thread, `bf16` autocasts the network: three other roundings of the same trajectory,
standing in for another CPU's kernels."""

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from swarm_ppo.core.config import validate  # noqa: E402
from swarm_ppo.evaluation.timing import cpu_model  # noqa: E402
from tests.learning import (  # noqa: E402
    EXP1,
    EXP2,
    FLOW_TRACK,
    NAV1,
    NAV_MIXED,
    NAV_MIXED_HYBRID,
    NAV_SCALE,
    NAV_SCALE_DRIFT,
    TARGET1,
    TARGET5_BLOCK,
    compose_config,
    exp1_outcome,
    exp2_outcome,
    flow_track_model_outcome,
    nav1_outcome,
    nav_mixed_hybrid_model_outcome,
    nav_mixed_model_outcome,
    nav_scale_drift_model_outcome,
    nav_scale_model_outcome,
    target1_model_outcome,
    target5_block_model_outcome,
)

# *_model trains nothing: it evaluates a shipped model (experiments/models/target1.pt: 120,000 episodes;
# target5_block.pt: the oracle clone, no PPO episodes; nav_mixed.pt, nav_scale.pt: 60,000)
OUTCOMES = {"nav1": nav1_outcome, "exp1": exp1_outcome, "exp2": exp2_outcome, "target1_model": target1_model_outcome,
            "target5_block_model": target5_block_model_outcome, "nav_mixed_model": nav_mixed_model_outcome,
            "nav_mixed_hybrid_model": nav_mixed_hybrid_model_outcome, "nav_scale_model": nav_scale_model_outcome,
            "nav_scale_drift_model": nav_scale_drift_model_outcome, "flow_track_model": flow_track_model_outcome}
TEST_OVERRIDES = {"nav1": NAV1, "exp1": EXP1, "exp2": EXP2, "target1_model": TARGET1,
                  "target5_block_model": TARGET5_BLOCK, "nav_mixed_model": NAV_MIXED,
                  "nav_mixed_hybrid_model": NAV_MIXED_HYBRID, "nav_scale_model": NAV_SCALE,
                  "nav_scale_drift_model": NAV_SCALE_DRIFT, "flow_track_model": FLOW_TRACK}
TRAINED_EPISODES = {"target1_model": 120_000, "target5_block_model": 0, "nav_mixed_model": 60_000,
                    "nav_mixed_hybrid_model": 60_000, "nav_scale_model": 60_000, "nav_scale_drift_model": 60_000,
                    "flow_track_model": 0}
PERTURB = {"none": (), "mkldnn_off": (), "threads1": ("torch_threads=1",), "bf16": ("compute.precision=bf16",),
           "fast": ("compute=fast",)}  # fast: the test's other lever, itself another rounding
OUT = Path(__file__).resolve().parent / "results" / "learning_margins"


def summary() -> str:
    """The Markdown table of docs/reliability.md: per test, episodes, perturbation and outcome, the outcome's
    minimum, median and maximum over the seeds run."""
    rows = ["| test | episodes | rounding | seeds | outcome | min | median | max |",
            "|---|---|---|---|---|---|---|---|"]
    for file in sorted(OUT.glob("*.jsonl")):
        runs = [json.loads(line) for line in file.read_text().splitlines()]
        for key in dict.fromkeys((r["episodes"], r["perturb"]) for r in runs):
            group = [r for r in runs if (r["episodes"], r["perturb"]) == key]
            for name in OUTCOME_NAMES:
                values = sorted(r["outcome"][name] for r in group if name in r["outcome"])
                if values:
                    rows.append(f"| {file.stem} | {key[0]:,} | {key[1]} | {len(group)} | {name} | {values[0]:.3f} | "
                                f"{statistics.median(values):.3f} | {values[-1]:.3f} |")
    return "\n".join(rows)


OUTCOME_NAMES = ("reached", "free_learned", "free_blind", "free_corner", "random", "reached_greedy", "dose",
                 "dose_greedy")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test", choices=[*sorted(OUTCOMES), "summary"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--perturb", nargs="+", choices=sorted(PERTURB), default=["none"])
    parser.add_argument("--episodes", type=int, default=None, help="ppo.total_episodes (default: the test's)")
    args = parser.parse_args()
    if args.test == "summary":
        print(summary())
        return
    OUT.mkdir(parents=True, exist_ok=True)
    for perturb in args.perturb:
        for seed in args.seeds:
            torch.backends.mkldnn.enabled = perturb != "mkldnn_off"
            start = time.perf_counter()
            episodes = (f"ppo.total_episodes={args.episodes}",) if args.episodes else ()
            with tempfile.TemporaryDirectory() as run_dir:
                outcome = OUTCOMES[args.test](Path(run_dir) / "run", f"seed={seed}", *PERTURB[perturb], *episodes)
            default = (TRAINED_EPISODES[args.test] if args.test in TRAINED_EPISODES else
                       validate(compose_config(*TEST_OVERRIDES[args.test])).ppo.total_episodes)
            line = {"test": args.test, "episodes": args.episodes or default, "seed": seed,
                    "perturb": perturb, "outcome": outcome,
                    "seconds": round(time.perf_counter() - start, 1), "cpu": cpu_model()}
            print(json.dumps(line), flush=True)
            with open(OUT / f"{args.test}.jsonl", "a") as f:
                f.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()
