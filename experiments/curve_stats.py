"""Training-curve numbers of a run's metrics.jsonl (one line per 100 episodes), as the headline tables of
experiments/exp1.md, exp2.md and exp3.md (paper_eval_table.py --write) and the tables of their appendices quote them:

    python experiments/curve_stats.py experiments/results/exp3_p10_20_160k_seed0 --spans 2000 20000 80000 160000

prints JSON: the first block with reached-all >= 0.95, the blocks after episode 2,000 that miss a delivery, and
per span (episodes (a, b]) the means of reached-all, collision-free, collisions per episode, episode length,
reward, policy entropy and explained variance, and the same over the last 1,000 episodes."""

import argparse
import json
import statistics
from pathlib import Path

KEYS = ("reached_all_rate", "collision_free_rate", "collisions", "episode_length", "reward_mean", "loss_entropy",
        "explained_variance", "loss_total")


def span_means(rows: list[dict], block: int) -> dict:
    # `collisions` is the block's total (block: episodes per metrics line): divide for a per-episode figure
    means = {key: statistics.fmean(r[key] for r in rows) for key in KEYS}
    means["collisions_per_episode"] = means.pop("collisions") / block
    return {"blocks": len(rows), **{k: round(v, 4) for k, v in means.items()}}


def stats(run: Path, spans: list[int]) -> dict:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    block = rows[0]["episodes"]  # the first line closes the first block
    first = next((r["episodes"] for r in rows if r["reached_all_rate"] >= 0.95), None)
    after = [r for r in rows if r["episodes"] > 2000]
    out = {"run": str(run), "episodes": rows[-1]["episodes"], "first_block_reached_95": first,
           "blocks_after_2000": len(after), "blocks_after_2000_missing_a_delivery":
           sum(r["reached_all_rate"] < 1.0 for r in after), "spans": {}}
    for lo, hi in zip(spans, spans[1:], strict=False):
        chunk = [r for r in rows if lo < r["episodes"] <= hi]
        if chunk:
            out["spans"][f"{lo}-{hi}"] = span_means(chunk, block)
    out["last_1000"] = span_means(rows[-(1000 // block):], block)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a directory with metrics.jsonl")
    parser.add_argument("--spans", type=int, nargs="+", default=[0, 2000, 20000, 80000, 160000])
    args = parser.parse_args()
    print(json.dumps(stats(args.run, args.spans), indent=1))


if __name__ == "__main__":
    main()
