"""The tables of the paper experiments' reports (exp1.md ... exp5.md), from committed JSON (nothing typed by hand).

    python experiments/paper_eval_table.py experiments/results/exp3_p10_20_160k_eval   # one folder's table
    python experiments/paper_eval_table.py --write    # every headline table of exp1.md ... exp5.md and the
                                                      # generated evaluation tables of exp3/appendix.md

A folder's table (the JSON files that experiments/paper_eval.sh writes): one row per controller and particle count,
reached-all and collision-free with their 95% intervals, collisions per episode and the mean steps of delivered
episodes. Policy files first (policy_*.json, in name order), then the baselines. The headline tables read the same
files, the training logs (metrics.jsonl, through curve_stats.py), results/exp4/ and results/exp5/."""

import itertools
import json
import statistics
import sys
from pathlib import Path

from curve_stats import stats
from nav_report import replace_generated

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
BASELINES = ("corner", "follow_path", "oracle", "random")


def rate(summary: dict, key: str) -> str:
    lo, hi = summary[key]["ci95"]
    return f"{summary[key]['mean']:.3f} [{lo:.3f}, {hi:.3f}]"


def rows(folder: Path, digits: int = 2) -> list[str]:
    """`digits`: the places of collisions per episode and steps (2 and 1, or 3 and 2 with digits=3)."""
    out = ["| controller | P | reached-all [95% CI] | collision-free [95% CI] | collisions / episode | steps |",
           "|---|---|---|---|---|---|"]
    files = sorted(folder.glob("policy_*.json")) + [folder / f"{b}.json" for b in BASELINES]
    for file in files:
        if not file.is_file():
            continue
        result = json.loads(file.read_text())
        label = file.stem if file.stem.startswith("policy") else f"`{file.stem}`"
        for row in result["rows"]:
            s = row["summary"]
            steps = s["steps_to_deliver"]["mean"]
            out.append(f"| {label} | {row['num_particles']} | {rate(s, 'reached_all_rate')} | "
                       f"{rate(s, 'collision_free_rate')} | {s['collisions_per_episode']['mean']:.{digits}f} | "
                       f"{'—' if steps is None else f'{steps:.{digits - 1}f}'} |")
    return out


def load(path: Path) -> dict:
    return json.loads(path.read_text())


def summary(path: Path, particles: int) -> dict:
    """The summary of `path`'s row with `particles` particles."""
    return next(r["summary"] for r in load(path)["rows"] if r["num_particles"] == particles)


def training(run: str, spans: tuple[int, ...] = (0, 2000)) -> dict:
    return stats(RESULTS / run, list(spans))


# ---------------------------------------------------------------------------------------------------- exp1
def exp1() -> str:
    """Training, paper beside ours: the last 1,000 logged episodes of each run (its metrics.jsonl)."""
    runs = {"ours, seed 0 (Tanh critic, as the paper)": training("exp1_seed0"),
            "ours, `model.value_head=linear` (stopped early)": training("exp1_linear_seed0")}
    paper = {"episodes logged": "30,000", "first block of 100 with reached-all ≥ 0.95": "—",
             "reached-all": "\"converges to 100%\"", "collision-free": "\"approximately 70%\"",
             "collisions / episode": "—", "episode length (steps)": "—", "policy entropy": "—",
             "critic's explained variance": "—"}

    def cells(s: dict) -> list[str]:
        last = s["last_1000"]
        first = s["first_block_reached_95"]
        return [f"{s['episodes']:,}", "never" if first is None else f"episode {first:,}",
                f"{last['reached_all_rate']:.3f}", f"{last['collision_free_rate']:.3f}",
                f"{last['collisions_per_episode']:.3f}", f"{last['episode_length']:.1f}", f"{last['loss_entropy']:.3f}",
                f"{last['explained_variance']:.3f}"]
    columns = [cells(s) for s in runs.values()]
    out = ["| last 1,000 training episodes | paper §4.1 | " + " | ".join(runs) + " |",
           "|---|---|" + "---|" * len(runs)]
    for i, (measure, quote) in enumerate(paper.items()):
        out.append(f"| {measure} | {quote} | " + " | ".join(c[i] for c in columns) + " |")
    base = {name: summary(RESULTS / "nav" / "baselines" / f"nav1_{name}.json", 2)["collision_free_rate"]["mean"]
            for name in ("corner", "follow_path", "oracle")}
    out += ["", "Collision-free on exp1's 200 held-out maps (`results/nav/baselines/nav1_*.json`, the maps and start "
            f"sets of the held-out evaluation): `corner` {base['corner']:.3f}, `follow_path` "
            f"{base['follow_path']:.3f}, the oracle {base['oracle']:.3f}."]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------- exp2
def exp2() -> str:
    t = training("exp2_160k_seed0")
    last = t["last_1000"]
    return "\n".join(rows(RESULTS / "exp2_eval", digits=3) + [
        "", f"Training (`results/exp2_160k_seed0/metrics.jsonl`, {t['episodes']:,} episodes): reached-all "
        f"{last['reached_all_rate']:.3f} and collision-free {last['collision_free_rate']:.3f} over the last 1,000 "
        f"episodes; the first block of 100 with reached-all ≥ 0.95 ends at episode {t['first_block_reached_95']:,}."])


EXP2_SPANS = (0, 2000, 20000, 80000, 160000)


def exp2_eval_folder(seed: int) -> Path:
    """The held-out evaluation of exp2's seed `seed` (paper_eval.sh's folder: exp2_eval for seed 0)."""
    return RESULTS / ("exp2_eval" if seed == 0 else f"exp2_seed{seed}_eval")


def paired_gap(policy: Path, baseline: Path) -> tuple[float, float]:
    """The mean over maps of (policy collision-free) - (baseline collision-free) on the same maps and start sets
    (3 particles), and the half-width of its 95% normal interval over the maps' paired differences."""
    def free(path: Path) -> list[float]:
        episodes = next(r for r in load(path)["rows"] if r["num_particles"] == 3)["episodes"]
        order = sorted(range(len(episodes["map_index"])), key=lambda i: episodes["map_index"][i])
        return [float(episodes["collisions"][i] == 0) for i in order]
    a, b = free(policy), free(baseline)
    if len(a) != len(b):
        raise SystemExit(f"error: {policy} and {baseline} hold different maps")
    diff = [x - y for x, y in zip(a, b, strict=True)]
    return statistics.fmean(diff), 1.96 * statistics.stdev(diff) / len(diff) ** 0.5


def _spans(spans: list[dict | None], key: str, scale: float = 1.0, digits: int = 3) -> str:
    return " / ".join("—" if s is None else f"{scale * s[key]:.{digits}f}" for s in spans)


def exp2_seeds() -> str:
    """Every exp2 seed's training log (results/exp2_160k_seedN): the spans' means and, where its run reached the
    160,000 episodes and was evaluated, its held-out rates and `replay`, with the spread over those seeds."""
    runs = sorted((int(p.name.rsplit("seed", 1)[1]), p) for p in RESULTS.glob("exp2_160k_seed*"))
    out = ["| seed | episodes | reached-all per span | collision-free per span | collisions / 100 episodes per span |",
           "|---|---|---|---|---|"]
    for seed, run in runs:
        t = stats(run, list(EXP2_SPANS))
        whole = [t["spans"].get(f"{a}-{b}") if t["episodes"] >= b else None  # a span the run has not finished: —
                 for a, b in itertools.pairwise(EXP2_SPANS)]
        out.append(f"| {seed} | {t['episodes']:,} | {_spans(whole, 'reached_all_rate')} | "
                   f"{_spans(whole, 'collision_free_rate')} | {_spans(whole, 'collisions_per_episode', 100, 1)} |")
    names = " / ".join(f"{a:,}–{b:,}" for a, b in itertools.pairwise(EXP2_SPANS))
    out += ["", f"Spans (episodes): {names}; — where the run has not finished the span.", "",
            "| seed | held-out reached-all, sampled / greedy | collision-free, sampled / greedy | collision-free minus "
            "`follow_path`'s on the same maps, sampled [95% CI] | `replay`: collision-free closed loop / replayed "
            "blind (sampled) | action TV under other obstacles |",
            "|---|---|---|---|---|---|"]
    done = []
    for seed, _ in runs:
        folder = exp2_eval_folder(seed)
        if not (folder / "policy_sampled.json").is_file():
            continue
        sampled, greedy = (summary(folder / f"policy_{m}.json", 3) for m in ("sampled", "greedy"))
        replay = load(folder / "replay.json")["sampled"]
        gap, half = paired_gap(folder / "policy_sampled.json", exp2_eval_folder(0) / "follow_path.json")
        row = [sampled["reached_all_rate"]["mean"], greedy["reached_all_rate"]["mean"],
               sampled["collision_free_rate"]["mean"], greedy["collision_free_rate"]["mean"],
               replay["closed_loop"]["collision_free_rate"]["mean"],
               replay["open_loop_replay"]["collision_free_rate"]["mean"], replay["action_tv_other_obstacles"], gap]
        done.append(row)
        out.append(f"| {seed} | {row[0]:.3f} / {row[1]:.3f} | {row[2]:.3f} / {row[3]:.3f} | {gap:+.3f} "
                   f"[{gap - half:+.3f}, {gap + half:+.3f}] | {row[4]:.3f} / {row[5]:.3f} | {row[6]:.2f} |")
    if len(done) > 1:
        columns = list(zip(*done, strict=True))
        mean, low, high = [statistics.fmean(c) for c in columns], [min(c) for c in columns], [max(c) for c in columns]
        cell = [f"{m:.3f} ({lo:.3f}–{hi:.3f})" for m, lo, hi in zip(mean, low, high, strict=True)]
        out.append(f"| mean (range), {len(done)} seeds | {cell[0]} / {cell[1]} | {cell[2]} / {cell[3]} | "
                   f"{mean[7]:+.3f} ({low[7]:+.3f} to {high[7]:+.3f}) | {cell[4]} / {cell[5]} | "
                   f"{mean[6]:.2f} ({low[6]:.2f}–{high[6]:.2f}) |")
    base = {b: summary(exp2_eval_folder(0) / f"{b}.json", 3)["collision_free_rate"]["mean"]
            for b in ("corner", "follow_path", "oracle")}
    out += ["", "The same 200 held-out maps and start sets for every seed; collision-free there: `corner` "
            f"{base['corner']:.3f}, `follow_path` {base['follow_path']:.3f}, the oracle {base['oracle']:.3f}."]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------- exp3
# (label, training run, held-out folder or None, the particle count it trained with)
EXP3_RUNS = (("exp1, for scale", "exp1_seed0", None, 2),
             ("`exp3_p5_10`", "exp3_p5_10_seed0", None, 5),
             ("`exp3_p10_10`", "exp3_p10_10_seed0", None, 10),
             ("`exp3_p10_10`, `once`", "exp3_p10_10_once_seed0", None, 10),
             ("`exp3_p5_20`, first run (stopped)", "exp3_p5_20_160k_seed0", None, 5),
             ("`exp3_p5_20`, rerun", "exp3_p5_20_rerun_160k_seed0", "exp3_p5_20_rerun_160k_eval", 5),
             ("`exp3_p5_20`, `once`", "exp3_p5_20_once_160k_seed0", "exp3_p5_20_once_160k_eval", 5),
             ("`exp3_p10_20`", "exp3_p10_20_160k_seed0", "exp3_p10_20_160k_eval", 10),
             ("`exp3_p10_20`, `once`", "exp3_p10_20_once_160k_seed0", "exp3_p10_20_once_160k_eval", 10))
# the generated tables of exp3/appendix.md: marker name -> results folder
EXP3_EVAL_TABLES = {"eval_p5_20_rerun": "exp3_p5_20_rerun_160k_eval", "eval_p10_20": "exp3_p10_20_160k_eval",
                    "eval_p10_20_once": "exp3_p10_20_once_160k_eval", "eval_p5_20_once": "exp3_p5_20_once_160k_eval"}


def exp3() -> str:
    out = ["| run (reward: the paper's `every_step` unless `once`) | maps, P | episodes | training collisions / "
           "episode, episodes 2,000–12,000 | training reached-all, last 1,000 | held-out reached-all / collision-free "
           "(sampled) | `follow_path` collision-free (same maps) |", "|---|---|---|---|---|---|---|"]
    for label, run, folder, p in EXP3_RUNS:
        t = stats(RESULTS / run, [0, 2000, 12000])
        size = _size(run)
        held, base = "—", "—"
        if folder is not None:
            s = summary(RESULTS / folder / "policy_sampled.json", p)
            held = f"{s['reached_all_rate']['mean']:.3f} / {s['collision_free_rate']['mean']:.3f}"
            base = f"{summary(RESULTS / folder / 'follow_path.json', p)['collision_free_rate']['mean']:.3f}"
        out.append(f"| {label} | {size[0]}³, {p} | {t['episodes']:,} | "
                   f"{t['spans']['2000-12000']['collisions_per_episode']:.2f} | "
                   f"{t['last_1000']['reached_all_rate']:.3f} | {held} | {base} |")
    return "\n".join(out)


def _size(run: str) -> list[int]:
    """The map size of a training run, from its resolved config.yaml (data.size)."""
    lines = (RESULTS / run / "config.yaml").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("data:"))
    at = next(i for i in range(start + 1, len(lines)) if lines[i].strip().startswith("size:"))
    return [int(line.strip().lstrip("- ")) for line in lines[at + 1: at + 4]]


# ---------------------------------------------------------------------------------------------------- exp4
def exp4() -> str:
    from swarm_ppo.evaluation.evaluate import PAPER_TABLE1  # the paper's Table 1, as the evaluation's report has it

    results = {size: load(RESULTS / "exp4" / f"exp4_{size}_eval.json") for size in (10, 20)}
    out = ["| method | P | 10³: paper (s) | 10³: ours, one map at a time | 10³: ours, batched | 20³: paper (s) | "
           "20³: ours, one map at a time | 20³: ours, batched |", "|---|---|---|---|---|---|---|---|"]
    counts = [row["num_particles"] for row in results[10]["rows"]]
    for p in counts:
        cells = []
        for size, result in results.items():
            row = next(r for r in result["rows"] if r["num_particles"] == p)
            cells += [f"{PAPER_TABLE1[size]['agent'][p]:.4f}", f"{row['seconds_per_map_one_at_a_time']:.5f}",
                      f"{row['seconds_per_map_batched']:.6f}"]
        out.append(f"| agent | {p} | " + " | ".join(cells) + " |")
    for name, key in (("Dijkstra (ours, 1 particle)", "dijkstra"), ("A* (ours, 1 particle)", "astar")):
        cells = []
        for size, result in results.items():
            cells += [f"{PAPER_TABLE1[size][key]:.4f}", f"{result['pathfinding'][key + '_ms_per_map'] / 1e3:.6f}", "—"]
        out.append(f"| {name} | 1 | " + " | ".join(cells) + " |")
    cells = []
    for result in results.values():
        pf = result["pathfinding"]
        cells += ["—", f"{pf['scipy_dijkstra_ms_per_map'] / 1e3:.6f} (+ {pf['scipy_graph_build_ms_per_map'] / 1e3:.4f} "
                  "graph build)", "—"]
    out.append("| scipy csgraph Dijkstra (1 particle) | 1 | " + " | ".join(cells) + " |")
    ratio = {size: [r["seconds_per_map_one_at_a_time"] / (result["pathfinding"]["astar_ms_per_map"] / 1e3)
                    for r in result["rows"]] for size, result in results.items()}
    paper = {size: PAPER_TABLE1[size]["astar"] / (result["pathfinding"]["astar_ms_per_map"] / 1e3)
             for size, result in results.items()}
    m = results[10]["machine"]
    out += ["", "One agent episode, one map at a time, takes " + " and ".join(
        f"{min(v):,.0f}–{max(v):,.0f}× our A* search on {size}³" for size, v in ratio.items()) +
        "; the paper's A* took " + " and ".join(f"{v:,.0f}× ours on {size}³" for size, v in paper.items()) +
        f" ({m['processor']}, {m['cpus']} cores, torch {m['torch']}, {m['torch_threads']} threads, {m['date']})."]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------- exp5
def exp5() -> str:
    out = ["| maps | P | policy: reached-all | policy: collision-free [95% CI] | `corner` | `follow_path` | oracle |",
           "|---|---|---|---|---|---|---|"]
    for size in (10, 20):
        files = {name: load(RESULTS / "exp5" / f"exp5_{size}_{name}.json")
                 for name in ("policy", "corner", "follow_path", "oracle")}
        for row in files["policy"]["rows"]:
            p, s = row["num_particles"], row["summary"]
            lo, hi = s["collision_free_rate"]["ci95"]
            others = [next(r for r in files[name]["rows"] if r["num_particles"] == p)["summary"]
                      ["collision_free_rate"]["mean"] for name in ("corner", "follow_path", "oracle")]
            crowd = row["setting"].split(" ", 1)[1].replace("<=", "≤").replace("obst.", "obstacles")
            out.append(f"| {size}³, {crowd} voxels | {p} | {s['reached_all_rate']['mean']:.2f} | "
                       f"{s['collision_free_rate']['mean']:.2f} [{lo:.2f}, {hi:.2f}] | " +
                       " | ".join(f"{v:.2f}" for v in others) + " |")
    maps = statistics.mean(r["summary"]["episodes"] for r in files["policy"]["rows"])
    out += ["", f"Collision-free rates on {maps:.0f} held-out maps per size (`results/exp5/`); every controller "
            "delivers every swarm."
            if all(r["summary"]["reached_all_rate"]["mean"] == 1.0 for size in (10, 20) for name in
                   ("policy", "corner", "follow_path", "oracle")
                   for r in load(RESULTS / "exp5" / f"exp5_{size}_{name}.json")["rows"])
            else f"Collision-free rates on {maps:.0f} held-out maps per size (`results/exp5/`)."]
    return "\n".join(out)


REPORTS = {"exp1": exp1, "exp2": exp2, "exp3": exp3, "exp4": exp4, "exp5": exp5}


def write() -> None:
    for name, headline in REPORTS.items():
        path = HERE / f"{name}.md"
        path.write_text(replace_generated(path.read_text(), "headline", headline(), path))
    path = HERE / "exp2" / "appendix.md"
    path.write_text(replace_generated(path.read_text(), "seeds", exp2_seeds(), path))
    path = HERE / "exp3" / "appendix.md"
    text = path.read_text()
    for marker, folder in EXP3_EVAL_TABLES.items():
        text = replace_generated(text, marker, "\n".join(rows(RESULTS / folder)), path)
    path.write_text(text)


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        write()
    elif len(sys.argv) == 2 and Path(sys.argv[1]).is_dir():
        print("\n".join(rows(Path(sys.argv[1]))))
    else:
        raise SystemExit("usage: python experiments/paper_eval_table.py RESULTS_DIR (a folder of paper_eval.sh JSON)\n"
                         "       python experiments/paper_eval_table.py --write")
