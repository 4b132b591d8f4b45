"""The index of experiments/README.md: one row per claim, its status, its headline numbers (computed here from the
committed JSON, through the report scripts' own functions; nothing typed by hand) and the report that holds it.

    python experiments/index_report.py            # print
    python experiments/index_report.py --write    # replace the index in README.md"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import nav_report
import nav_scale_report
import paper_eval_table as paper
import targets_report
from nav_report import per_count, replace_generated

HERE = Path(__file__).resolve().parent
README = HERE / "README.md"


def free(path: Path, particles: int) -> float:
    return paper.summary(path, particles)["collision_free_rate"]["mean"]


def span(values: list[float], digits: int = 3) -> str:
    low, high = min(values), max(values)
    return f"{low:.{digits}f}" if f"{low:.{digits}f}" == f"{high:.{digits}f}" else f"{low:.{digits}f}–{high:.{digits}f}"


def exp1() -> str:
    last = paper.training("exp1_seed0")["last_1000"]
    base = paper.RESULTS / "nav" / "baselines"
    return (f"training: reached-all {last['reached_all_rate']:.3f}, collision-free {last['collision_free_rate']:.3f} "
            f"(paper ~0.70); the policy is a state-independent push; held out `corner` "
            f"{free(base / 'nav1_corner.json', 2):.3f}, oracle {free(base / 'nav1_oracle.json', 2):.3f}")


def exp2() -> str:
    last = paper.training("exp2_160k_seed0")["last_1000"]
    ev = paper.RESULTS / "exp2_eval"
    return (f"160,000 episodes: training reached-all {last['reached_all_rate']:.3f}; held out collision-free "
            f"{free(ev / 'policy_sampled.json', 3):.3f} against `follow_path` {free(ev / 'follow_path.json', 3):.3f} "
            f"and `corner` {free(ev / 'corner.json', 3):.3f} (intervals overlap), oracle "
            f"{free(ev / 'oracle.json', 3):.3f}")


def exp3_10() -> str:
    t = {run: paper.stats(paper.RESULTS / run, [0, 2000, 12000])
         for run in ("exp1_seed0", "exp3_p5_10_seed0", "exp3_p10_10_seed0", "exp3_p10_10_once_seed0")}
    collisions = " → ".join(f"{s['spans']['2000-12000']['collisions_per_episode']:.2f}" for s in list(t.values())[:3])
    return (f"collisions / episode double ({collisions} with 2, 5, 10 particles); the 10-particle run's reached-all "
            f"falls to {t['exp3_p10_10_seed0']['last_1000']['reached_all_rate']:.3f}: the reward pays delivered "
            f"particles every step; with `env.delivered_reward=once` "
            f"{t['exp3_p10_10_once_seed0']['last_1000']['reached_all_rate']:.3f}")


def exp3_20(p: int, every_step: str, once: str, every_eval: str, once_eval: str) -> str:
    reach = {name: paper.training(run)["last_1000"]["reached_all_rate"] for name, run in
             (("every", every_step), ("once", once))}
    ev = {name: free(paper.RESULTS / folder / "policy_sampled.json", p) for name, folder in
          (("every", every_eval), ("once", once_eval))}
    base = free(paper.RESULTS / once_eval / "follow_path.json", p)
    return (f"training reached-all over the last 1,000 episodes: {reach['every']:.3f} with the paper's reward "
            f"(it collapses), {reach['once']:.3f} with `once`; held out collision-free {ev['every']:.3f} / "
            f"{ev['once']:.3f} against `follow_path` {base:.3f}")


def exp4() -> str:
    results = {size: paper.load(paper.RESULTS / "exp4" / f"exp4_{size}_eval.json") for size in (10, 20)}
    cells = []
    for size, result in results.items():
        astar = result["pathfinding"]["astar_ms_per_map"] / 1e3
        one = [r["seconds_per_map_one_at_a_time"] for r in result["rows"]]
        cells.append(f"{size}³: our A* {astar * 1e6:.1f} µs per map, the agent {min(one) * 1e3:.0f}–"
                     f"{max(one) * 1e3:.0f} ms one map at a time")
    return "; ".join(cells)


def exp5() -> str:
    rows = {name: [r["summary"] for size in (10, 20)
                   for r in paper.load(paper.RESULTS / "exp5" / f"exp5_{size}_{name}.json")["rows"]]
            for name in ("policy", "corner", "oracle")}
    value = {name: [s["collision_free_rate"]["mean"] for s in summaries] for name, summaries in rows.items()}
    delivered = span([s["reached_all_rate"]["mean"] for s in rows["policy"]], 2)
    return (f"delivered {delivered}, but collision-free {span(value['policy'], 2)}, `corner` "
            f"{span(value['corner'], 2)}, oracle {span(value['oracle'], 2)}")


def nav(prefix: str, tag: str, folder: str | None = None) -> str:
    """Collision-free over the seeds (mean), sampled / greedy, per particle count, against the best baseline."""
    results = nav_report.seed_results(prefix, folder)
    bases = {name: nav_report.load(nav_report.RESULTS / "baselines" / f"{tag}_{name}.json")
             for name in nav_report.HEADLINE_BASELINES}
    bases = {name: per_count(b) for name, b in bases.items() if b is not None}
    counts = list(per_count(results["sampled"][0]))
    cells = []
    for p in counts:
        means = [statistics.mean(per_count(r)[p]["summary"]["collision_free_rate"]["mean"] for r in rs)
                 for rs in results.values()]
        best = max((b[p]["summary"]["collision_free_rate"]["mean"], name) for name, b in bases.items() if p in b)
        cells.append(("" if len(counts) == 1 else f"{p} particles: ") +
                     f"{means[0]:.3f} / {means[1]:.3f} against `{best[1]}` {best[0]:.3f}")
    return f"collision-free, sampled / greedy, {len(results['sampled'])} seeds: " + "; ".join(cells)


def nav_scale() -> str:
    family = nav_scale_report.HEADLINE["`experiment=nav_scale` (seed 1 = `models/nav_scale.pt`)"]
    priced = nav_scale_report.HEADLINE["`experiment=nav_scale`, D priced at 1,000 per collision"]

    def gaps(stems: tuple[str, ...], settings: tuple[str, ...]) -> list[float]:
        values = []
        for setting in settings:
            folder = nav_scale_report.RESULTS / setting
            oracle = nav_report.load(folder / "oracle.json")
            for orow in oracle["rows"]:
                values += [v for stem in stems for mode in ("sampled", "greedy")
                           for v in nav_scale_report.measured(folder, f"{stem}_{mode}", orow,
                                                               nav_scale_report.gap_to_oracle)]
        return values
    near = gaps(nav_scale_report.FAMILIES[family], ("crowded10", "blobs20", "rooms20", "tunnels20", "blobs40",
                                                     "tunnels40"))
    long = gaps(nav_scale_report.FAMILIES[priced], ("rooms40long",))
    seeds = len(nav_scale_report.FAMILIES[family])
    return (f"`experiment=nav_scale`, {seeds} seeds, sampled and greedy: clean delivery within {-min(near):.3f} of "
            "the oracle on crowded 10³, every 20³ setting and 40³ blobs and vessels; 40³ buildings with 400 steps and "
            f"D priced at 1,000: within {-min(long):.3f}")


def targets() -> str:
    data = targets_report.headline_data()
    modes = [m for d in data.values() for m in d["modes"].values()]
    return (f"best recipe per setting, 3 seeds, under decision-time rules: all delivered "
            f"{span([m['delivered'] for m in modes])}, steps {span([m['ratio'] for m in modes])}× the oracle's; the "
            f"median target is met with 10 particles, and cannot be met with 2")


def oracle() -> str:
    files = {"exp1": paper.RESULTS / "nav" / "baselines" / "nav1_oracle.json",  # the maps and start sets of exp1's
             "exp2": paper.RESULTS / "exp2_eval" / "oracle.json",  # held-out evaluation
             "exp3 at 20³": paper.RESULTS / "exp3_p10_20_160k_eval" / "oracle.json",
             "exp5 at 10³": paper.RESULTS / "exp5" / "exp5_10_oracle.json",
             "exp5 at 20³": paper.RESULTS / "exp5" / "exp5_20_oracle.json"}
    cells = []
    for name, path in files.items():
        rows = paper.load(path)["rows"]
        rates = span([r["summary"]["collision_free_rate"]["mean"] for r in rows])
        counts = "/".join(str(r["num_particles"]) for r in rows)
        cells.append(f"{name} {rates} ({rows[0]['summary']['episodes']} maps, {counts} particles)")
    return ("collision-free delivery by the exact oracle on the held-out maps: " + ", ".join(cells) +
            "; corner compaction is the strongest classical controller at scale ([nav_scale.md](nav_scale.md))")


def moving_ai() -> str:
    return ("our A* (octile, no corner cutting) reproduces the benchmark's published lengths on `Simple.3dmap`; the "
            "timings and counts are in `docs/maps.md`, not in a committed JSON file (`tests/test_scenarios.py` "
            "checks 200 scenarios)")


def drift() -> str:
    """The flow grid (experiments/flow_grid.sh): the dose at Brownian 0.1 + flow 0.5 on 20^3 vessels, interior
    targets, 10 particles, 200 maps."""
    def dose(name: str) -> str:
        path = HERE / "results" / "flow" / "grid" / "flow_vessels" / name / "b0.1f0.5.json"
        summary = json.loads(path.read_text())["rows"][0]["summary"]
        return f"{summary['delivered_fraction']['mean']:.2f}"

    return ("delivered fraction at Brownian 0.1 + flow 0.5, 20³ vessels, 10 particles, interior targets (200 maps): "
            f"the oracle's plan computed once {dose('oracle')}, replanning every step {dose('oracle_mpc')}, "
            f"`drift_track` {dose('drift_track')}, its clone (`flow_track.pt`) "
            f"{dose('flow_vessels_track1_seed0_no_rules')}, PPO under drift {dose('flow_vessels_seed0')}, the clone "
            f"of the replanning oracle {dose('flow_vessels_mpc1_seed0')}, `nav_scale.pt` zero-shot {dose('nav_scale')}")


# (claim, the paper's, status, headline function, command, report link)
ROWS = (
    ("1 baseline (§4.1)", "reached-all → 100%, ~70% collision-free after 30,000 episodes",
     "holds; the agent learned a map-blind push", exp1,
     "`python -m swarm_ppo.train experiment=exp1`", "[exp1.md](exp1.md)"),
    ("2 scale (§4.2), 20³, 160,000 episodes", "trends as exp1", "trends hold; no better than a fixed push", exp2,
     "`bash experiments/run_160k.sh exp2 0`", "[exp2.md](exp2.md)"),
    ("3 swarm size (§4.3), 10³",
     "~100 of 100 delivered with 5 and 10 particles; collisions double; the 10-particle run destabilises "
     "(over-training)", "collisions double; the collapse is the reward", exp3_10,
     "`python -m swarm_ppo.train experiment=exp3_p10_10`", "[exp3.md](exp3.md)"),
    ("3, 20³, 10 particles, 160,000 episodes", "\"omitted for brevity\"",
     "collapses after ~80,000 episodes; `once` does not",
     lambda: exp3_20(10, "exp3_p10_20_160k_seed0", "exp3_p10_20_once_160k_seed0", "exp3_p10_20_160k_eval",
                     "exp3_p10_20_once_160k_eval"),
     "`bash experiments/run_160k.sh exp3_p10_20 0`", "[exp3.md](exp3.md)"),
    ("3, 20³, 5 particles, 160,000 episodes", "\"omitted for brevity\"",
     "collapses after ~115,000 episodes (rerun); `once` does not",
     lambda: exp3_20(5, "exp3_p5_20_rerun_160k_seed0", "exp3_p5_20_once_160k_seed0", "exp3_p5_20_rerun_160k_eval",
                     "exp3_p5_20_once_160k_eval"),
     "`bash experiments/run_160k.sh exp3_p5_20 0`", "[exp3.md](exp3.md)"),
    ("4 efficiency (§4.4)", "the agent 84–93% faster than A* / Dijkstra", "does not hold", exp4,
     "`python -m swarm_ppo.evaluate experiment=exp4_10 eval.checkpoint=RUN`", "[exp4.md](exp4.md)"),
    ("5 crowded (§4.5)", "all particles delivered \"while avoiding obstacles\" (pictures)",
     "delivery holds; avoiding obstacles does not", exp5,
     "`python -m swarm_ppo.evaluate experiment=exp5_10 eval.checkpoint=RUN`", "[exp5.md](exp5.md)"),
    ("nav1, ours (issue 15)", "—", "done, target met", lambda: nav("nav1", "nav1"),
     "`python -m swarm_ppo.train experiment=nav1`", "[nav.md](nav.md)"),
    ("nav2, ours: 20³", "—", "done, target met", lambda: nav("nav2", "nav2"),
     "`python -m swarm_ppo.train experiment=nav2`", "[nav.md](nav.md)"),
    ("nav3, ours: 10 particles", "—", "done, target met on the mean", lambda: nav("nav3", "nav3"),
     "`python -m swarm_ppo.train experiment=nav3`", "[nav.md](nav.md)"),
    ("nav5, ours: crowded 10³", "—", "done; met at 10 particles, far from the oracle at 15–20",
     lambda: nav("nav5", "nav5"), "`python -m swarm_ppo.train experiment=nav5`", "[nav.md](nav.md)"),
    ("block mode, ours: exp1's maps, 60,000 episodes, 10,000 maps", "—",
     "greedy above the baseline by a hair; sampled not",
     lambda: nav("block10000_60k", "nav1_block10000", folder="block10000_60k"),
     "`bash experiments/nav_block60k.sh`", "[nav.md](nav.md)"),
    ("block mode, ours: crowded maps", "—", "above the baseline", lambda: nav("nav5_block", "nav5_block"),
     "`bash experiments/nav_runs.sh nav5_block_seed0 nav5 0 env.obstacles=block ppo.total_episodes=30000`",
     "[nav.md](nav.md)"),
    ("navigation at scale, ours (issue 21)", "—", "done, as a hybrid controller (decision-time rules)", nav_scale,
     "`python -m swarm_ppo.train experiment=nav_scale seed=1`", "[nav_scale.md](nav_scale.md)"),
    ("targets anywhere, ours (issue 22)", "— (the paper's target is the corner)",
     "done: every target met but the 2-particle median", targets,
     "`bash experiments/targets_runs.sh`", "[targets.md](targets.md)"),
    ("baselines and the exact oracle", "A* / Dijkstra plan one particle's path", "reference", oracle,
     "`python -m swarm_ppo.evaluate experiment=exp1 eval.controller=oracle`",
     "[`../docs/baselines.md`](../docs/baselines.md)"),
    ("delivery against the drift, ours (issue 44)", "\"perturbations such as blood flow\" (§5, future work)",
     "the clone of the drift-aware tracker holds the dose (3 seeds), dirty as its teacher; PPO does not", drift,
     "`bash experiments/flow_grid.sh flow_vessels`", "[flow.md](flow.md)"),
    ("the Moving AI 3D benchmark", "—", "reproduced exactly", moving_ai,
     "`python -m swarm_ppo.scenarios MAP.3dmap MAP.3dmap.3dscen`",
     "[`../docs/maps.md`](../docs/maps.md#the-moving-ai-3d-benchmark)"),
)


def index() -> str:
    lines = ["| claim | the paper | status | headline (from the committed JSON) | command | report |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {claim} | {quote} | {status} | {headline()} | {command} | {link} |"
              for claim, quote, status, headline, command, link in ROWS]
    return "\n".join(lines)


def main() -> None:
    if "--write" not in sys.argv:
        print(index())
        return
    README.write_text(replace_generated(README.read_text(), "index", index(), README))


if __name__ == "__main__":
    main()
