"""Tables of experiments/nav_scale.md (issue 21) and its appendix experiments/nav_scale/tables.md, computed from the
JSON files that experiments/nav_scale_eval.sh writes under experiments/results/nav_scale/SETTING/ (nothing typed by
hand):
    python experiments/nav_scale_report.py            # print
    python experiments/nav_scale_report.py --write    # the headline table into nav_scale.md, the rest into tables.md

Per setting and particle count: each policy's held-out rates (sampled and greedy), the baselines and the oracle on
the same maps and start sets, the share of maps where the oracle's search finished within its budget, and each
controller's gap to the oracle on the maps where that search found a plan: per map, delivered with no collision
(1 or 0) minus the oracle's, averaged, with a normal 95% interval of the paired differences. Collision-free alone
would reward a policy that stalls; delivery alone ignores what the oracle optimises."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
from nav_report import load, rate, replace_generated

from swarm_ppo.core.stats import mean_normal_ci

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "nav_scale"
REPORT = HERE / "nav_scale.md"
TABLES = HERE / "nav_scale" / "tables.md"
SETTINGS = ("crowded10", "blobs20", "rooms20", "tunnels20", "blobs40", "rooms40", "tunnels40", "rooms40long")
BASELINES = ("follow_path", "corner", "descend", "descend_shield", "compaction", "oracle")
# The summary table's policies: one trained recipe each, its seeds' file stems in every setting folder
FAMILIES = {
    "nav5 (crowded 10³ only)": ("nav5", "nav5_amd_seed1", "nav5_amd_seed2"),
    "nav5, `eval.shield`": ("nav5_shield", "nav5_amd_seed1_shield", "nav5_amd_seed2_shield"),
    # at 40^3 seed 0 is its rerun on the AVX2 EPYC (the first run's checkpoint was lost; float rounding differs from
    # the first step on, so it is another sample of seed 0, evaluated only where the first run was not)
    "nav_mixed + `ppo.shield`, `eval.shield`": ("nav_mixed_shield_seed0_shield", "nav_mixed_shield_seed1_shield",
                                                "nav_mixed_shield_seed2_shield", "nav_mixed_shield_rerun_seed0_shield"),
    "compaction's clone (nav_mixed maps)": ("nav_mixed_compaction2",),
    "compaction's clone, `eval.shield`": ("nav_mixed_compaction2_shield",),
    "compaction's clone with `env.ego_position`, `eval.shield`": ("nav_mixed_compaction2pos_shield",),
    "nav_mixed + `ppo.shield` + `env.ego_swarm`, `eval.shield`": ("nav_mixed_shield_swarm_seed0_shield",),
    "compaction's clone with `env.ego_position` + `env.ego_swarm`, `eval.shield`": (
        "nav_mixed_compaction2possw_shield",),
    "nav_mixed + `ppo.shield` + `env.ego_swarm` + `env.potential=compaction`, `eval.shield`": (
        "nav_mixed_shield_cpot_seed0_shield",),
    "nav_mixed + `ppo.shield` trained on the free-path field (`env.potential_collision_cost=100`), `eval.shield`": (
        "nav_mixed_shield_free_seed0_shield", "nav_mixed_shield_free_seed1_shield",
        "nav_mixed_shield_free_seed2_shield"),
    "nav_mixed + `ppo.shield` on the free-path field + `env.ego_swarm`, `eval.shield`": (
        "nav_mixed_shield_free_swarm_seed0_shield",),
    "nav_mixed + `ppo.shield` on the free-path field + `env.potential=compaction`, `eval.shield`": (
        "nav_mixed_shield_free_cpot_seed0_shield",),
    # the free-path seeds under the decision-time rules (docs/baselines.md): a stack descends the field, no revisits
    "free-path field, `eval.shield` + `eval.stack_descend`": tuple(
        f"nav_mixed_shield_free_seed{s}_shield_sd" for s in range(3)),
    "free-path field, `eval.shield` + `eval.avoid_revisits`": tuple(
        f"nav_mixed_shield_free_seed{s}_shield_ar" for s in range(3)),
    "free-path field, `eval.shield` + `eval.stack_descend` + `eval.avoid_revisits`": tuple(
        f"nav_mixed_shield_free_seed{s}_shield_sdar" for s in range(3)),
    # trained with the hand-off (ppo.stack_descend), evaluated under all three rules
    "`experiment=nav_scale`: free-path field trained with `ppo.stack_descend`, `eval.shield` + `eval.stack_descend` "
    "+ `eval.avoid_revisits` (seed 1 = nav_scale.pt)":
        tuple(f"nav_mixed_shield_free_sdtrain_seed{s}_shield_sdar" for s in range(3)),
    # the same networks on a field priced at 1,000 per collision at evaluation: above every detour of the 40^3
    # buildings (at 20^3 the same D on every free voxel, the same episodes)
    "`experiment=nav_scale`, evaluated with `env.potential_collision_cost=1000`": tuple(
        f"nav_mixed_shield_free_sdtrain_seed{s}_shield_sdar_c1000" for s in range(3)),
    "free-path field trained with `ppo.stack_descend`, `eval.shield` + `eval.stack_descend`": (
        "nav_mixed_shield_free_sdtrain_seed1_shield_sd",),
    # seed 2 and the seed-0 rerun as trained, their ego views computed at evaluation from D with
    # env.potential_collision_cost=100 (the free-path distance on these maps) instead of the 10 they were trained with
    "nav_mixed + `ppo.shield`, `eval.shield`, views of the free-path field": (
        "nav_mixed_shield_seed2_free_shield", "nav_mixed_shield_rerun_seed0_free_shield"),
}

# The free-path recipe (nav_mixed + ppo.shield on the free-path field, 3 seeds) under each set of decision-time rules,
# and trained with the hand-off (experiment=nav_scale, the shipped nav_scale.pt's recipe) (short column label: family)
RULES = {
    "`eval.shield`": "nav_mixed + `ppo.shield` trained on the free-path field (`env.potential_collision_cost=100`), "
                     "`eval.shield`",
    "+ `stack_descend`": "free-path field, `eval.shield` + `eval.stack_descend`",
    "+ `avoid_revisits`": "free-path field, `eval.shield` + `eval.avoid_revisits`",
    "+ both": "free-path field, `eval.shield` + `eval.stack_descend` + `eval.avoid_revisits`",
    "`experiment=nav_scale` (trained with `ppo.stack_descend`), + both": next(
        family for family in FAMILIES if family.startswith("`experiment=nav_scale`:")),
    "nav_scale, priced at 1,000": "`experiment=nav_scale`, evaluated with `env.potential_collision_cost=1000`",
}

# The appendix's summary tables, one per group of families (at most six, so that no table is wider than 10 columns)
FAMILY_GROUPS = {
    "nav5, and nav_mixed + `ppo.shield` on the usual field": (
        "nav5 (crowded 10³ only)", "nav5, `eval.shield`", "nav_mixed + `ppo.shield`, `eval.shield`",
        "nav_mixed + `ppo.shield`, `eval.shield`, views of the free-path field"),
    "compaction's clones": (
        "compaction's clone (nav_mixed maps)", "compaction's clone, `eval.shield`",
        "compaction's clone with `env.ego_position`, `eval.shield`",
        "compaction's clone with `env.ego_position` + `env.ego_swarm`, `eval.shield`"),
    "levers on nav_mixed + `ppo.shield`: views, potential, the free-path field": (
        "nav_mixed + `ppo.shield` + `env.ego_swarm`, `eval.shield`",
        "nav_mixed + `ppo.shield` + `env.ego_swarm` + `env.potential=compaction`, `eval.shield`",
        "nav_mixed + `ppo.shield` trained on the free-path field (`env.potential_collision_cost=100`), `eval.shield`",
        "nav_mixed + `ppo.shield` on the free-path field + `env.ego_swarm`, `eval.shield`",
        "nav_mixed + `ppo.shield` on the free-path field + `env.potential=compaction`, `eval.shield`"),
    "the free-path field under the decision-time rules, and trained with the hand-off (`experiment=nav_scale`)": (
        "free-path field, `eval.shield` + `eval.stack_descend`",
        "free-path field, `eval.shield` + `eval.avoid_revisits`",
        "free-path field, `eval.shield` + `eval.stack_descend` + `eval.avoid_revisits`",
        next(family for family in FAMILIES if family.startswith("`experiment=nav_scale`:")),
        "`experiment=nav_scale`, evaluated with `env.potential_collision_cost=1000`",
        "free-path field trained with `ppo.stack_descend`, `eval.shield` + `eval.stack_descend`"),
}
assert sorted(f for group in FAMILY_GROUPS.values() for f in group) == sorted(FAMILIES), "every family in one group"
assert all(len(group) <= 6 for group in FAMILY_GROUPS.values())

# The headline table of nav_scale.md: the recipe that answers the issue, and the free-path seeds it started from
HEADLINE = {
    "free-path seeds, `eval.shield` + `eval.stack_descend` + `eval.avoid_revisits`":
        "free-path field, `eval.shield` + `eval.stack_descend` + `eval.avoid_revisits`",
    "`experiment=nav_scale` (seed 1 = `models/nav_scale.pt`)":
        next(family for family in FAMILIES if family.startswith("`experiment=nav_scale`:")),
    "`experiment=nav_scale`, D priced at 1,000 per collision":
        "`experiment=nav_scale`, evaluated with `env.potential_collision_cost=1000`",
}


def clean_delivery(row: dict) -> np.ndarray:
    """Per map: 1 where every particle was delivered with no collision, else 0."""
    episodes = row["episodes"]
    return (np.array(episodes["reached_all"]) > 0) & (np.array(episodes["collisions"]) == 0)


def oracle_gap(row: dict, oracle: dict) -> dict | None:
    """`mean_normal_ci` of clean delivery minus the oracle's, per map, over the maps where the oracle's search
    finished and found a plan (its optimum); None where the oracle's file predates those records."""
    if "oracle_planned" not in oracle["episodes"]:
        return None
    solved = (np.array(oracle["episodes"]["oracle_optimal"]) > 0) & (np.array(oracle["episodes"]["oracle_planned"]) > 0)
    return mean_normal_ci((clean_delivery(row).astype(float) - clean_delivery(oracle))[solved])


# env keys of what an ego network sees (checkpoint.POLICY_KEYS)
OBSERVATION_KEYS = ("ego_others", "ego_position", "ego_swarm")


def check_same_maps(setting: str, results: dict[str, dict]) -> None:
    """Every file of a setting must come from the same maps, start seed, env and data settings: a file kept from an
    earlier version of nav_scale_eval.sh would otherwise be paired with the others."""
    def key(result):
        # num_particles: evaluate sets it per row; the observation keys change what a policy reads, not the task, and
        # so do the shaping's keys: its potential (files before it existed lack it) and the collision cost of the
        # field D that the ego views show
        env = {k: v for k, v in result["env"].items()
               if k not in ("num_particles", "potential", "potential_collision_cost") and k not in OBSERVATION_KEYS}
        return json.dumps([result["maps"], env, result["data"]], sort_keys=True)
    reference_name, reference = next(iter(results.items()))
    for name, result in results.items():
        if key(result) != key(reference):
            raise SystemExit(f"{RESULTS / setting}: {name} and {reference_name} were evaluated on different maps or "
                             "settings; rerun the stale one (delete its file)")


def setting_table(setting: str, out) -> None:
    folder = RESULTS / setting
    policies = sorted(p.name[: -len("_sampled.json")] for p in folder.glob("*_sampled.json"))
    results = {f"`{name}`": load(folder / f"{name}.json") for name in BASELINES}
    for policy in policies:
        for mode in ("sampled", "greedy"):
            results[f"{policy}, {mode}"] = load(folder / f"{policy}_{mode}.json")
    results = {k: v for k, v in results.items() if v is not None}
    if not results:
        return
    check_same_maps(setting, results)
    first = next(iter(results.values()))
    print(f"\n#### {setting}: {first['rows'][0]['setting']}, {first['rows'][0]['summary']['episodes']} maps, "
          f"{first['env']['max_steps'] or 'n + m + l + 20'} steps\n", file=out)
    print("| controller | P | reached-all [95% CI] | collision-free [95% CI] | collisions / episode | "
          "oracle: search finished / others: clean delivery minus the oracle's where it found its optimum |",
          file=out)
    print("|---|---|---|---|---|---|", file=out)
    oracle = results.get("`oracle`")
    oracle_rows = {row["num_particles"]: row for row in oracle["rows"]} if oracle else {}
    for label, result in results.items():
        for row in result["rows"]:
            p = row["num_particles"]
            extra = ""
            if result is oracle and "oracle_optimal_rate" in row["summary"]:
                extra = f"{rate(row, 'oracle_optimal_rate')} of maps (budget {result_budget(result)})"
            elif result is not oracle and p in oracle_rows:
                gap = oracle_gap(row, oracle_rows[p])
                extra = "" if gap is None else \
                    f"{gap['mean']:+.3f} [{gap['ci95'][0]:+.3f}, {gap['ci95'][1]:+.3f}] on {gap['n']} maps"
            print(f"| {label} | {p} | {rate(row, 'reached_all_rate')} | {rate(row, 'collision_free_rate')} | "
                  f"{row['summary']['collisions_per_episode']['mean']:.3f} | {extra} |", file=out)


def seed_range(values: list[float], sign: str = "+") -> str:
    """The value of every seed that ran, as `min … max (n seeds)`; sign "+" writes gaps with their sign."""
    if not values:
        return "—"
    low, high = min(values), max(values)
    seeds = f" ({len(values)} seed{'s' if len(values) > 1 else ''})"
    return f"{low:{sign}.3f}{seeds}" if low == high else f"{low:{sign}.3f} … {high:{sign}.3f}{seeds}"


def measured(folder: Path, stem: str, oracle_row: dict, measure) -> list[float]:
    """`measure(row, oracle_row)` of file `stem`'s row at the oracle row's particle count ([] where that file or
    count is missing)."""
    result = load(folder / f"{stem}.json")
    rows = [] if result is None else [r for r in result["rows"] if r["num_particles"] == oracle_row["num_particles"]]
    return [measure(r, oracle_row) for r in rows]


def gap_to_oracle(row: dict, oracle_row: dict) -> float:
    return oracle_gap(row, oracle_row)["mean"]


def clean_rate(row: dict, oracle_row: dict) -> float:
    return float(clean_delivery(row).mean())


def family_table(out, oracle_column: str, oracle_cell, measure, sign: str, needs_records: bool,
                 families: dict[str, tuple[str, ...]] = FAMILIES) -> None:
    """One row per setting and particle count: `oracle_cell(oracle, oracle_row)`, then the best baseline's
    `measure` and each family's over its seeds (sampled / greedy). `needs_records`: skip settings whose oracle file
    predates the per-map search records."""
    print(f"| setting | P | {oracle_column} | best baseline | " +
          " | ".join(f"{family}: sampled / greedy" for family in families) + " |", file=out)
    print("|---|---|---|---|" + "---|" * len(families), file=out)
    for setting in SETTINGS:
        folder = RESULTS / setting
        oracle = load(folder / "oracle.json")
        if oracle is None or (needs_records and "oracle_planned" not in oracle["rows"][0]["episodes"]):
            continue
        for orow in oracle["rows"]:
            best = max(((v, name) for name in BASELINES[:-1] for v in measured(folder, name, orow, measure)),
                       default=None)
            best_cell = "—" if best is None else f"{best[0]:{sign}.3f} (`{best[1]}`)"
            cells = [" / ".join(seed_range([v for s in stems for v in measured(folder, f"{s}_{mode}", orow, measure)],
                                           sign) for mode in ("sampled", "greedy")) for stems in families.values()]
            print(f"| {setting} | {orow['num_particles']} | {oracle_cell(oracle, orow)} | {best_cell} | " +
                  " | ".join(cells) + " |", file=out)


def solved_share(oracle: dict, orow: dict) -> str:
    ep = orow["episodes"]
    return f"{np.mean((np.array(ep['oracle_optimal']) > 0) & (np.array(ep['oracle_planned']) > 0)):.2f} of maps"


def summary_table(out, families: dict[str, tuple[str, ...]] = FAMILIES) -> None:
    """On the maps where the oracle found its optimum: clean delivery minus the oracle's, the numbers the issue's
    targets judge."""
    family_table(out, "oracle's optimum on", solved_share, gap_to_oracle, "+", needs_records=True, families=families)


def clean_table(out, families: dict[str, tuple[str, ...]] = FAMILIES) -> None:
    """Clean delivery on every map, for the settings where the oracle's search often does not finish: there the
    issue asks for the policy beside the best baseline, with the oracle's budget stated."""
    def oracle_clean(oracle, orow):
        return f"{float(clean_delivery(orow).mean()):.3f} ({result_budget(oracle)})"
    family_table(out, "oracle (budget)", oracle_clean, clean_rate, "", needs_records=False, families=families)


def result_budget(result: dict) -> str:
    budget = result.get("eval", {}).get("oracle_budget")
    return "not recorded" if budget is None else f"{budget:,} states"


def report() -> str:
    out = io.StringIO()
    print("\n#### The free-path recipe under each decision-time rule, and nav_scale: clean delivery minus the "
          "oracle's, per map, where it found its optimum\n", file=out)
    summary_table(out, {label: FAMILIES[family] for label, family in RULES.items()})
    for title, group in FAMILY_GROUPS.items():
        print(f"\n#### Against the targets, {title}: clean delivery minus the oracle's, per map, where it found its "
              "optimum\n", file=out)
        summary_table(out, {family: FAMILIES[family] for family in group})
    for title, group in FAMILY_GROUPS.items():
        print(f"\n#### Clean delivery on every map (every particle delivered, no collision), {title}\n", file=out)
        clean_table(out, {family: FAMILIES[family] for family in group})
    for setting in SETTINGS:
        setting_table(setting, out)
    return out.getvalue()


def headline() -> str:
    out = io.StringIO()
    summary_table(out, {label: FAMILIES[family] for label, family in HEADLINE.items()})
    return out.getvalue()


def main() -> None:
    if "--write" not in sys.argv:
        print(headline())
        print(report())
        return
    TABLES.write_text(replace_generated(TABLES.read_text(), "tables", report(), TABLES))
    REPORT.write_text(replace_generated(REPORT.read_text(), "headline", headline(), REPORT))


if __name__ == "__main__":
    main()
