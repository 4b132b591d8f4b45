"""Measures the learning regression tests' outcomes over seeds and perturbed float rounding (issue 20).

    python experiments/learning_margins.py nav1 --seeds 0 1 2 3 4 --perturb none
    python experiments/learning_margins.py nav1 --seeds 0 1 2 --perturb mkldnn_off threads1 bf16

Each run appends one JSON line {test, seed, perturb, outcome, seconds} to
experiments/results/learning_margins/<test>.jsonl; docs/reliability.md tabulates them and derives the tests'
bounds. `mkldnn_off` runs the convolutions through PyTorch's native kernels instead of oneDNN, `threads1` sums
in another order on one thread, `bf16` autocasts the network: three other roundings of the same trajectory,
standing in for another CPU's kernels."""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests.learning import EXP1, NAV1, exp1_outcome, nav1_outcome  # noqa: E402

OUTCOMES = {"nav1": nav1_outcome, "exp1": exp1_outcome}
DEFAULT_EPISODES = {name: int(next(o for o in overrides if o.startswith("ppo.total_episodes=")).split("=")[1])
                    for name, overrides in (("nav1", NAV1), ("exp1", EXP1))}
PERTURB = {"none": (), "mkldnn_off": (), "threads1": ("torch_threads=1",), "bf16": ("compute.precision=bf16",)}
OUT = Path(__file__).resolve().parent / "results" / "learning_margins"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("test", choices=sorted(OUTCOMES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--perturb", nargs="+", choices=sorted(PERTURB), default=["none"])
    parser.add_argument("--episodes", type=int, default=None, help="ppo.total_episodes (default: the test's)")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    for perturb in args.perturb:
        for seed in args.seeds:
            torch.backends.mkldnn.enabled = perturb != "mkldnn_off"
            start = time.perf_counter()
            episodes = (f"ppo.total_episodes={args.episodes}",) if args.episodes else ()
            with tempfile.TemporaryDirectory() as run_dir:
                outcome = OUTCOMES[args.test](Path(run_dir) / "run", f"seed={seed}", *PERTURB[perturb], *episodes)
            line = {"test": args.test, "episodes": args.episodes or DEFAULT_EPISODES[args.test], "seed": seed,
                    "perturb": perturb, "outcome": outcome,
                    "seconds": round(time.perf_counter() - start, 1), "cpu": cpu_model()}
            print(json.dumps(line), flush=True)
            with open(OUT / f"{args.test}.jsonl", "a") as f:
                f.write(json.dumps(line) + "\n")


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    main()
