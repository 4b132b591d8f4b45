"""The shipped models carry their rules (experiments/models/README.md).

For every experiments/models/X.pt the README's table names its experiment, the committed evaluation JSON of its
reported row and the two commands (evaluate, train). Without running an episode, each test checks that
- the evaluate command sets no decision-time rule and no env/ppo/model key itself: only which maps (data.*,
  eval.num_maps), the sampling seed, the file and the threads, so the rules come from the experiment's defaults;
- the config that command composes (and the same with eval.greedy=true) has the rules, the env keys, the map keys
  and the map count the JSON records it was measured with: the JSON, written by the evaluation itself, is the
  independent record, and nothing of it is typed here;
- the train (or imitate) command composes the config stored in X.pt, key for key in what training reads (the
  checkpoint's own resume check), its episode count and, for a clone, its imitation keys.
"""

import dataclasses
import json
import re
from pathlib import Path

import pytest

from swarm_ppo.core.config import EnvConfig, EvalConfig, validate
from swarm_ppo.learn import checkpoint
from tests.learning import compose_config

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "experiments" / "models"
README = MODELS / "README.md"
# The decision-time rules of an evaluation (eval.*), beside the controller they apply to.
RULES = ("controller", "greedy", "shield", "avoid_revisits", "stack_descend", "hold_hand_off")
# What an evaluate command may choose itself: which held-out maps and how many (data.*, eval.num_maps, eval.data_seed,
# eval.particles), the seed of the sampled actions (and of the random targets), the file, the threads.
ROW_CHOICES = ("experiment", "seed", "eval.checkpoint", "eval.num_maps", "eval.data_seed", "eval.particles",
               "torch_threads", "data.")
# The data keys that decide the held-out maps generated from eval.data_seed (the rest name the training set); the
# blob parameters only where blobs are drawn (structured generators take none).
MAP_KEYS = ("size", "generator", "planner", "path_cost", "corner_cutting", "footprint", "clear_corners", "crop",
            "source", "path")
BLOB_KEYS = ("max_obstacles", "min_obstacle_size", "max_obstacle_size")


def table() -> dict[str, dict]:
    """The README's table, by model file name: its experiment, record (two JSON paths) and commands."""
    rows = {}
    for line in README.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        name = re.fullmatch(r"`(\w+)\.pt`", cells[0]) if len(cells) > 1 else None
        if not name:
            continue
        code = [c for cell in cells[1:] for c in re.findall(r"`([^`]+)`", cell)]
        record = next(c for c in code if c.endswith(".json"))
        rows[name.group(1)] = {
            "experiment": re.findall(r"`([^`]+)`", cells[1])[0],
            "record": [ROOT / record.replace("{sampled,greedy}", mode) for mode in ("sampled", "greedy")],
            "evaluate": next(c for c in code if c.startswith("python -m swarm_ppo.evaluate ")).split()[3:],
            "train": next(c for c in code if re.match(r"python -m swarm_ppo\.(train|imitate) ", c)),
        }
    return rows


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def recorded_rule(record: dict, key: str):
    """A rule as the evaluation recorded it: its eval section (every file since it was written); the oldest files hold
    controller and greedy at the top, and a rule that did not exist when they ran was off: its default."""
    if "eval" in record:
        return record["eval"].get(key, getattr(EvalConfig(), key))
    return record.get(key, getattr(EvalConfig(), key))


@pytest.mark.parametrize("model", sorted(p.stem for p in MODELS.glob("*.pt")))
def test_shipped_model_runs_under_its_experiments_rules(model):
    rows = table()
    assert model in rows, f"experiments/models/{model}.pt has no row in {README}"
    row = rows[model]
    evaluate = row["evaluate"]
    assert f"experiment={row['experiment']}" in evaluate and f"eval.checkpoint=experiments/models/{model}.pt" \
        in evaluate, evaluate
    given = [arg.split("=", 1)[0] for arg in evaluate]
    assert all(key.startswith(ROW_CHOICES) for key in given), \
        f"{model}: a rule or recipe key on the command line ({given}); it belongs in the experiment's defaults"

    state = checkpoint.load(MODELS / f"{model}.pt")
    for path, greedy in zip(row["record"], (False, True), strict=True):
        record = json.loads(path.read_text())
        config = validate(compose_config(*evaluate, *(["eval.greedy=true"] if greedy else [])))
        where = f"{model}: {path.relative_to(ROOT)}"
        assert record["greedy"] is greedy, where
        for key in RULES:
            assert getattr(config.eval, key) == recorded_rule(record, key), f"{where}: eval.{key}"
        env = dataclasses.asdict(config.env)
        for key, value in env.items():  # keys newer than the file: at their default, which is how it ran
            expected = record["env"].get(key, getattr(EnvConfig(), key))
            assert _plain(value) == _plain(expected), f"{where}: env.{key} is {value}, measured with {expected}"
        data = dataclasses.asdict(config.data)
        keys = MAP_KEYS + (BLOB_KEYS if data["generator"] in ("blobs", "mixed") else ())
        for key in keys:
            assert _plain(data[key]) == _plain(record["data"].get(key, data[key])), f"{where}: data.{key}"
        maps = record["maps"]
        assert maps["source"] == "generated" and (config.eval.num_maps, config.eval.data_seed) == \
            (maps["num_maps"], maps["seed"]), f"{where}: the row's maps"
        counts = list(config.eval.particles) or [config.env.num_particles]
        assert counts == [r["num_particles"] for r in record["rows"]], f"{where}: particle counts"
        # measured on a network trained on this file's training maps (the run it was exported from, or the file)
        assert record["training_data"]["sha256"] == state["data_fingerprint"]["sha256"], where


@pytest.mark.parametrize("model", sorted(p.stem for p in MODELS.glob("*.pt")))
def test_shipped_model_experiment_reproduces_its_training_config(model):
    row = table()[model]
    command = row["train"].split()
    assert f"experiment={row['experiment']}" in command, command
    ours = dataclasses.asdict(validate(compose_config(*command[3:])))
    path = MODELS / f"{model}.pt"
    state = checkpoint.load(path)
    checkpoint.resume_config(state, ours, path)  # refuses, naming each one, any key training reads that differs
    saved = checkpoint.saved_config(state)
    assert saved["ppo"]["total_episodes"] == ours["ppo"]["total_episodes"]  # a resume may change it; this may not
    if command[2] == "swarm_ppo.imitate":  # a clone: what imitate reads beside the recipe
        assert saved["imitate"] == ours["imitate"]
        assert saved["eval"]["oracle_objective"] == ours["eval"]["oracle_objective"]
