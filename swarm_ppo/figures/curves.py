"""Training curves per 100 episodes, as in the paper's Figures 2-4 and 7-10.

`python -m swarm_ppo.curves RUN_DIR [RUN_DIR ...] --out curves.png` reads each run's `metrics.jsonl`
and draws: mean episode reward with its running mean (Fig. 2), episodes in which all particles
reached the target against the number of collisions (Figs. 3, 7, 9, 10), and the loss
L^{CLIP+VF+S} (Figs. 4, 8). Several runs (seeds) of one experiment are drawn as mean and min-max band.

`--compare LABEL=RUN_DIR[,RUN_DIR ...]` (repeatable) overlays other configurations instead, one colour each:
reached-all, collision-free, episode length and loss per block, each group's mean over its runs and min-max band
(the positional runs are the first group, named by `--label`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from swarm_ppo.core.stats import mean_t_halfwidth

BAND_SPREADS = ("ci95", "range")


def read_metrics(run_dir: str | Path) -> list[dict]:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (is {run_dir} a training run directory?)")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}:{number}: not a JSON line ({exc.msg})") from None
    return rows


def stack(runs: list[list[dict]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Episodes (L,) and values (runs, L) over the blocks all runs have."""
    length = min(len(r) for r in runs)
    episodes = np.array([row["episodes"] for row in runs[0][:length]])
    values = np.array([[row.get(key, np.nan) for row in r[:length]] for r in runs], dtype=float)
    return episodes, values


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean over the last `window` entries (fewer at the start)."""
    cumsum = np.cumsum(np.insert(x, 0, 0.0))
    end = np.arange(1, len(x) + 1)
    start = np.maximum(0, end - window)
    return (cumsum[end] - cumsum[start]) / (end - start)


def draw_band(ax, episodes: np.ndarray, values: np.ndarray, label: str, color: str,
              spread: str = "ci95") -> np.ndarray:
    """The mean over runs (rows of `values`) as a line and, for several runs, a band around it; returns the mean.

    spread="ci95" (`swarm_ppo.aggregate`): the mean's 95% t-interval, with each run drawn thinly under a
    thicker mean. spread="range" (`plot_runs`): the runs' minimum to maximum."""
    if spread not in BAND_SPREADS:
        raise ValueError(f"spread={spread!r} is not allowed; choose one of {', '.join(BAND_SPREADS)}")
    n = len(values)
    if spread == "range":
        mean = values.mean(0)
        ax.plot(episodes, mean, color=color, label=label, lw=1)
        if n > 1:
            ax.fill_between(episodes, values.min(0), values.max(0), color=color, alpha=0.2)
        return mean
    from matplotlib.collections import PolyCollection  # matplotlib is loaded only to draw

    mean, half = mean_t_halfwidth(values)
    ax.plot(episodes, mean, color=color, lw=1.3, label=label + (f" (mean of {n} runs, 95% CI)" if n > 1 else ""))
    if n > 1:
        ax.plot(episodes, values.T, color=color, lw=0.5, alpha=0.4)
        # Few seeds give wide intervals (t_{0.975,1} = 12.7): the axes fit the runs, the band may run off.
        outline = np.concatenate([np.column_stack([episodes, mean - half]),
                                  np.column_stack([episodes, mean + half])[::-1]])
        ax.add_collection(PolyCollection([outline], facecolors=color, alpha=0.2, linewidths=0), autolim=False)
    return mean


def plot_runs(run_dirs: list[str | Path], out: str | Path, title: str | None = None, window: int = 10) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [read_metrics(d) for d in run_dirs]
    empty = [str(d) for d, r in zip(run_dirs, runs, strict=True) if not r]
    if empty:
        raise ValueError(f"no metrics yet in {', '.join(empty)}")
    n = runs[0][0]["episodes"]  # episodes per block
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))

    def band(ax, key, label, color, scale=1.0):
        episodes, values = stack(runs, key)
        return episodes, draw_band(ax, episodes, values * scale, label, color, spread="range")

    episodes, reward = band(axes[0], "reward_mean", f"mean reward per {n} episodes", "tab:blue")
    axes[0].plot(episodes, running_mean(reward, window), color="tab:orange", label=f"running mean ({window} blocks)")
    axes[0].set(xlabel="episode", ylabel="episode reward", title="Reward (paper Fig. 2)")
    band(axes[1], "reached_all_rate", f"all particles reached t (per {n})", "tab:green", scale=n)
    band(axes[1], "collisions", f"collisions (per {n})", "tab:red")
    band(axes[1], "collision_free_rate", f"collision-free episodes (per {n})", "tab:purple", scale=n)
    axes[1].set(xlabel="episode", ylabel=f"count per {n} episodes", title="Reached vs collisions (Figs. 3, 7, 9, 10)")
    band(axes[2], "loss_total", "L^{CLIP+VF+S}", "tab:gray")
    axes[2].set(xlabel="episode", ylabel="loss", title="Loss (Figs. 4, 8)")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        episode_ticks(ax)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def episode_ticks(ax) -> None:
    """Episode counts as 40k, 1.5M on the x axis: six-digit tick labels of a 160,000-episode run run into each
    other at this figure width."""
    from matplotlib.ticker import FuncFormatter

    def short(value, _):
        for scale, suffix in ((1e6, "M"), (1e3, "k")):
            if abs(value) >= scale:
                return f"{value / scale:g}{suffix}"
        return f"{value:g}"

    ax.xaxis.set_major_formatter(FuncFormatter(short))


COMPARED = (("reached_all_rate", "reached-all rate"), ("collision_free_rate", "collision-free rate"),
            ("episode_length", "episode length (steps)"), ("loss_total", "loss L^{CLIP+VF+S}"))


def comparison_figure(groups: dict[str, list[str | Path]], title: str | None = None, smooth: int = 1):
    """One panel per metric of COMPARED, one colour per group (label -> its runs), each run first averaged over
    its last `smooth` blocks (per-block rates of 100 episodes scatter by ~0.05); returns the figure."""
    import matplotlib
    from matplotlib.figure import Figure  # no pyplot: a notebook keeps its backend

    metrics = {label: [read_metrics(d) for d in dirs] for label, dirs in groups.items()}
    empty = [str(d) for label, dirs in groups.items() for d, r in zip(dirs, metrics[label], strict=True) if not r]
    if empty:
        raise ValueError(f"no metrics yet in {', '.join(empty)}")
    fig = Figure(figsize=(5 * len(COMPARED), 4), layout="constrained")
    axes = fig.subplots(1, len(COMPARED))
    colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, name) in zip(axes, COMPARED, strict=True):
        for color, (label, runs) in zip(itertools.cycle(colors), metrics.items()):
            episodes, values = stack(runs, key)
            values = np.array([running_mean(run, smooth) for run in values])
            draw_band(ax, episodes, values, f"{label} ({len(runs)} run{'s' * (len(runs) > 1)})", color,
                      spread="range")
        ax.set(xlabel="episode", title=name)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        episode_ticks(ax)
    smoothing = f"running mean over {smooth} blocks" if smooth > 1 else None
    fig.suptitle("; ".join(part for part in (title, smoothing) if part))
    return fig


def plot_comparison(groups: dict[str, list[str | Path]], out: str | Path, title: str | None = None,
                    smooth: int = 1) -> Path:
    fig = comparison_figure(groups, title, smooth)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def parse_group(text: str) -> tuple[str, list[str]]:
    label, sep, dirs = text.partition("=")
    if not sep or not label or "" in dirs.split(","):
        raise argparse.ArgumentTypeError(f"--compare {text}: expected LABEL=RUN_DIR[,RUN_DIR ...]")
    return label, dirs.split(",")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m swarm_ppo.curves", description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+")
    parser.add_argument("--out", required=True, help="PNG file to write")
    parser.add_argument("--title")
    parser.add_argument("--compare", type=parse_group, action="append", default=[], metavar="LABEL=RUN_DIR[,...]",
                        help="another configuration's runs, overlaid (repeatable)")
    parser.add_argument("--label", help="with --compare: the positional runs' label (default: the first's name)")
    parser.add_argument("--smooth", type=int, default=1, help="with --compare: running mean over this many blocks")
    args = parser.parse_args(argv)
    if args.smooth < 1:
        parser.error(f"--smooth {args.smooth}: must be >= 1")
    if not args.compare and (args.label or args.smooth != 1):
        parser.error("--label and --smooth apply to --compare only")
    try:
        if args.compare:
            groups = {args.label or Path(args.run_dirs[0]).name: args.run_dirs, **dict(args.compare)}
            if len(groups) < len(args.compare) + 1:
                raise ValueError("--compare: each group needs its own label")
            print(plot_comparison(groups, args.out, args.title, args.smooth))
        else:
            print(plot_runs(args.run_dirs, args.out, args.title))
    except (OSError, ValueError) as exc:  # a missing run, an unwritable --out: one line naming the file
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
