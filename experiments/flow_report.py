"""Tables and figures of experiments/flow.md and its appendix experiments/flow/appendix.md, computed from the JSON
files of experiments/flow_grid.sh under experiments/results/flow/grid/ (nothing typed by hand):
`python experiments/flow_report.py` prints them, `--write` puts the headline into flow.md, the shipped models'
table and the full tables into flow/appendix.md (between their markers), and draws
experiments/figures/flow_dose_SETTING.png (the delivered fraction against each intensity, one line per controller
of FIGURE's selection, with its 95% interval over the maps; flow_dose_SETTING_all.png: every controller) and
experiments/figures/flow_field_vessels.png."""

from __future__ import annotations

import io
import json
import statistics
import sys
from pathlib import Path

from nav_report import write_blocks

HERE = Path(__file__).resolve().parent
GRID = HERE / "results" / "flow" / "grid"
REPORT, APPENDIX = HERE / "flow.md", HERE / "flow" / "appendix.md"
FIGURES = HERE / "figures"
CONTROLLERS = {"oracle": "oracle, planned once (blind)", "oracle_mpc": "oracle replanning every step",
               "compaction": "compaction, planned once", "compaction_mpc": "compaction, replanned on drift",
               "descend": "`descend`", "drift_descend": "`drift_descend` (flow-aware)",
               "static_shortest_path": "`static_shortest_path`", "move_to_extremum": "`move_to_extremum`",
               "drift_track": "`drift_track` (flow-aware)",
               "drift_track_blind": "`drift_track` on the deterministic field (`eval.drift_aware=false`)",
               "drift_track_shield": "`drift_track` under `eval.shield`",
               "nav_scale": "`nav_scale.pt` zero-shot, its rules",
               "nav_scale_no_hold": "`nav_scale.pt` zero-shot, its rules without the hold (`eval.hold_hand_off=false`)"}
# the runs trained under drift, SETTING[_LEVER]_seedN (experiments/flow_grid.sh finds them), under their rules;
# SETTING_LEVER_seedN_no_rules: the same run with no decision-time rule (RULES=none flow_grid.sh), ..._greedy: greedy
LEVERS = {"": "PPO under drift", "mpc1": "clone of `oracle_mpc`, 1 DAgger round",
          "mpc3": "clone of `oracle_mpc`, 3 DAgger rounds",
          "track1": "clone of `drift_track`, 1 DAgger round", "track3": "clone of `drift_track`, 3 DAgger rounds",
          "ft_track1": "clone of `drift_track` fine-tuned by PPO",
          # flow_blobs: the clones of flow_blobs_against (trained against the flow) where the flow runs the other way
          "againsttrack1": "clone of `drift_track` trained against the flow (`flow_blobs_against`), 1 DAgger round"}
NO_RULES, GREEDY = "_no_rules", "_greedy"  # suffixes of a trained run evaluated with no rule, greedy
# level name -> (axis, intensity); "none" is every axis' 0
LEVELS = {"none": (None, 0.0), "f0.25": ("flow", 0.25), "f0.5": ("flow", 0.5), "f1": ("flow", 1.0),
          "b0.05": ("brownian", 0.05), "b0.1": ("brownian", 0.1), "b0.2": ("brownian", 0.2),
          "a0.1": ("actuation", 0.1), "b0.1f0.5": (None, None)}
LABELS = {"none": "none", "f0.25": "flow 0.25", "f0.5": "flow 0.5", "f1": "flow 1", "b0.05": "Brownian 0.05",
          "b0.1": "Brownian 0.1", "b0.2": "Brownian 0.2", "a0.1": "actuation 0.1",
          "b0.1f0.5": "Brownian 0.1 + flow 0.5"}
HEADLINE_LEVELS = ("none", "b0.1f0.5", "f1", "b0.2", "a0.1")
# the headline figure's controllers: the plan made once, the replanning oracle, the strongest classical trackers
# with and without the drift model, and each learned controller as reported (every one: the _all figure)
FIGURE = ("oracle", "oracle_mpc", "static_shortest_path", "drift_track", "drift_track_blind", "nav_scale",
          "nav_scale_no_hold")
# the trained levers drawn there, each as reported: PPO and the clone of oracle_mpc under their rules, the clone
# of drift_track and its PPO fine-tune with no rules (as their teacher runs); sampled. lever -> run with no rules
FIGURE_LEVERS = {"": False, "mpc1": False, "track1": True, "ft_track1": True, "againsttrack1": True}


def lever_and_seed(setting: Path, name: str) -> tuple[str, str]:
    """A trained run's lever and seed from its grid name, EXPERIMENT_[LEVER_]seedN[_no_rules][_greedy]. The grid
    folder is the experiment's name, with _corner or _against where flow_grid.sh moved the target or the inlet
    (flow_vessels_against: flow_vessels' runs) unless the experiment itself is named so (flow_blobs_against)."""
    bare = name.removesuffix(GREEDY).removesuffix(NO_RULES)
    base = setting.name + "_"
    if not bare.startswith(base):
        base = setting.name.removesuffix("_corner").removesuffix("_against") + "_"
    lever, seed = bare[len(base):].rsplit("seed", 1)
    return lever.rstrip("_"), seed


def in_figure(setting: Path, name: str) -> bool:
    """Whether a controller of `setting` has its line in the headline figure (FIGURE, FIGURE_LEVERS)."""
    if name in CONTROLLERS:
        return name in FIGURE
    lever = lever_and_seed(setting, name)[0]
    return (lever in FIGURE_LEVERS and not name.endswith(GREEDY)
            and name.endswith(NO_RULES) == FIGURE_LEVERS[lever])
AXES = {"flow": "flow strength (env.flow_strength)", "brownian": "Brownian (env.brownian)",
        "actuation": "actuation error (env.actuation_error)"}


def controllers_of(setting: Path) -> dict[str, str]:
    """The controllers with results in a setting's folder, in report order, with their labels."""
    found = {p.name for p in setting.iterdir() if p.is_dir()}
    named = {k: v for k, v in CONTROLLERS.items() if k in found}
    for name in sorted(n for n in found if n not in CONTROLLERS and "seed" in n):
        lever, seed = lever_and_seed(setting, name)
        how = (", no rules" if name.removesuffix(GREEDY).endswith(NO_RULES) else "") + \
            (", greedy" if name.endswith(GREEDY) else "")
        named[name] = f"{LEVERS.get(lever, lever)}{how}, seed {seed}"
    return named


def load(setting: Path, controller: str) -> dict[str, dict]:
    """level -> the row of its JSON (the first particle count), for the levels that exist."""
    rows = {}
    for level in LEVELS:
        path = setting / controller / f"{level}.json"
        if path.exists():
            rows[level] = json.loads(path.read_text())["rows"][0]
    return rows


def cell(summary: dict, key: str, interval: bool = True) -> str:
    if key not in summary or summary[key]["mean"] is None:
        return "—"
    value = summary[key]
    if not interval or value["ci95"][0] is None:
        return f"{value['mean']:.2f}"
    lo, hi = (min(1.0, max(0.0, c)) for c in value["ci95"])
    return f"{value['mean']:.2f} [{lo:.2f}, {hi:.2f}]"


def ms(row: dict) -> str:
    return f"{row['ms_per_decision_median']:.2g}" if "ms_per_decision_median" in row else "—"


def over_seeds(runs: list[dict], level: str, key: str) -> str:
    """The mean of `key` at `level` over the seeds' `runs`, with their range where there are several."""
    values = [r[level]["summary"][key]["mean"] for r in runs
              if level in r and key in r[level]["summary"] and r[level]["summary"][key]["mean"] is not None]
    if len(values) < len(runs):
        return "…"
    mean = sum(values) / len(values)
    return f"{mean:.2f}" if len(values) == 1 else f"{mean:.2f} ({min(values):.2f}–{max(values):.2f})"


def headline(setting: Path, out: io.StringIO) -> None:
    """Delivered fraction at the headline levels, one row per controller (the means; intervals in the appendix; a
    trained lever's seeds in one row, their mean and range),
    the share of swarms delivered whole with no control collision at Brownian 0.1 + flow 0.5, and the median ms per
    decision there."""
    print("| controller | " + " | ".join(LABELS[lv] for lv in HEADLINE_LEVELS)
          + " | clean, Brownian 0.1 + flow 0.5 | ms / decision |", file=out)
    print("|---|" + "---|" * (len(HEADLINE_LEVELS) + 2), file=out)
    labels = controllers_of(setting)
    for label, members in seed_groups(setting).items():  # a trained lever's seeds share one row: mean (min–max)
        runs = [load(setting, name) for name in members]
        cells = [over_seeds(runs, lv, "delivered_fraction") for lv in HEADLINE_LEVELS]
        clean = over_seeds(runs, "b0.1f0.5", "clean_delivery_rate")
        timing = ms(runs[0]["b0.1f0.5"]) if "b0.1f0.5" in runs[0] else "—"
        title = f"{label}, {len(runs)} seeds" if len(runs) > 1 else labels[members[0]]
        print(f"| {title} | " + " | ".join(cells) + f" | {clean} | {timing} |", file=out)


def full_tables(setting: Path, out: io.StringIO) -> None:
    """Per measure, every level: the delivered fraction and the clean deliveries with 95% intervals, all
    delivered, control collisions per episode, ms per decision."""
    names = controllers_of(setting)
    levels = [lv for lv in LEVELS if any((setting / n / f"{lv}.json").exists() for n in names)]
    maps = {json.loads(p.read_text())["maps"]["num_maps"] for p in setting.glob("*/*.json")}
    print(f"\n### `{setting.name}` ({', '.join(map(str, sorted(maps)))} held-out maps)\n", file=out)
    for key, measure, interval in (("delivered_fraction", "delivered fraction (the dose)", True),
                                   ("clean_delivery_rate", "all delivered with no control collision", True),
                                   ("reached_all_rate", "all delivered", False),
                                   ("collisions_per_episode", "control collisions per episode", False)):
        print(f"\n{measure}:\n", file=out)
        print("| controller | " + " | ".join(LABELS[lv] for lv in levels) + " |", file=out)
        print("|---|" + "---|" * len(levels), file=out)
        for name, label in names.items():
            rows = load(setting, name)
            cells = [cell(rows[lv]["summary"], key, interval) if lv in rows else "…" for lv in levels]
            print(f"| {label} | " + " | ".join(cells) + " |", file=out)
    print("\nms per decision (median over steps, per environment):\n", file=out)
    print("| controller | " + " | ".join(LABELS[lv] for lv in levels) + " |", file=out)
    print("|---|" + "---|" * len(levels), file=out)
    for name, label in names.items():
        rows = load(setting, name)
        if any("ms_per_decision_median" in r for r in rows.values()):
            print(f"| {label} | " + " | ".join(ms(rows[lv]) if lv in rows else "…" for lv in levels) + " |",
                  file=out)


def clean_maps(setting: Path, out: io.StringIO, level: str = "b0.1f0.5", reference: str = "oracle_mpc") -> None:
    """Where a clean delivery exists: on the maps where the replanning oracle delivered the whole swarm with no
    control collision at `level`, what each controller did there (a trained lever's seeds: their mean). Whether a
    controller's collisions are forced by the drift or are its own way of delivering."""
    def episodes(name: str) -> dict:
        return json.loads((setting / name / f"{level}.json").read_text())["rows"][0]["episodes"]

    def clean(e: dict) -> list[bool]:
        return [a == 1 and c == 0 for a, c in zip(e["reached_all"], e["collisions"], strict=True)]

    oracle = clean(episodes(reference))
    maps = [i for i, ok in enumerate(oracle) if ok]
    print(f"On the {len(maps)} of {len(oracle)} maps where the replanning oracle delivers the whole swarm with no "
          f"control collision ({LABELS[level]}):\n", file=out)
    print("| controller | all delivered there | clean there | clean on every map | control collisions there "
          "(median) |", file=out)
    print("|---|---|---|---|---|", file=out)
    labels = controllers_of(setting)
    for label, members in seed_groups(setting).items():
        if not all((setting / name / f"{level}.json").exists() for name in members):
            continue
        runs = [episodes(name) for name in members]
        cleans = [clean(e) for e in runs]
        reached = statistics.mean(e["reached_all"][i] for e in runs for i in maps)
        there = statistics.mean(c[i] for c in cleans for i in maps)
        anywhere = statistics.mean(sum(c) / len(c) for c in cleans)
        median = statistics.median_high(e["collisions"][i] for e in runs for i in maps)
        title = f"{label}, {len(runs)} seeds" if len(runs) > 1 else labels[members[0]]
        print(f"| {title} | {reached:.2f} | {there:.2f} | {anywhere:.3f} | {median:.0f} |", file=out)


MODELS = HERE / "results" / "flow" / "models"
MODEL_LEVELS = {"b0": "no drift", "b0.1": "Brownian 0.1", "b0.1f0.5": "Brownian 0.1 + flow 0.5"}


def models_table(out: io.StringIO) -> None:
    """Every shipped model under drift (experiments/flow_models.sh), on its own experiment's held-out maps under
    its rules, and nav_scale.pt on vessels with each rule taken away: the dose (and the clean deliveries)."""
    names = sorted({p.stem.rsplit("_", 1)[0] for p in MODELS.glob("*.json")})
    print("| model (rules changed) | particles | " + " | ".join(f"{v}: dose (clean)" for v in MODEL_LEVELS.values())
          + " |", file=out)
    print("|---|---|" + "---|" * len(MODEL_LEVELS), file=out)
    for name in names:
        runs = {lv: json.loads((MODELS / f"{name}_{lv}.json").read_text()) for lv in MODEL_LEVELS
                if (MODELS / f"{name}_{lv}.json").exists()}
        counts = [r["num_particles"] for r in next(iter(runs.values()))["rows"]]
        for i, count in enumerate(counts):
            cells = []
            for lv in MODEL_LEVELS:
                summary = runs[lv]["rows"][i]["summary"] if lv in runs else None
                if summary is None:
                    cells.append("…")
                    continue
                dose, clean = summary["delivered_fraction"]["mean"], summary["clean_delivery_rate"]["mean"]
                cells.append(f"{dose:.2f} ({clean:.2f})")
            print(f"| `{name}` | {count} | " + " | ".join(cells) + " |", file=out)


def seed_groups(setting: Path) -> dict[str, list[str]]:
    """The controllers by report label, a trained lever's seeds in one group (label without ", seed N")."""
    groups: dict[str, list[str]] = {}
    for name, label in controllers_of(setting).items():
        groups.setdefault(label.rsplit(", seed ", 1)[0] if name not in CONTROLLERS else label, []).append(name)
    return groups


def figure(setting: Path, path: Path, every: bool = False) -> None:
    """Delivered fraction against each intensity (three panels), one line per controller (`in_figure`'s, or
    `every` one): a controller's 95% interval over the maps, or a trained lever's mean over its seeds with their
    range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = {label: members for label, members in seed_groups(setting).items()
              if every or in_figure(setting, members[0])}
    palette = plt.cm.tab20(np.linspace(0, 1, 20)) if len(groups) > 10 else plt.cm.tab10(np.linspace(0, 1, 10))
    colours = {label: palette[i % len(palette)] for i, label in enumerate(groups)}
    fig, axes = plt.subplots(1, 3, figsize=(17, 4.6), sharey=True)
    for ax, (axis, title) in zip(axes, AXES.items(), strict=True):
        for label, members in groups.items():
            runs = [load(setting, name) for name in members]
            levels = ["none"] if all("none" in r for r in runs) else []
            levels += [lv for lv, (a, _) in LEVELS.items() if a == axis and all(lv in r for r in runs)]
            levels = [lv for lv in levels if all("delivered_fraction" in r[lv]["summary"] for r in runs)]
            if not levels:
                continue
            xs = [LEVELS[lv][1] for lv in levels]
            doses = [[r[lv]["summary"]["delivered_fraction"] for r in runs] for lv in levels]
            ys = [sum(d["mean"] for d in ds) / len(ds) for ds in doses]
            if len(runs) == 1:  # the interval over the maps
                lo = [y - max(0.0, ds[0]["ci95"][0]) for y, ds in zip(ys, doses, strict=True)]
                hi = [min(1.0, ds[0]["ci95"][1]) - y for y, ds in zip(ys, doses, strict=True)]
            else:  # the range over the seeds
                lo = [y - min(d["mean"] for d in ds) for y, ds in zip(ys, doses, strict=True)]
                hi = [max(d["mean"] for d in ds) - y for y, ds in zip(ys, doses, strict=True)]
            trained = members[0] not in CONTROLLERS  # trained under drift: solid and thicker
            seeds = f" ({len(runs)} seeds)" if len(runs) > 1 else ""
            gaps = len(levels) < 1 + sum(a == axis for a, _ in LEVELS.values())  # no line across a level not run
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", ms=4, capsize=3,
                        linestyle="none" if gaps else "-" if trained else "--",
                        lw=2.2 if trained else 1.2, color=colours[label], label=label.replace("`", "") + seeds)
        ax.set_xlabel(title)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("delivered fraction (dose)")
    axes[-1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    chosen = "every controller" if every else "the main controllers"
    fig.suptitle(f"{setting.name}, {chosen}: the dose against each perturbation, one at a time (95% intervals over "
                 "the maps; a trained lever's seeds: their mean and range)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def flow_field_figure(path: Path, map_index: int = 1, strength: float = 0.5) -> None:
    """The flow field of one held-out 20^3 vessel map (flow_vessels' maps, the inlet at (0,0,0)): arrows of each
    moving voxel's expected carry per step, coloured by its carry probability, inside the faint lumen; and how the
    carry probability is spread over the free voxels (the stagnant branches carry nothing)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import torch

    from swarm_ppo.core.cli import compose_config
    from swarm_ppo.evaluation.evaluate import held_out_maps
    from swarm_ppo.figures.plot import LUMEN_EDGE, LUMEN_FACE
    from swarm_ppo.planning.flow import NEIGHBOURS, carry_tables, darcy_pressure, flow_ends, velocity

    config = compose_config(["experiment=flow_vessels", "eval.num_maps=2"])
    obstacles = torch.from_numpy(held_out_maps(config, [10]).obstacles[map_index : map_index + 1])
    inlet, outlet = flow_ends(obstacles, "start")
    v = velocity(darcy_pressure(obstacles, inlet, outlet), obstacles)
    direction, probability = carry_tables(v, obstacles, strength)
    size = obstacles.shape[1:]
    chance = probability[0].view(*size).numpy()
    carry = (NEIGHBOURS[direction[0]].float() * probability[0, :, None]).view(*size, 3).numpy()
    free = ~obstacles[0].numpy()
    fig = plt.figure(figsize=(12, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.computed_zorder = False
    ax.voxels(*(np.indices(np.array(size) + 1) - 0.5), free, facecolors=LUMEN_FACE, edgecolor=LUMEN_EDGE,
              linewidth=0.2)
    moving = np.argwhere(chance > 0)
    colours = plt.cm.viridis(chance[tuple(moving.T)] / max(chance.max(), 1e-9))
    ax.quiver(*moving.T, *carry[tuple(moving.T)].T, length=1.0, normalize=False, colors=colours, linewidth=1.0)
    ax.set(xlim=(-0.5, size[0] - 0.5), ylim=(-0.5, size[1] - 0.5), zlim=(-0.5, size[2] - 0.5),
           xlabel="x", ylabel="y", zlabel="z")
    ax.set_box_aspect(tuple(size))
    ax.view_init(elev=22, azim=-58)
    scale = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, max(float(chance.max()), 1e-9)))
    fig.colorbar(scale, ax=ax, shrink=0.6, label="carry probability per step")
    ax.set_title(f"held-out vessel map {map_index}: expected carry per step (env.flow_strength={strength})",
                 fontsize=9)
    hist = fig.add_subplot(1, 2, 2)
    values = chance[free]
    hist.hist(values, bins=np.linspace(0, 1, 21), color="steelblue")
    hist.set_xlabel("carry probability per step")
    hist.set_ylabel("free voxels")
    hist.set_title(f"{(values > 0).mean():.0%} of the {int(free.sum())} free voxels carry at all "
                   f"({(values >= 0.05).mean():.0%} at 0.05 or more); "
                   f"median carry where moving {np.median(values[values > 0]):.2f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    settings = sorted(p for p in GRID.iterdir() if p.is_dir())
    head, where_clean, tables, models = io.StringIO(), io.StringIO(), io.StringIO(), io.StringIO()
    headline(GRID / "flow_vessels", head)
    clean_maps(GRID / "flow_vessels", where_clean)
    models_table(models)
    for setting in settings:
        full_tables(setting, tables)
    if "--write" not in sys.argv:
        print(head.getvalue(), where_clean.getvalue(), models.getvalue(), tables.getvalue())
        return
    write_blocks(REPORT, {"headline": head.getvalue(), "clean": where_clean.getvalue()})
    write_blocks(APPENDIX, {"models": models.getvalue(), "tables": tables.getvalue()})
    for setting in settings:  # a figure where the grid has its one-at-a-time levels
        if len({p.stem for p in setting.glob("*/*.json")} - {"none", "b0.1f0.5"}) >= 3:
            figure(setting, FIGURES / f"flow_dose_{setting.name}.png")
            figure(setting, FIGURES / f"flow_dose_{setting.name}_all.png", every=True)
    flow_field_figure(FIGURES / "flow_field_vessels.png")


if __name__ == "__main__":
    main()
