"""Tables of experiments/targets.md and its appendix experiments/targets/appendix.md, computed from the JSON files
under experiments/results/targets/ (nothing typed by hand): `python experiments/targets_report.py` prints them,
`--write` puts the headline table into targets.md and the full tables into targets/appendix.md, between their markers.

Per setting (target1, target1_block, target5, target5_block): each training seed's held-out result, sampled and
greedy, beside every baseline on the same maps, start sets and targets; steps against the oracle's minimum per map
(where both delivered); and the issue's targets, met or missed, by how much."""

from __future__ import annotations

import io
import statistics
import sys
from pathlib import Path

from nav_report import load, per_count, rate, replace_generated, seed_label, spread

RESULTS = Path(__file__).resolve().parent / "results" / "targets"
REPORT = Path(__file__).resolve().parent / "targets.md"
APPENDIX = Path(__file__).resolve().parent / "targets" / "appendix.md"
SETTINGS = ("target1", "target1_block", "target5", "target5_block")
# descend_*: descend under the decision-time rules the policies get (eval.shield, eval.avoid_revisits), so that a rule's
# gain is measured on the classical controller too
BASELINES = ("compaction", "collect_pairs", "static_shortest_path", "move_to_extremum", "descend", "descend_shield",
             "descend_norevisit", "descend_shield_norevisit", "random")
CLASSICAL = BASELINES[:-1]  # the planning baselines; random is the floor
# Levers: runs named SETTING_LEVER_seedN, shown beside the setting's own run of each seed (experiments/targets.md)
LEVERS = {"target1": {"120k": "120,000 episodes instead of 30,000",
                       "others": "env.ego_others=true: views show the other particles",
                       "120k_shield": "the 120k run (experiments/models/target1.pt) evaluated under eval.shield",
                       "120k_norevisit": "the 120k run evaluated under eval.avoid_revisits",
                       "120k_shield_norevisit": "the 120k run evaluated under eval.shield and eval.avoid_revisits",
                       "120k_rerun": "120k again, on this machine (AMD EPYC), 2026-12-20: the first runs' checkpoints "
                                     "were lost",
                       "120k_rerun_norevisit": "the 120k_rerun run evaluated under eval.avoid_revisits",
                       "120k_rerun_shield_norevisit": "the 120k_rerun run evaluated under eval.shield and "
                                                      "eval.avoid_revisits"},
          "target1_block": {"120k": "120,000 episodes instead of 30,000",
                            "120k_rerun": "120k again, on this machine (AMD EPYC), 2026-12-20: the first runs' "
                                          "checkpoints were lost",
                            "120k_rerun_norevisit": "the 120k_rerun run evaluated under eval.avoid_revisits"},
          "target5_block": {"dagger1": "no PPO: cloned from 2,000 episodes of the oracle's fewest-steps plans, then 1 "
                                       "DAgger round of 500",
                            "dagger1_norevisit": "the dagger1 clone evaluated under eval.avoid_revisits",
                            "dagger3": "no PPO: cloned as dagger1, then 3 DAgger rounds of 500 (2026-12-22, AVX2 "
                                       "EPYC)",
                            "dagger3_norevisit": "the dagger3 clone evaluated under eval.avoid_revisits",
                            "dagger1sets": "no PPO: cloned as dagger1, every label the set of all optimal first "
                                           "actions (imitate.labels=optimal_set)",
                            "dagger1sets_norevisit": "the dagger1sets clone evaluated under eval.avoid_revisits"},
          "target5": {"dagger1": "no PPO: cloned from 2,000 oracle episodes, then 1 DAgger round of 500",
                      "dagger1ft": "dagger1, then 30,000 PPO episodes from it, the critic warmed up for 10 "
                                   "iterations",
                      "compaction2": "no PPO: cloned from corner compaction's plans (imitate.expert=compaction, "
                                     "2,000 episodes), then 2 DAgger rounds of 500",
                      "dagger1_shield": "the dagger1 clone evaluated under eval.shield",
                      "dagger3s": "no PPO: cloned as dagger1, then 3 DAgger rounds of 500 whose rollouts run under "
                                  "the shield (imitate.shield)",
                      "dagger3": "no PPO: cloned as dagger1, then 3 DAgger rounds of 500 without the shield (the "
                                 "ablation of dagger3s' shielded rollouts)",
                      "dagger3_shield": "the dagger3 clone evaluated under eval.shield",
                      "dagger3s_shield": "the dagger3s clone evaluated under eval.shield",
                      "dagger3s_shield_norevisit": "the dagger3s clone evaluated under eval.shield and "
                                                   "eval.avoid_revisits",
                      "compaction2_shield": "the compaction2 clone evaluated under eval.shield",
                      "dagger3ssets": "no PPO: cloned as dagger3s, every label the set of all optimal first actions "
                                      "(imitate.labels=optimal_set; fewest collisions, then steps)",
                      "dagger3ssets_shield_norevisit": "the dagger3ssets clone evaluated under eval.shield and "
                                                       "eval.avoid_revisits"}}
# A lever measured on another lever's run is shown beside that run instead of the setting's own
LEVER_BASES = {"120k_shield": "120k", "120k_norevisit": "120k", "120k_shield_norevisit": "120k",
               "120k_rerun_norevisit": "120k_rerun", "120k_rerun_shield_norevisit": "120k_rerun",
               "dagger1_shield": "dagger1", "dagger1_norevisit": "dagger1", "dagger3s_shield": "dagger3s",
               "dagger3_shield": "dagger3", "dagger3_norevisit": "dagger3", "dagger1sets_norevisit": "dagger1sets",
               "dagger3s_shield_norevisit": "dagger3s", "dagger3ssets_shield_norevisit": "dagger3ssets",
               "compaction2_shield": "compaction2"}
# the columns `row` fills, after the first one (the controller or run), with the Markdown rule under them
COLUMNS = ("| all delivered [95% CI] | collision-free [95% CI] | collisions / episode | median steps (delivered) | "
           "steps / oracle's (per map, both delivered) |\n|---|---|---|---|---|---|")


def episodes(result: dict) -> dict:
    return next(iter(per_count(result).values()))["episodes"]


def steps_ratio(ep: dict, oracle: dict) -> float:
    """Mean over maps where both delivered of steps / the oracle's steps (maps in the same order)."""
    ratios = [s / o for s, o, r, ro in zip(ep["steps"], oracle["steps"], ep["reached_all"], oracle["reached_all"],
                                          strict=True) if r and ro and o > 0]
    return statistics.mean(ratios) if ratios else float("nan")


def median_steps(ep: dict) -> float:
    done = [s for s, r in zip(ep["steps"], ep["reached_all"], strict=True) if r]
    return statistics.median(done) if done else float("nan")


def row(label: str, result: dict, oracle: dict | None) -> str:
    r = next(iter(per_count(result).values()))
    ep = r["episodes"]
    ratio = steps_ratio(ep, episodes(oracle)) if oracle else float("nan")
    return (f"| {label} | {rate(r, 'reached_all_rate')} | {rate(r, 'collision_free_rate')} | "
            f"{r['summary']['collisions_per_episode']['mean']:.3f} | {median_steps(ep):.1f} | {ratio:.3f} |")


def setting_tables(setting: str, out) -> None:
    seeds = sorted((s for s in RESULTS.glob(f"{setting}_seed*") if (s / "eval_greedy.json").is_file()),
                   key=seed_label)
    oracle = load(RESULTS / "baselines" / f"{setting}_oracle.json")
    if not seeds and oracle is None:
        return
    print(f"\n#### {setting}\n", file=out)
    print(f"| controller {COLUMNS}", file=out)
    for seed in seeds:
        for mode in ("sampled", "greedy"):
            print(row(f"policy {seed_label(seed)}, {mode}", load(seed / f"eval_{mode}.json"), oracle), file=out)
    for name in (*BASELINES, "oracle"):
        base = load(RESULTS / "baselines" / f"{setting}_{name}.json")
        if base is not None:
            print(row(f"`{name}`", base, oracle), file=out)
    if seeds:
        print("\nAcross seeds, against the issue's targets:\n", file=out)
        target_summary(setting, seeds, oracle, out)


def target_summary(setting: str, seeds: list[Path], oracle: dict | None, out) -> None:
    """One row per action mode: the runs `seeds` (one per training seed) against the issue's targets."""
    print("| actions | all delivered (≥ 0.98) | steps / oracle's (≤ 1.2) | median steps, policy vs best classical "
          "baseline that delivers ≥ 0.98 | collision-free vs that best baseline |", file=out)
    print("|---|---|---|---|---|", file=out)
    classical = {n: load(RESULTS / "baselines" / f"{setting}_{n}.json") for n in CLASSICAL}
    # The best baseline is one that delivers (the bar, >= 0.98 of the maps): a controller that stalls is
    # collision-free for free (`descend` on target5: 0.975 collision-free, 0.215 delivered).
    classical = {n: b for n, b in classical.items()
                 if b is not None and next(iter(per_count(b).values()))["summary"]["reached_all_rate"]["mean"] >= 0.98}
    best_steps = min((median_steps(episodes(b)), n) for n, b in classical.items()) if classical else None
    best_free = max((next(iter(per_count(b).values()))["summary"]["collision_free_rate"]["mean"], n)
                    for n, b in classical.items()) if classical else None
    for mode in ("sampled", "greedy"):
        results = [load(s / f"eval_{mode}.json") for s in seeds]
        summaries = [next(iter(per_count(r).values()))["summary"] for r in results]
        ratios = [steps_ratio(episodes(r), episodes(oracle)) for r in results] if oracle else [float("nan")]
        medians = [median_steps(episodes(r)) for r in results]
        steps_vs = f"{spread(medians)} vs {best_steps[0]:.1f} (`{best_steps[1]}`)" if best_steps else "—"
        free_vs = (f"{spread([s['collision_free_rate']['mean'] for s in summaries])} vs {best_free[0]:.3f} "
                   f"(`{best_free[1]}`)") if best_free else "—"
        print(f"| {mode} | {spread([s['reached_all_rate']['mean'] for s in summaries])} | {spread(ratios)} | "
              f"{steps_vs} | {free_vs} |", file=out)


def lever_table(setting: str, out) -> None:
    """Each lever's runs (SETTING_LEVER_seedN) beside the setting's own runs with the same seeds."""
    levers = [(name, what, sorted((r for r in RESULTS.glob(f"{setting}_{name}_seed*")
                                   if (r / "eval_greedy.json").is_file()), key=seed_label))
              for name, what in LEVERS.get(setting, {}).items()]
    levers = [(n, w, runs) for n, w, runs in levers if runs]
    if not levers:
        return
    oracle = load(RESULTS / "baselines" / f"{setting}_oracle.json")
    print(f"\n#### levers, {setting}\n", file=out)
    print(f"| run {COLUMNS}", file=out)
    for name, what, runs in levers:
        for run in runs:
            under = LEVER_BASES.get(name)
            base = RESULTS / f"{setting}_{under + '_' if under else ''}{seed_label(run)}"
            for label, source in ((under or "as configured", base), (f"{name} ({what})", run)):
                if (source / "eval_greedy.json").is_file():
                    for mode in ("sampled", "greedy"):
                        print(row(f"{seed_label(run)}, {label}, {mode}", load(source / f"eval_{mode}.json"), oracle),
                              file=out)
    for name, _what, runs in levers:
        if len(runs) > 1:  # a lever with several seeds is a recipe of its own: measured against the targets too
            print(f"\nLever `{name}` across its seeds, against the issue's targets:\n", file=out)
            target_summary(setting, runs, oracle, out)


# The headline table of targets.md: per setting, the best recipe (a lever of LEVERS, every seed) and what it is
HEADLINE = {"target1": ("120k_rerun_shield_norevisit", "PPO, 120,000 episodes, `eval.shield` + `eval.avoid_revisits`"),
            "target1_block": ("120k_rerun_norevisit", "PPO, 120,000 episodes, `eval.avoid_revisits`"),
            "target5": ("dagger3ssets_shield_norevisit", "oracle clone, set labels, 3 shielded DAgger rounds, "
                                                          "`eval.shield` + `eval.avoid_revisits`"),
            "target5_block": ("dagger1sets_norevisit", "oracle clone, set labels, 1 DAgger round, "
                                                      "`eval.avoid_revisits`; seed 1 shipped")}


def headline_data() -> dict[str, dict]:
    """Per setting of HEADLINE: its runs, and per action mode the means over them (delivered, steps / oracle's,
    median steps, collision-free), with the best classical baselines that deliver >= 0.98 (`target_summary`'s)."""
    data = {}
    for setting, (lever, what) in HEADLINE.items():
        runs = sorted((r for r in RESULTS.glob(f"{setting}_{lever}_seed*") if (r / "eval_greedy.json").is_file()),
                      key=seed_label)
        oracle = episodes(load(RESULTS / "baselines" / f"{setting}_oracle.json"))
        classical = {n: load(RESULTS / "baselines" / f"{setting}_{n}.json") for n in CLASSICAL}
        classical = {n: b for n, b in classical.items() if b is not None and
                     next(iter(per_count(b).values()))["summary"]["reached_all_rate"]["mean"] >= 0.98}
        modes = {}
        for mode in ("sampled", "greedy"):
            results = [load(r / f"eval_{mode}.json") for r in runs]
            summaries = [next(iter(per_count(r).values()))["summary"] for r in results]
            modes[mode] = {"delivered": statistics.mean(s["reached_all_rate"]["mean"] for s in summaries),
                           "ratio": statistics.mean(steps_ratio(episodes(r), oracle) for r in results),
                           "median": statistics.mean(median_steps(episodes(r)) for r in results),
                           "free": statistics.mean(s["collision_free_rate"]["mean"] for s in summaries)}
        free = {n: next(iter(per_count(b).values()))["summary"]["collision_free_rate"]["mean"]
                for n, b in classical.items()}
        data[setting] = {"lever": lever, "what": what, "seeds": len(runs), "modes": modes,
                         "best_steps": min((median_steps(episodes(b)), n) for n, b in classical.items()),
                         "best_free": max((v, n) for n, v in free.items())}
    return data


def headline_table(out) -> None:
    """One row per setting: the best recipe's seeds (mean over seeds, sampled / greedy) against the issue's targets and
    the best classical baseline that delivers >= 0.98."""
    print("| setting | recipe (run) | all delivered, sampled / greedy (≥ 0.98) | steps / oracle's, sampled / greedy "
          "(≤ 1.2) | median steps, sampled / greedy, vs best classical baseline | collision-free, sampled / greedy, "
          "vs best baseline |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for setting, d in headline_data().items():
        cells = {key: " / ".join(f"{m[key]:{'.1f' if key == 'median' else '.3f'}}" for m in d["modes"].values())
                 for key in ("delivered", "ratio", "median", "free")}
        best_steps, best_free = d["best_steps"], d["best_free"]
        # in block mode a "collision" is a refused move, how the swarm gathers: no collision target there
        free = "—" if "block" in setting else f"{cells['free']} vs {best_free[0]:.3f} (`{best_free[1]}`)"
        print(f"| `{setting}` | {d['what']} (`{d['lever']}`, {d['seeds']} seeds) | {cells['delivered']} | "
              f"{cells['ratio']} | {cells['median']} vs {best_steps[0]:.1f} (`{best_steps[1]}`) | {free} |", file=out)


def headline() -> str:
    out = io.StringIO()
    headline_table(out)
    return out.getvalue()


def tables() -> str:
    out = io.StringIO()
    for setting in SETTINGS:
        setting_tables(setting, out)
        lever_table(setting, out)
    return out.getvalue()


def main() -> None:
    if "--write" not in sys.argv:
        print(headline())
        print(tables())
        return
    APPENDIX.write_text(replace_generated(APPENDIX.read_text(), "tables", tables(), APPENDIX))
    REPORT.write_text(replace_generated(REPORT.read_text(), "headline", headline(), REPORT))


if __name__ == "__main__":
    main()
