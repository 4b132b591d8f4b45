"""Faults and bad input: kill -9 and resume, non-finite training, unwritable outputs, corrupted files,
fuzzed overrides, determinism. Each case class and its count is listed in docs/reliability.md."""

import dataclasses
import random
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_ppo import checkpoint, dataset
from swarm_ppo.cli import describe
from swarm_ppo.config import Config, ConfigError, DataConfig, EnvConfig, TrainingError
from swarm_ppo.train import train
from tests.test_train import SMOKE, compose_config, read_metrics

# Long enough (about 8 s of training on a quiet machine) to be killed several times; checkpoints after every
# iteration.
KILLABLE = ["experiment=exp1", "ppo.total_episodes=1000", "ppo.num_envs=8", "ppo.rollout_steps=16",
            "ppo.epochs=2", "ppo.minibatches=2", "env.max_steps=12", "data.num_maps=16", "logger.progress=false",
            "logger.log_every_episodes=5", "logger.tensorboard=false", "logger.checkpoint_every_iterations=1"]


def test_kill_nine_and_resume_matches_an_uninterrupted_run(tmp_path):
    train(compose_config(*KILLABLE), tmp_path / "whole")
    run = tmp_path / "killed"
    rng = random.Random(0)
    kills = 0
    def progress():
        metrics = run / "metrics.jsonl"
        return len(metrics.read_text().splitlines()) if metrics.exists() else 0

    for _ in range(3):
        resume = [f"resume={run}"] if (run / "checkpoints" / "latest.pt").exists() else []
        proc = subprocess.Popen([sys.executable, "-m", "swarm_ppo.train", *KILLABLE, *resume,
                                 f"hydra.run.dir={run}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # Kill at a random moment once training is under way (start-up time varies with machine load).
        started = progress()
        while progress() <= started + 2 and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, 1.5))
        if proc.poll() is not None:
            break
        proc.kill()
        proc.wait()
        kills += 1
        if (run / "checkpoints" / "latest.pt").exists():
            state = checkpoint.load(run)  # whatever moment it died, the latest checkpoint loads
            assert state["counters"]["iteration"] >= 1
    assert kills >= 2
    resume = [f"resume={run}"] if (run / "checkpoints" / "latest.pt").exists() else []
    final = subprocess.run([sys.executable, "-m", "swarm_ppo.train", *KILLABLE, *resume, f"hydra.run.dir={run}"],
                           capture_output=True, text=True, timeout=600)
    assert final.returncode == 0, final.stderr
    whole, killed = read_metrics(tmp_path / "whole"), read_metrics(run)
    assert len(whole) > 20 and killed == whole  # no duplicated, missing or different line
    assert not list((run / "checkpoints").glob(".*.tmp"))


def test_non_finite_training_stops_and_keeps_the_last_checkpoint(tmp_path):
    cfg = compose_config("experiment=exp1", *SMOKE, "ppo.total_episodes=400", "logger.checkpoint_every_iterations=1",
                         "ppo.learning_rate=1e12", "ppo.max_grad_norm=1e30")
    with pytest.raises(TrainingError, match=r"non-finite (loss|grad_norm|parameters).* iteration \d+"):
        train(cfg, tmp_path)
    if (tmp_path / "checkpoints" / "latest.pt").exists():
        state = checkpoint.load(tmp_path)
        assert all(torch.isfinite(v).all() for v in state["model"].values())


def test_non_finite_training_from_the_cli_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.train", "experiment=exp1", *SMOKE, "ppo.total_episodes=400",
                        "ppo.learning_rate=1e12", "ppo.max_grad_norm=1e30", f"hydra.run.dir={tmp_path}"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "non-finite" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_unwritable_output_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(TrainingError, match="not writable"):
        train(compose_config("experiment=exp1", *SMOKE), blocker / "run")
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.train", "experiment=exp1", *SMOKE,
                        f"hydra.run.dir={blocker}/run"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not a directory" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_full_disk_while_checkpointing_keeps_the_previous_one(tmp_path, monkeypatch):
    cfg = compose_config("experiment=exp1", *SMOKE, "ppo.total_episodes=60", "logger.checkpoint_every_iterations=1")
    writes = {"n": 0}
    real_save = checkpoint.save

    def save_then_fill_disk(state, *paths):
        writes["n"] += 1
        if writes["n"] == 3:
            raise OSError(28, "No space left on device")
        real_save(state, *paths)

    monkeypatch.setattr(checkpoint, "save", save_then_fill_disk)
    with pytest.raises(TrainingError, match="No space left on device.*previous checkpoint is kept"):
        train(cfg, tmp_path)
    assert checkpoint.load(tmp_path)["counters"]["iteration"] == 2


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_truncated_or_flipped_files_are_rejected(tmp_path_factory, data):
    base = tmp_path_factory.getbasetemp()
    ckpt, maps = base / "ok.pt", base / "ok.npz"
    if not ckpt.exists():
        checkpoint.save({"config": {}, "model": {"w": torch.ones(64)}}, ckpt)
        dataset.save(dataset.generate(DataConfig(num_maps=4), EnvConfig(), seed=0), maps)
    source = data.draw(st.sampled_from([ckpt, maps]))
    raw = bytearray(source.read_bytes())
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        offset = data.draw(st.integers(0, len(raw) - 1))
        raw[offset] ^= data.draw(st.integers(1, 255))
    bad = base / f"bad{source.suffix}"
    bad.write_bytes(bytes(raw))
    error = checkpoint.CheckpointError if source == ckpt else dataset.DatasetError
    try:
        (checkpoint.load if source == ckpt else dataset.load)(bad)
    except error as exc:
        assert str(bad) in str(exc) and "\n" not in str(exc)
    else:
        # A flipped byte in zip padding or metadata that no reader uses can leave the content intact.
        assert source == maps


# Every leaf key of the schema with a strategy mixing valid, invalid and wrongly typed values.
VALUES = st.one_of(st.integers(-3, 40), st.floats(-1.0, 2.0, allow_nan=False), st.sampled_from(
    ["pass", "block", "paper", "channels", "astar", "dijkstra", "paper12", "face6", "moore26", "true", "false",
     "null", "abc", "[1,2]", "[4,4,4]", "cpu", "linear", "tanh", "random", "dataset"]))


def leaf_keys(node, prefix=""):
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        if dataclasses.is_dataclass(value):
            yield from leaf_keys(value, f"{prefix}{f.name}.")
        elif f.name not in ("experiment", "resume"):
            yield f"{prefix}{f.name}"


KEYS = sorted(leaf_keys(Config()))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(KEYS), VALUES), min_size=1, max_size=3))
def test_fuzzed_overrides_run_or_fail_with_one_line(tmp_path_factory, overrides):
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    fuzz = [f"{k}={v}" for k, v in overrides]
    # The smoke preset first keeps the runs short; fuzzed keys come last so they win.
    try:
        cfg = compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false", *fuzz)
        summary = train(cfg, tmp_path_factory.mktemp("run"))
    except (ConfigError, HydraException, OmegaConfBaseException, dataset.DatasetError, TrainingError) as exc:
        message = describe(exc)
        assert message and "\n" not in message
        return
    assert summary["episodes"] >= 1


def test_same_seed_is_byte_identical_and_seeds_differ(tmp_path):
    common = ["experiment=exp1", *SMOKE, "logger.tensorboard=false"]
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train(compose_config(*common, f"seed={seed}"), tmp_path / name)
    a, b, c = ((tmp_path / n / "metrics.jsonl").read_bytes() for n in "abc")
    assert a == b and a != c
    np.testing.assert_array_equal(checkpoint.load(tmp_path / "a")["model"]["actor.2.weight"],
                                  checkpoint.load(tmp_path / "b")["model"]["actor.2.weight"])
