"""Tables of experiments/nav_scale.md (issue 21), computed from the JSON files that experiments/nav_scale_eval.sh
writes under experiments/results/nav_scale/SETTING/ (nothing typed by hand):
    python experiments/nav_scale_report.py            # print
    python experiments/nav_scale_report.py --write    # replace the tables in nav_scale.md

Per setting and particle count: each policy's held-out rates (sampled and greedy), the baselines and the oracle on
the same maps and start sets, the share of maps where the oracle's search finished within its budget, and each
policy's collision-free gap to the oracle on exactly those maps (paired per map)."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "nav_scale"
REPORT = HERE / "nav_scale.md"
SETTINGS = ("crowded10", "blobs20", "rooms20", "tunnels20", "blobs40", "rooms40", "tunnels40")
BASELINES = ("follow_path", "corner", "oracle")


def load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def rate(row: dict, key: str) -> str:
    s = row["summary"][key]
    return f"{s['mean']:.3f} [{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]"


def oracle_gap(policy: dict, oracle: dict) -> tuple[float, int] | None:
    """Mean over the maps where the oracle's search finished of (policy collision-free - oracle collision-free),
    and how many maps that is; None where the oracle's file predates the `oracle_optimal` record."""
    if "oracle_optimal" not in oracle["episodes"]:
        return None
    finished = [i for i, done in enumerate(oracle["episodes"]["oracle_optimal"]) if done]
    if not finished:
        return float("nan"), 0
    free = [c == 0 for c in policy["episodes"]["collisions"]]
    free_oracle = [c == 0 for c in oracle["episodes"]["collisions"]]
    return sum(free[i] - free_oracle[i] for i in finished) / len(finished), len(finished)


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
    first = next(iter(results.values()))
    print(f"\n#### {setting}: {first['rows'][0]['setting']}, {first['rows'][0]['summary']['episodes']} maps, "
          f"{first['env']['max_steps'] or 'n + m + l + 20'} steps\n", file=out)
    print("| controller | P | reached-all [95% CI] | collision-free [95% CI] | collisions / episode | "
          "oracle finished / gap to it where it did |", file=out)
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
                extra = "" if gap is None else f"{gap[0]:+.3f} on {gap[1]} maps"
            print(f"| {label} | {p} | {rate(row, 'reached_all_rate')} | {rate(row, 'collision_free_rate')} | "
                  f"{row['summary']['collisions_per_episode']['mean']:.3f} | {extra} |", file=out)


def result_budget(result: dict) -> str:
    budget = result.get("eval", {}).get("oracle_budget")
    return "not recorded" if budget is None else f"{budget:,} states"


def report() -> str:
    out = io.StringIO()
    for setting in SETTINGS:
        setting_table(setting, out)
    return out.getvalue()


def main() -> None:
    text = report()
    if "--write" not in sys.argv:
        print(text)
        return
    doc = REPORT.read_text()
    start, end = "<!-- tables:start -->", "<!-- tables:end -->"
    head, rest = doc.split(start)
    _, tail = rest.split(end)
    REPORT.write_text(f"{head}{start}\n{text}{end}{tail}")


if __name__ == "__main__":
    main()
