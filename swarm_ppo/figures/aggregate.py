"""`python -m swarm_ppo.aggregate RUN_DIR [RUN_DIR ...] [--last 10] [--out-md table.md] [--out-png fig.png]`

Combines training runs of one experiment (its seeds): runs whose configs (`config.yaml`) differ in
anything but the seed, or the same run given twice, are refused. Each run's final value of a metric is the mean
of its last K logged blocks (K = --last); across runs the table gives their mean and a 95% confidence
interval from the t-distribution with n-1 degrees of freedom (none for a single run). The figure draws
each metric per block: the mean over runs and its 95% band. Runs of different lengths are compared on
the blocks they all have.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from swarm_ppo.core.atomic import atomic_write
from swarm_ppo.core.config import dotted_leaves
from swarm_ppo.core.stats import mean_t_halfwidth
from swarm_ppo.figures.curves import draw_band, episode_ticks, read_metrics, running_mean, stack
from swarm_ppo.learn.checkpoint import NOT_READ_BY_TRAINING, RESUME_MAY_CHANGE, saved_config

FINAL_METRICS = ("reached_all_rate", "collision_free_rate", "collisions", "episode_length", "reward_mean",
                 "loss_total")
# Keys runs of one configuration may differ in: the seeds, and what changes neither the algorithm nor its
# inputs (how long and where a run ran, how it logged; what training never reads). Unequal logging is
# reported by the block check of load_runs. ppo.init_policy: each seed of a fine-tune starts from its own seed's
# clone.
MAY_DIFFER = ("seed", "data.seed", "ppo.init_policy", *RESUME_MAY_CHANGE, *NOT_READ_BY_TRAINING)
LABELS = {"reached_all_rate": "reached-all rate", "collision_free_rate": "collision-free rate",
          "collisions": "collisions per block", "episode_length": "episode length", "reward_mean": "episode reward",
          "loss_total": r"loss $L^{CLIP+VF+S}$"}


class MetricsError(ValueError):
    """A run directory whose metrics cannot be used; the message names the file (and line)."""


def load_metrics(run_dir: str | Path) -> list[dict]:
    """The metrics lines of a run, each checked to hold `episodes` and every final metric as a number."""
    try:
        rows = read_metrics(run_dir)
    except (FileNotFoundError, ValueError) as exc:
        raise MetricsError(str(exc)) from None
    path = Path(run_dir) / "metrics.jsonl"
    if not rows:
        raise MetricsError(f"{path}: no metrics lines yet")
    for number, row in enumerate(rows, 1):
        if not isinstance(row, dict):
            raise MetricsError(f"{path}:{number}: not a JSON object")
        missing = [k for k in ("episodes", *FINAL_METRICS) if k not in row]
        if missing:
            raise MetricsError(f"{path}:{number}: missing {', '.join(missing)}")
        wrong = [k for k in ("episodes", *FINAL_METRICS)
                 if isinstance(row[k], bool) or not isinstance(row[k], int | float)]
        if wrong:
            raise MetricsError(f"{path}:{number}: not a number: {', '.join(f'{k}={row[k]!r}' for k in wrong)}")
        if row.get("block", number) != number:  # two writers interleaved, or lines were copied
            raise MetricsError(f"{path}:{number}: block {row['block']} where block {number} belongs; the file "
                               "repeats or skips blocks")
    return rows


def run_config(run_dir: str | Path) -> dict:
    """A run's saved config (config.yaml) as leaf keys, over today's defaults (keys added since a run
    was trained read as the defaults that reproduce it)."""
    import yaml

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise MetricsError(f"{path}: no such file (aggregate compares the runs' configs)")
    try:
        saved = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MetricsError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(saved, dict):
        raise MetricsError(f"{path}: not a config mapping")
    return dotted_leaves(saved_config({"config": saved}))


def check_same_config(run_dirs: list[str | Path]) -> None:
    """Refuse a run given twice, and runs whose configs differ in anything but MAY_DIFFER."""
    resolved = [Path(d).resolve() for d in run_dirs]
    twice = next((d for i, d in enumerate(run_dirs) if resolved[i] in resolved[:i]), None)
    if twice is not None:
        raise MetricsError(f"{twice}: given twice; each run counts once")
    first, *others = [run_config(d) for d in run_dirs]
    for run_dir, config in zip(run_dirs[1:], others, strict=True):
        differ = [f"{k}: {first.get(k)!r} vs {config.get(k)!r}" for k in sorted(first.keys() | config.keys())
                  if not k.startswith(MAY_DIFFER) and first.get(k) != config.get(k)]
        if differ:
            raise MetricsError(f"{run_dir}: its config differs from {run_dirs[0]}'s in more than the seed "
                               f"({'; '.join(differ)}); aggregate the seeds of one configuration, and compare "
                               "configurations with swarm_ppo.curves")


def load_runs(run_dirs: list[str | Path]) -> list[list[dict]]:
    """Every run's metrics, checked to log at the same episodes on the blocks they share."""
    if not run_dirs:
        raise MetricsError("no run directories given")
    runs = [load_metrics(d) for d in run_dirs]
    check_same_config(run_dirs)
    episodes, _ = stack(runs, "episodes")
    for run_dir, run in zip(run_dirs[1:], runs[1:], strict=True):
        theirs = [row["episodes"] for row in run[: len(episodes)]]
        if theirs != episodes.tolist():
            first = next(i for i, (a, b) in enumerate(zip(theirs, episodes, strict=True)) if a != b)
            raise MetricsError(f"{Path(run_dir) / 'metrics.jsonl'}:{first + 1}: logged at episode {theirs[first]} but "
                               f"{Path(run_dirs[0]) / 'metrics.jsonl'} at {episodes[first]}; runs must share "
                               "logger.log_every_episodes")
    return runs


def summarize_runs(run_dirs: list[str | Path], last: int = 10) -> dict:
    """Final values per run (mean of the last `last` shared blocks) and their mean and 95% CI across runs."""
    if last < 1:
        raise MetricsError(f"--last {last}: must be >= 1")
    runs = load_runs(run_dirs)
    episodes, _ = stack(runs, "episodes")
    k = min(last, len(episodes))
    metrics = {}
    for key in FINAL_METRICS:
        finals = stack(runs, key)[1][:, -k:].mean(1)  # (runs,)
        mean, half = mean_t_halfwidth(finals)
        metrics[key] = {"mean": float(mean), "ci95": None if np.isnan(half) else [float(mean - half),
                                                                                   float(mean + half)],
                        "per_run": finals.tolist()}
    block = int(episodes[0])  # episodes per block: the first line is logged after one block
    return {"runs": [str(d) for d in run_dirs], "n": len(runs), "blocks": len(episodes), "last": k,
            "block_episodes": block, "episodes": [int(episodes[-k]) - block + 1, int(episodes[-1])],
            "metrics": metrics}


def markdown_table(summary: dict) -> str:
    n, k = summary["n"], summary["last"]
    first, final = summary["episodes"]
    spread = "mean and 95% CI (t-distribution, n-1 degrees of freedom)" if n > 1 else "no interval for n=1"
    lines = [f"Final values: mean of the last {k} blocks of {summary['block_episodes']} episodes (episodes "
             f"{first}–{final}, of the {summary['blocks']} blocks all runs have) per run; across n={n} "
             f"run{'s' if n > 1 else ''}: {spread}.",
             "", "| metric | mean | 95% CI | n | per run |", "|---|---|---|---|---|"]
    for key, m in summary["metrics"].items():
        ci = f"[{m['ci95'][0]:.4g}, {m['ci95'][1]:.4g}]" if m["ci95"] else "–"
        per_run = ", ".join(f"{v:.4g}" for v in m["per_run"])
        lines.append(f"| {key} | {m['mean']:.4g} | {ci} | {n} | {per_run} |")
    return "\n".join(lines) + "\n"


def aggregate_figure(run_dirs: list[str | Path], window: int = 10, title: str | None = None):
    """One panel per final metric: mean over runs per block with a 95% band, and its running mean over `window`
    blocks (the paper's Fig. 2 draws the reward so; the rates of 100-episode blocks are as noisy)."""
    from matplotlib.figure import Figure

    runs = load_runs(run_dirs)
    fig = Figure(figsize=(15, 7.5), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    for ax, key in zip(axes, FINAL_METRICS, strict=True):
        episodes, values = stack(runs, key)
        mean = draw_band(ax, episodes, values, LABELS[key], "tab:blue")
        ax.plot(episodes, running_mean(mean, window), color="tab:orange", lw=1.3,
                label=f"running mean ({window} blocks)")
        ax.set(xlabel="episode", title=LABELS[key])
        episode_ticks(ax)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    n = len(runs)
    fig.suptitle(title or f"{n} run{'s' if n > 1 else ''}" + (": mean and 95% CI across runs" if n > 1 else ""))
    return fig


def plot_aggregate(run_dirs: list[str | Path], out: str | Path, window: int = 10, title: str | None = None) -> Path:
    fig = aggregate_figure(run_dirs, window, title)
    with atomic_write(out) as fh:
        fig.savefig(fh, format="png", dpi=100)
    return Path(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m swarm_ppo.aggregate",
                                     description="Mean and 95% CI across runs of final metrics and curves.")
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--last", type=int, default=10, help="blocks averaged into a run's final value")
    parser.add_argument("--out-md", help="Markdown file for the table (it is printed either way)")
    parser.add_argument("--out-png", help="PNG file for the curves")
    parser.add_argument("--title")
    args = parser.parse_args(argv)
    for flag, path in (("--out-md", args.out_md), ("--out-png", args.out_png)):
        if path and Path(path).suffix.lower() != (".md" if flag == "--out-md" else ".png"):
            print(f"error: {flag} {path}: must end in {'.md' if flag == '--out-md' else '.png'}", file=sys.stderr)
            sys.exit(2)
    try:
        table = markdown_table(summarize_runs(args.run_dirs, args.last))
    except MetricsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(table, end="")
    try:
        if args.out_md:
            with atomic_write(args.out_md) as fh:
                fh.write(table.encode())
            print(f"wrote {args.out_md}")
        if args.out_png:
            print(f"wrote {plot_aggregate(args.run_dirs, args.out_png, title=args.title)}")
    except OSError as exc:  # an unwritable --out-md/--out-png: one line naming the file, not a traceback
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
