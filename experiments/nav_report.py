"""Tables of experiments/nav.md and its appendix experiments/nav/appendix.md, computed from the JSON files under
experiments/results/nav/ (nothing typed by hand): `python experiments/nav_report.py` prints them, `--write` puts the
headline table into nav.md and the full tables into nav/appendix.md, each between its markers.

Per setting: each training seed's held-out result (sampled and greedy), the mean over seeds with its spread
(min-max and sample standard deviation), the baselines on the same maps, the per-map gap to the oracle, and
the ablation table with each run's last-1,000-episode training diagnostics."""

from __future__ import annotations

import io
import json
import math
import re
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "nav"
REPORT = HERE / "nav.md"
APPENDIX = HERE / "nav" / "appendix.md"


def load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def rate(row: dict, key: str) -> str:
    s = row["summary"][key]
    return f"{s['mean']:.3f} [{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]"


def per_count(result: dict) -> dict[int, dict]:
    return {row["num_particles"]: row for row in result["rows"]}


def spread(values: list[float]) -> str:
    if len(values) < 2:
        return f"{values[0]:.3f} (1 seed)"
    return (f"{statistics.mean(values):.3f} (min {min(values):.3f}, max {max(values):.3f}, "
            f"sd {statistics.stdev(values):.3f}, {len(values)} seeds)")


def training_tail(run: Path) -> dict:
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    tail = lines[-10:]
    return {k: statistics.mean(r[k] for r in tail) for k in
            ("reached_all_rate", "collision_free_rate", "episode_length", "loss_entropy", "explained_variance")}


def seed_label(run: Path) -> str:
    """`seedN` from the run's own config.yaml (ablation runs are not named by seed)."""
    return "seed" + re.search(r"^seed: (\d+)$", (run / "config.yaml").read_text(), re.M).group(1)


def setting_table(prefix: str, baseline_tag: str, out, extra: tuple[str, ...] = ()) -> None:
    """`extra`: run directories that belong to the setting under another name (an ablation's seed 0)."""
    seeds = [*RESULTS.glob(f"{prefix}_seed*"), *(RESULTS / name for name in extra)]
    seeds = sorted((s for s in seeds if (s / "eval_greedy.json").is_file()), key=seed_label)
    if not seeds:
        return
    counts = list(per_count(load(seeds[0] / "eval_sampled.json")))
    print(f"\n#### {prefix}\n", file=out)
    print("| controller | P | reached-all [95% CI] | collision-free [95% CI] | collisions / episode | steps |",
          file=out)
    print("|---|---|---|---|---|---|", file=out)
    for seed in seeds:
        for mode in ("sampled", "greedy"):
            for p, row in per_count(load(seed / f"eval_{mode}.json")).items():
                steps = row["summary"]["steps_to_deliver"]["mean"]
                print(f"| policy {seed_label(seed)}, {mode} | {p} | {rate(row, 'reached_all_rate')} | "
                      f"{rate(row, 'collision_free_rate')} | {row['summary']['collisions_per_episode']['mean']:.3f} | "
                      f"{steps:.2f} |", file=out)
    for name in ("corner", "follow_path", "static_shortest_path", "move_to_extremum", "random", "oracle"):
        base = load(RESULTS / "baselines" / f"{baseline_tag}_{name}.json")
        if base is None:
            continue
        for p, row in per_count(base).items():
            steps = row["summary"]["steps_to_deliver"]["mean"]
            print(f"| `{name}` | {p} | {rate(row, 'reached_all_rate')} | {rate(row, 'collision_free_rate')} | "
                  f"{row['summary']['collisions_per_episode']['mean']:.3f} | {steps:.2f} |", file=out)
    print("\nAcross seeds (mean of the per-seed held-out rates):\n", file=out)
    print("| P | actions | reached-all | collision-free |", file=out)
    print("|---|---|---|---|", file=out)
    for p in counts:
        for mode in ("sampled", "greedy"):
            rows = [per_count(load(s / f"eval_{mode}.json"))[p]["summary"] for s in seeds]
            print(f"| {p} | {mode} | {spread([r['reached_all_rate']['mean'] for r in rows])} | "
                  f"{spread([r['collision_free_rate']['mean'] for r in rows])} |", file=out)
    oracle = load(RESULTS / "baselines" / f"{baseline_tag}_oracle.json")
    if oracle is not None:
        print("\nGap to the oracle per map (same maps and start sets; greedy policy of each seed):\n", file=out)
        print("| P | seed | maps where the policy collides more | extra collisions / map | extra steps / map "
              "(both delivered) |", file=out)
        print("|---|---|---|---|---|", file=out)
        for p, orow in per_count(oracle).items():
            for s in seeds:
                prow = per_count(load(s / "eval_greedy.json"))[p]["episodes"]
                o = orow["episodes"]
                extra = [a - b for a, b in zip(prow["collisions"], o["collisions"], strict=True)]
                both = [a - b for a, b, ra, rb in zip(prow["steps"], o["steps"], prow["reached_all"],
                                                       o["reached_all"], strict=True) if ra and rb]
                worse = sum(e > 0 for e in extra)
                print(f"| {p} | {seed_label(s)} | {worse} / {len(extra)} | {statistics.mean(extra):.3f} | "
                      f"{statistics.mean(both) if both else float('nan'):.3f} |", file=out)


def ablation_table(setting: str, full: str, out) -> None:
    runs = [RESULTS / full] + sorted(RESULTS.glob(f"abl_{setting}_*"))
    runs = [r for r in runs if (r / "eval_greedy.json").is_file()]
    if len(runs) < 2:
        return
    print(f"\n#### ablation, {setting} (seed 0)\n", file=out)
    print("| run | held-out reached-all (sampled / greedy) | held-out collision-free (sampled / greedy) | "
          "train: collision-free | entropy | explained var. |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for run in runs:
        s = next(iter(per_count(load(run / "eval_sampled.json")).values()))["summary"]
        g = next(iter(per_count(load(run / "eval_greedy.json")).values()))["summary"]
        t = training_tail(run)
        name = "full recipe" if run.name == full else run.name.removeprefix(f"abl_{setting}_")
        print(f"| {name} | {s['reached_all_rate']['mean']:.3f} / {g['reached_all_rate']['mean']:.3f} | "
              f"{s['collision_free_rate']['mean']:.3f} / {g['collision_free_rate']['mean']:.3f} | "
              f"{t['collision_free_rate']:.3f} | {t['loss_entropy']:.3f} | {t['explained_variance']:.3f} |", file=out)


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided sign test of `wins` against `losses` discordant pairs (ties dropped)."""
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2**n
    return min(1.0, 2 * tail)


def block_table(maps: int, out, folder: str | None = None) -> None:
    """Block mode on `maps` held-out maps (the policies in results/nav/`folder`, default block`maps`), and a
    paired per-map comparison with move_to_extremum."""
    folder = RESULTS / (folder or f"block{maps}")
    runs = sorted(folder.glob("seed*_*.json"))
    rival = load(RESULTS / "baselines" / f"nav1_block{maps}_move_to_extremum.json")
    if not runs or rival is None:
        return
    print("| controller | reached-all [95% CI] | collision-free [95% CI] | collisions / episode |", file=out)
    print("|---|---|---|---|", file=out)
    rows = [(f"policy {path.stem.replace('_', ', ')}", load(path)) for path in runs]
    rows += [(f"`{name}`", load(RESULTS / "baselines" / f"nav1_block{maps}_{name}.json"))
             for name in ("corner", "static_shortest_path", "move_to_extremum", "oracle")]
    for label, result in rows:
        if result is None:
            continue
        row = result["rows"][0]
        print(f"| {label} | {rate(row, 'reached_all_rate')} | {rate(row, 'collision_free_rate')} | "
              f"{row['summary']['collisions_per_episode']['mean']:.3f} |", file=out)
    print("\nPaired with `move_to_extremum` on the same maps and start sets (exact two-sided sign test over the "
          "maps where exactly one of the two is collision-free; likewise for reaching t):\n", file=out)
    paired_table([(path.stem.replace("_", ", "), load(path)) for path in runs], rival, out)


def paired_table(policies: list[tuple[str, dict]], rival: dict, out) -> None:
    """Per particle count, maps where only the policy or only `move_to_extremum` succeeds, with the sign test."""
    print("| policy | P | collision-free only the policy / only `move_to_extremum` | p | reached-all only the policy / "
          "only `move_to_extremum` | p |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for label, result in policies:
        for p, row in per_count(result).items():
            ours, theirs = row["episodes"], per_count(rival)[p]["episodes"]
            free = [(a == 0, b == 0) for a, b in zip(ours["collisions"], theirs["collisions"], strict=True)]
            reach = list(zip(ours["reached_all"], theirs["reached_all"], strict=True))
            cells = []
            for pairs in (free, reach):
                wins = sum(bool(a) and not b for a, b in pairs)
                losses = sum(bool(b) and not a for a, b in pairs)
                cells += [f"{wins} / {losses}", f"{sign_test(wins, losses):.3g}"]
            print(f"| {label} | {p} | " + " | ".join(cells) + " |", file=out)


def replay_table(out) -> None:
    files = sorted((RESULTS / "replay").glob("*.json"))
    if not files:
        return
    print("\n| model | actions | collision-free, closed loop | collision-free, its sequences replayed blind on the "
          "next map | reached-all, closed / blind | action TV under other obstacles |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for path in files:
        result = load(path)
        for mode in ("greedy", "sampled"):
            r = result[mode]
            closed, blind = r["closed_loop"], r["open_loop_replay"]
            print(f"| {path.stem} | {mode} | {closed['collision_free_rate']['mean']:.3f} "
                  f"[{closed['collision_free_rate']['ci95'][0]:.3f}, {closed['collision_free_rate']['ci95'][1]:.3f}] | "
                  f"{blind['collision_free_rate']['mean']:.3f} "
                  f"[{blind['collision_free_rate']['ci95'][0]:.3f}, {blind['collision_free_rate']['ci95'][1]:.3f}] | "
                  f"{closed['reached_all_rate']['mean']:.3f} / {blind['reached_all_rate']['mean']:.3f} | "
                  f"{r['action_tv_other_obstacles']:.3f} |", file=out)


def replace_generated(text: str, name: str, block: str, source: Path) -> str:
    """`text` with the block between `<!-- NAME:start -->` and `<!-- NAME:end -->` replaced by `block`; the report
    scripts write their tables there. A report without the markers is refused."""
    begin, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    pattern = f"{re.escape(begin)}.*?{re.escape(end)}"
    if not re.search(pattern, text, re.S):
        raise SystemExit(f"error: {source} lacks the markers {begin} ... {end}")
    return re.sub(pattern, lambda _: f"{begin}\n{block.strip()}\n{end}", text, flags=re.S)


def write_blocks(path: Path, blocks: dict[str, str]) -> None:
    """Replace each generated block NAME of the report `path` by `blocks[NAME]` (`replace_generated`)."""
    text = path.read_text()
    for name, block in blocks.items():
        text = replace_generated(text, name, block, path)
    path.write_text(text)


def write_report(path: Path = APPENDIX) -> None:
    """Replace the generated blocks of nav/appendix.md (between `<!-- NAME:start -->` and `<!-- NAME:end -->`)."""
    sections = {"replay": io.StringIO(), "tables": io.StringIO(), "ablation": io.StringIO(),
                "block1000": io.StringIO(), "block10000": io.StringIO(), "block10000_60k": io.StringIO()}
    replay_table(sections["replay"])
    block_table(1000, sections["block1000"])
    block_table(10000, sections["block10000"])
    block_table(10000, sections["block10000_60k"], "block10000_60k")
    settings(sections["tables"])
    ablation_table("nav1", "nav1_seed0", sections["ablation"])
    ablation_table("nav5", "nav5_30k_seed0", sections["ablation"])
    write_blocks(path, {name: block.getvalue() for name, block in sections.items()})


# The headline table of nav.md: per setting, its run prefix, the baselines' file tag, the issue's target, and where
# the held-out files are (None: the setting's seed directories, eval_{sampled,greedy}.json; else a folder of
# seedN_{sampled,greedy}.json files evaluated on the baselines of `tag`)
HEADLINE = (("nav1: exp1's maps", "nav1", "nav1", "≥ 0.97", None),
            ("nav3: exp1's maps", "nav3", "nav3", "≥ 0.85", None),
            ("nav2: 20³", "nav2", "nav2", "≥ 0.95, above `follow_path`", None),
            ("nav5: crowded 10³", "nav5", "nav5", "≥ 0.80 at 10 particles", None),
            ("nav5, `block` mode, 30,000 episodes", "nav5_block", "nav5_block", "above the best baseline", None),
            ("nav1, `block` mode, 60,000 episodes", "nav1_block60k", "nav1_block", "above the best baseline", None),
            ("the same, on 10,000 maps", "block10000_60k", "nav1_block10000", "above the best baseline",
             "block10000_60k"))
HEADLINE_BASELINES = ("corner", "follow_path", "static_shortest_path", "move_to_extremum")


def seed_results(prefix: str, folder: str | None) -> dict[str, list[dict]]:
    """Per action mode, each seed's held-out result."""
    if folder is not None:
        return {mode: [load(p) for p in sorted((RESULTS / folder).glob(f"seed*_{mode}.json"))]
                for mode in ("sampled", "greedy")}
    seeds = sorted((s for s in RESULTS.glob(f"{prefix}_seed*") if (s / "eval_greedy.json").is_file()), key=seed_label)
    return {mode: [load(s / f"eval_{mode}.json") for s in seeds] for mode in ("sampled", "greedy")}


def headline_table(out) -> None:
    """One row per setting and particle count: the seeds' held-out collision-free rate (mean, min-max) sampled and
    greedy, the lowest reached-all of any seed, the best baseline on the same maps and the oracle."""
    print("| setting | P | target (issue 15), collision-free | policy, sampled: mean over seeds (min–max) | "
          "policy, greedy | reached-all, lowest seed: sampled / greedy | best baseline | oracle |", file=out)
    print("|---|---|---|---|---|---|---|---|", file=out)
    for label, prefix, tag, target, folder in HEADLINE:
        results = seed_results(prefix, folder)
        label = f"{label} ({len(results['sampled'])} seeds)"
        bases = {name: load(RESULTS / "baselines" / f"{tag}_{name}.json") for name in HEADLINE_BASELINES}
        bases = {name: per_count(b) for name, b in bases.items() if b is not None}
        oracle = per_count(load(RESULTS / "baselines" / f"{tag}_oracle.json"))
        for p in per_count(results["sampled"][0]):
            rows = {mode: [per_count(r)[p]["summary"] for r in rs] for mode, rs in results.items()}
            free = {mode: [s["collision_free_rate"]["mean"] for s in summaries] for mode, summaries in rows.items()}
            cells = [f"{statistics.mean(v):.3f} ({min(v):.3f}–{max(v):.3f})" for v in free.values()]
            reached = " / ".join(f"{min(s['reached_all_rate']['mean'] for s in summaries):.3f}"
                                 for summaries in rows.values())
            best = max((b[p]["summary"]["collision_free_rate"]["mean"], name) for name, b in bases.items() if p in b)
            print(f"| {label} | {p} | {target} | {cells[0]} | {cells[1]} | {reached} | {best[0]:.3f} (`{best[1]}`) | "
                  f"{oracle[p]['summary']['collision_free_rate']['mean']:.3f} |", file=out)


def settings(out) -> None:
    for prefix, tag in (("nav1", "nav1"), ("nav1_block", "nav1_block"), ("nav1_block60k", "nav1_block"),
                        ("nav3", "nav3"), ("nav5", "nav5"),
                        ("nav5_30k", "nav5"), ("nav5_block", "nav5_block"), ("nav2", "nav2")):
        setting_table(prefix, tag, out)
    setting_table("nav5_nofield", "nav5", out, extra=("abl_nav5_no_field",))
    rival = load(RESULTS / "baselines" / "nav5_block_move_to_extremum.json")
    seeds = sorted(RESULTS.glob("nav5_block_seed*"))
    if rival is not None and seeds:
        print("\n#### nav5_block, paired with `move_to_extremum`\n", file=out)
        paired_table([(f"{seed_label(s)}, {mode}", load(s / f"eval_{mode}.json")) for s in seeds
                      for mode in ("sampled", "greedy")], rival, out)


def headline() -> str:
    out = io.StringIO()
    headline_table(out)
    return out.getvalue()


def main() -> None:
    if sys.argv[1:] == ["--write"]:
        write_report()
        write_blocks(REPORT, {"headline": headline()})
        return
    out = sys.stdout
    print(headline(), file=out)
    replay_table(out)
    settings(out)
    ablation_table("nav1", "nav1_seed0", out)
    ablation_table("nav5", "nav5_30k_seed0", out)
    block_table(1000, out)
    block_table(10000, out)
    block_table(10000, out, "block10000_60k")


if __name__ == "__main__":
    main()
