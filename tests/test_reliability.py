"""Faults and bad input: kill -9 and resume, non-finite training, unwritable outputs, corrupted files,
fuzzed overrides, determinism. Each case class and its count is listed in docs/reliability.md."""

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import random
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_ppo.core.atomic import strict_json
from swarm_ppo.core.cli import CONFIG_DIR, describe
from swarm_ppo.core.config import Config, ConfigError, DataConfig, EnvConfig, TrainingError, validate
from swarm_ppo.learn import checkpoint
from swarm_ppo.learn.train import main as train_main
from swarm_ppo.learn.train import train
from swarm_ppo.maps import dataset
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
    assert f"  run directory: {run}" in final.stdout.splitlines()  # the summary, printed at the end
    assert final.stdout.splitlines()[-1].startswith("  evaluate it: python -m swarm_ppo.evaluate experiment=exp1 ")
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
    # it stops in the first iterations, before the first periodic checkpoint (every 50): it says there is none
    assert "no checkpoint was written yet" in r.stderr and not (tmp_path / "checkpoints" / "latest.pt").exists()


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


# ---------------------------------------------------------------------------------------------------------------
# Runs you can trust (issue 12): held-out maps, resume from the run alone, graceful stops, no silent typos, one
# line instead of a traceback. docs/reliability.md lists each case with its test.

# Short enough for a subprocess test, long enough to be stopped twice after the checks that run while it trains:
# ~200 iterations of ~10 episodes, about 6 s of training on a quiet 2-core machine, against the 1-2 s the checks
# take (at 150 episodes, 0.4 s, the resumed run sometimes finished during them and the signal met the default
# handler); no periodic checkpoint, so a checkpoint that is there after a stop was written by the stop.
STOPPABLE = ["experiment=exp1", "ppo.total_episodes=2000", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=1",
             "ppo.minibatches=2", "env.max_steps=12", "data.num_maps=16", "logger.progress=false",
             "logger.log_every_episodes=5", "logger.tensorboard=false", "logger.checkpoint_every_iterations=1000"]


def lines(run):
    path = run / "metrics.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def test_sigint_and_sigterm_stop_with_a_checkpoint_and_resume_identically(tmp_path, monkeypatch, capsys):
    train(compose_config(*STOPPABLE), tmp_path / "whole")
    run = tmp_path / "run"
    fresh, resume = compose_config(*STOPPABLE), compose_config(*STOPPABLE, f"resume={run}")  # composed ahead
    rounds = [(signal.SIGINT, [*STOPPABLE, f"hydra.run.dir={run}"]),
              (signal.SIGTERM, [f"resume={run}"])]  # the run alone: its saved config
    for signum, argv in rounds:
        proc = subprocess.Popen([sys.executable, "-m", "swarm_ppo.train", *argv], cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        started = lines(run)
        while lines(run) <= started and proc.poll() is None:
            time.sleep(0.05)
        # A second writer while it trains (a new run, then a resume): refused in code and on the command line,
        # and the run is untouched (its metrics end up byte-identical below).
        with pytest.raises(TrainingError, match=rf"run directory {run}: in use by another process \(pid {proc.pid}\)"):
            train(resume) if signum == signal.SIGTERM else train(fresh, run)
        monkeypatch.setattr(sys, "argv", ["train", *argv])  # the same command line again
        with pytest.raises(SystemExit) as exit_info:
            train_main()
        assert exit_info.value.code == 2 and "in use by another process" in capsys.readouterr().err
        assert proc.poll() is None, "the run ended before it could be stopped: raise ppo.total_episodes"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 128 + signum, err
        assert err.strip().splitlines() == [
            f"stopped by {signal.Signals(signum).name} after iteration {checkpoint.load(run)['counters']['iteration']} "
            f"({checkpoint.load(run)['counters']['episodes']} episodes); checkpoint {run}/checkpoints/latest.pt; "
            f"continue with: python -m swarm_ppo.train resume={run}"]
        # the checkpoint was written at the stop: it has seen every metrics line there is
        assert checkpoint.load(run)["counters"]["metrics_lines"] == lines(run) > started
    assert not (tmp_path / "outputs").exists()  # the resume wrote into the run, no stray directory
    train(compose_config(*STOPPABLE, f"resume={run}"))
    assert (run / "metrics.jsonl").read_bytes() == (tmp_path / "whole" / "metrics.jsonl").read_bytes()


SMOKE_NO_TB = ["experiment=exp1", *SMOKE, "logger.tensorboard=false"]


def scalars(run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tensorboard")).Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
            if tag != "charts/env_steps_per_s"}  # a wall-clock rate: its values differ from run to run


def test_resuming_a_finished_run_keeps_tensorboard_and_one_hparams_entry(tmp_path, monkeypatch):
    from tensorboard.summary.writer import event_file_writer

    # Event files are named <second>.<host>.<pid>.<counter>: start the process's counter at 8 so the resume's
    # file (counter 10) sorts before the first run's (8) whenever both open in the same second, as they did
    # when this test ran late in the suite. The run must keep every point anyway.
    if hasattr(event_file_writer, "AtomicCounter"):  # TensorBoard internals (2.x): without them, unpinned
        monkeypatch.setattr(event_file_writer, "_global_uid", event_file_writer.AtomicCounter(8))
    common = ["experiment=exp1", *SMOKE]
    run = tmp_path / "run"
    train(compose_config(*common), run)
    before, hparams = scalars(run), run / "tensorboard" / "hparams"
    assert before and len(list(hparams.glob("events.*"))) == 1
    summary = train(compose_config(*common, f"resume={run}"))  # already finished: nothing to do
    assert summary["report"].startswith("nothing to train: the run already has")
    assert summary["episodes"] == checkpoint.load(run)["counters"]["episodes"]
    assert scalars(run) == before and len(list(hparams.glob("events.*"))) == 1
    # longer, with keys training never reads changed: a resume, not a mismatch
    train(compose_config(*common, "ppo.total_episodes=40", "data.out=elsewhere.npz", "eval.num_maps=3",
                         f"resume={run}"))
    after = scalars(run)
    assert all(after[tag][:len(points)] == points for tag, points in before.items())  # nothing lost or rewritten
    assert all(len(after[tag]) > len(points) for tag, points in before.items())
    assert len({step for step, _ in after["charts/reward_mean_100"]}) == len(after["charts/reward_mean_100"])
    assert len(list(hparams.glob("events.*"))) == 1
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    entry = EventAccumulator(str(hparams)).Reload()  # the one entry holds the final values of the longer run
    assert entry.Scalars("final/reached_all_rate")[-1].value == pytest.approx(read_metrics(run)[-1]["reached_all_rate"])


def test_training_summary_names_the_run_and_a_command_that_evaluates_it(tmp_path, capsys):
    from swarm_ppo.evaluation.evaluate import evaluate

    # feature_dim and max_steps differ from the exp1 preset: the evaluation command must carry them.
    # 16 episodes per block > ~10 per iteration, so the first progress bar update has no block yet.
    summary = train(compose_config("experiment=exp1", *SMOKE, "ppo.total_episodes=40", "logger.log_every_episodes=16",
                                   "model.feature_dim=16", "logger.progress=true", "logger.tensorboard=false"),
                    tmp_path / "run")
    captured = capsys.readouterr()
    assert "reached=–" in captured.err and "coll_free=–" in captured.err  # the bar before any block
    assert captured.out == ""  # in code: the summary is returned; the command line prints it (kill -9 test)
    out = summary["report"].splitlines()
    rows = read_metrics(tmp_path / "run")
    episodes = checkpoint.load(tmp_path / "run")["counters"]["episodes"]
    assert out[-4].startswith(f"training finished: {episodes} episodes, ")
    reached = sum(r["reached_all_rate"] for r in rows) / len(rows)  # fewer than 1,000 episodes: every block
    free = sum(r["collision_free_rate"] for r in rows) / len(rows)
    assert out[-3] == f"  reached-all {reached:.3f}, collision-free {free:.3f} over the last {16 * len(rows)} episodes"
    assert out[-2] == f"  run directory: {tmp_path / 'run'}"
    command = shlex.split(out[-1].removeprefix("  evaluate it: "))
    assert command[:3] == ["python", "-m", "swarm_ppo.evaluate"] and "model.feature_dim=16" in command
    result = evaluate(compose_config(*command[3:], "eval.num_maps=4", "logger.progress=false"), tmp_path / "eval")
    assert result["rows"][0]["summary"]["episodes"] == 4
    with pytest.raises(checkpoint.CheckpointError, match="model.feature_dim: checkpoint 16 vs run 32"):
        evaluate(compose_config("experiment=exp1", f"eval.checkpoint={tmp_path / 'run'}"), tmp_path / "eval")


def test_resume_refuses_maps_that_changed(tmp_path):
    from swarm_ppo.maps.dataset import training_maps

    maps = tmp_path / "maps.npz"
    common = [*SMOKE_NO_TB, f"data.path={maps}"]
    dataset.save(dataset.generate(DataConfig(num_maps=16), EnvConfig(), seed=0), maps)
    train(compose_config(*common, "ppo.total_episodes=8"), tmp_path / "run")
    original = maps.read_bytes()
    for other in (dataset.generate(DataConfig(num_maps=16), EnvConfig(), seed=1),  # regenerated in place
                  training_maps(validate(compose_config(*common))).subset(slice(0, 8))):  # fewer of the same maps
        dataset.save(other, maps)
        with pytest.raises(dataset.DatasetError, match=rf"data set {maps}: not the maps run .* trained on"):
            train(compose_config(*common, f"resume={tmp_path / 'run'}"))
    maps.write_bytes(original)
    assert train(compose_config(*common, f"resume={tmp_path / 'run'}"))["episodes"] >= 16


@pytest.fixture
def open_dir():
    """A temporary directory every user may enter (pytest's own are owner-only), for checks as nobody."""
    path = Path(tempfile.mkdtemp(prefix="swarm_ppo_test_"))
    path.chmod(0o755)
    yield path
    for sub in path.rglob("*"):
        if sub.is_dir():
            sub.chmod(0o755)
    shutil.rmtree(path)


def test_a_read_only_run_directory_is_one_line_in_code_too(open_dir):
    run = open_dir / "run"
    train(compose_config(*SMOKE_NO_TB), run)
    run.chmod(0o555)
    # Permission bits do not stop root: check as nobody (the effective uid alone, restored after). The config is
    # composed first, as the caller: nobody may not enter the checkout (a private home or `mktemp -d` directory).
    resume = compose_config(*SMOKE_NO_TB, "ppo.total_episodes=40", f"resume={run}")
    as_reader = effective_uid(NOBODY) if os.geteuid() == 0 else contextlib.nullcontext()
    with as_reader, pytest.raises(TrainingError, match=rf"output directory {run} is not writable \(Permission"):
        train(resume)
    assert read_metrics(run) and checkpoint.load(run)  # untouched


NOBODY = 65534


@contextlib.contextmanager
def effective_uid(uid):
    os.seteuid(uid)
    try:
        yield
    finally:
        os.seteuid(0)


def test_non_finite_and_out_of_range_values_are_rejected_for_every_key():
    from omegaconf import OmegaConf

    base = compose_config("experiment=exp1")  # the command line's parsing of nan/inf: the CLI cases below

    def with_value(key, value):
        cfg = base.copy()
        OmegaConf.update(cfg, key, value)
        return cfg

    # every float key of every group, found by walking the schema (keys added later are covered too)
    floats = [k for k in KEYS if isinstance(_get(Config(), k), float)]
    assert len(floats) >= 10
    for key in floats:
        for value in (math.nan, math.inf, -math.inf):
            with pytest.raises(ConfigError, match=rf"^{re.escape(key)}=(nan|inf|-inf) must be a finite number$"):
                validate(with_value(key, value))
    seeds = [k for k in KEYS if k.rsplit(".", 1)[-1] == "seed" or k.endswith("_seed")]
    assert set(seeds) == {"seed", "data.seed", "eval.data_seed"}
    for key in seeds:
        for value in (-1, 2**32, 10**20):
            with pytest.raises(ConfigError, match=rf"^{re.escape(key)}={value} must be in 0\.\.4294967295$"):
                validate(with_value(key, value))
        validate(with_value(key, 2**32 - 1))


def _get(node, dotted):
    for part in dotted.split("."):
        node = getattr(node, part)
    return node


def test_strict_json_writes_null_for_undefined_numbers():
    text = strict_json({"a": math.nan, "b": [math.inf, 1.5, -math.inf], "c": {"d": (2, math.nan)}})
    assert text == '{"a": null, "b": [null, 1.5, null], "c": {"d": [2, null]}}'


# Bad command lines, each run through its entry point's main() exactly as `python -m swarm_ppo.X ARGS` runs it, all
# in ONE fresh interpreter (starting Python and torch costs seconds per process), each case in an empty working
# directory that must stay empty when the case fails. The interpreter's stderr per case is what a user would see.
DRIVER = r"""
import contextlib, importlib, io, json, os, sys, traceback
results = {}
for case in json.load(open(sys.argv[1])):
    os.makedirs(case["cwd"])
    os.chdir(case["cwd"])
    sys.argv = [case["module"], *case["argv"]]
    out, err, code = io.StringIO(), io.StringIO(), 0
    if case["as_nobody"]:  # Hydra reads a copy of conf/ that nobody may read; the modules are imported already
        import swarm_ppo.core.cli
        checkout_conf, swarm_ppo.core.cli.CONFIG_DIR = swarm_ppo.core.cli.CONFIG_DIR, case["config_dir"]
        os.seteuid(65534)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            importlib.import_module(case["module"]).main()
    except SystemExit as exc:
        code = exc.code
    except BaseException:
        code, err = "traceback", io.StringIO(traceback.format_exc())
    finally:
        if case["as_nobody"]:
            os.seteuid(0)
            swarm_ppo.core.cli.CONFIG_DIR = checkout_conf
    results[case["id"]] = {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}
print(json.dumps(results))
"""
EVAL_SMOKE = ["experiment=exp1", "eval.num_maps=8", "logger.progress=false"]
# id: module, arguments ({run}: a trained smoke run, {maps}: its training maps as a data set file, {cwd}: the case's
# working directory, {ro}: a run directory only root may write), expected exit status, text on stderr (status 2)
CLI_CASES = {
    # item 2: typos with and without +
    "plus_typo": ("train", ["experiment=exp1", "+ppo.lerning_rate=1"], 2,
                  "unknown config key 'ppo.lerning_rate'; allowed here: total_episodes, num_envs"),
    "plus_unknown": ("train", ["experiment=exp1", "+foo=1"], 2, "unknown config key 'foo'; allowed here: data, env"),
    "force_add_typo": ("train", ["experiment=exp1", "++ppo.lerning_rate=1"], 2,
                       "unknown config key 'ppo.lerning_rate'"),
    "sweep_typo": ("train", ["-m", "experiment=exp1", "+ppo.lerning_rate=1,2"], 2,
                   "unknown config key 'ppo.lerning_rate'"),  # the form Hydra suggests after a typo in a sweep
    "typo": ("train", ["experiment=exp1", "ppo.learnin_rate=1"], 2, "unknown config key 'ppo.learnin_rate'"),
    "wrong_type": ("train", ["experiment=exp1", "ppo.epochs=many"], 2, "ppo.epochs"),
    "unknown_group_option": ("train", ["experiment=exp1", "model=wide"], 2, "choose one of doubled, paper"),
    "unknown_choice": ("train", ["experiment=exp1", "env.obstacles=wall"], 2, "choose one of pass, block"),
    "missing_resume": ("train", ["experiment=exp1", "resume=/nonexistent/run"], 2, "no such file"),
    # item 8: values that gave tracebacks
    "nan_learning_rate": ("train", ["experiment=exp1", "ppo.learning_rate=nan"], 2,
                          "ppo.learning_rate=nan must be a finite number"),
    "nan_clip": ("train", ["experiment=exp1", "ppo.clip_eps=nan"], 2, "ppo.clip_eps=nan must be a finite number"),
    "nan_reward": ("train", ["experiment=exp1", "env.reward_target=nan"], 2, "env.reward_target=nan must be a finite"),
    "infinite_reward": ("train", ["experiment=exp1", "env.reward_collision=-inf"], 2,
                        "env.reward_collision=-inf must be a finite number"),
    "negative_data_seed": ("train", ["experiment=exp1", "data.seed=-1"], 2, "data.seed=-1 must be in 0..4294967295"),
    "negative_eval_seed": ("evaluate", ["experiment=exp1", "eval.controller=corner", "eval.data_seed=-5"], 2,
                           "eval.data_seed=-5 must be in 0..4294967295"),
    "huge_seed": ("train", ["experiment=exp1", "seed=99999999999999999999"], 2,
                  "seed=99999999999999999999 must be in 0..4294967295"),
    "proc_run_dir": ("train", ["experiment=exp1", "hydra.run.dir=/proc/nope"], 2,
                     "output directory /proc/nope: cannot be created under /proc"),
    "read_only_resume": ("train", ["resume={ro}"], 2, "run directory {ro} is not writable (Permission denied)"),
    # item 9
    "too_many_obstacles": ("train", ["experiment=exp1", "data.max_obstacles=10000"], 2,
                           "data.max_obstacles=10000 does not fit data.size=[10, 10, 10]: at most 998 objects"),
    # item 4: a resume may change only what it allows
    "resume_other_value": ("train", ["resume={run}", "ppo.learning_rate=0.001"], 2,
                           "ppo.learning_rate: checkpoint 8e-05 vs run 0.001); a resume continues the run's saved "
                           "config and may change only ppo.total_episodes"),
    # item 3 and 11: generate never overwrites silently, and says when data.out is a directory
    "generate": ("generate", ["experiment=exp1", "data.num_maps=7", "data.out={cwd}/maps.npz",
                              "logger.progress=false", "hydra.run.dir={cwd}/h"], 0, None),
    "generate_into_directory": ("generate", ["experiment=exp1", "data.out=/tmp"], 2,
                                "data.out=/tmp is a directory; name the data set file to write, e.g. "
                                "data.out=/tmp/maps.npz"),
    "generate_over_a_data_set": ("generate", ["experiment=exp1", "data.out={maps}"], 2,
                                 "data.out={maps} exists; set data.overwrite=true to replace it"),
    "generate_bad_config": ("generate", ["experiment=exp1", "env.num_particles=28", "data.out={cwd}/x.npz"], 2,
                            "27 cells"),
    "generate_bad_planner": ("generate", ["experiment=exp1", "data.planner=bfs", "data.out={cwd}/x.npz"], 2,
                             "astar, dijkstra"),
    # item 1: held out means held out; the refusal comes after Hydra made the run directory, which is removed again
    "evaluate_training_maps": ("evaluate", [*EVAL_SMOKE, "eval.checkpoint={run}", "eval.maps={maps}"], 2,
                               "all 8 evaluation maps ({maps}) are training maps of the checkpoint; evaluate on "
                               "held-out maps"),
    "evaluate_training_seed": ("evaluate", [*EVAL_SMOKE, "eval.checkpoint={run}", "eval.data_seed=5"], 2,
                               "eval.data_seed=5 is the seed the checkpoint's training maps came from"),
    "evaluate_repro": ("evaluate", [*EVAL_SMOKE, "eval.checkpoint={run}", "eval.data_seed=123",
                                    "eval.out={cwd}/eval.json", "hydra.run.dir={cwd}/h"], 0, None),
    # issue 20: an output path that cannot be written (here under a file) is one line, not a traceback
    "curves_unwritable_out": ("curves", ["{run}", "--out", "{maps}/curves.png"], 2, "{maps}"),
    "aggregate_unwritable_out": ("aggregate", ["{run}", "--out-md", "{maps}/table.md"], 2, "{maps}"),
    "plot_unwritable_out": ("plot", ["--controller", "corner", "--experiment", "exp1", "--out", "{maps}/e.png"], 2,
                            "--out {maps}/e.png"),
    # issue 20: a view larger than any map can fill is one line, not minutes of building view tables
    "ego_radius_beyond_map": ("train", ["experiment=nav1", "env.ego_radius=50"], 2,
                              "env.ego_radius=50 exceeds what maps of size [10, 10, 10] can show: at most 9"),
    # found by the fuzzed-overrides test: a negative thread count was a RuntimeError traceback from torch
    "negative_torch_threads": ("train", ["experiment=exp1", "torch_threads=-1"], 2,
                               "torch_threads=-1 must be >= 0 (0: every core this process may use)"),
    # issue 20: training maps named for an evaluation are refused, not silently replaced by generated ones
    "evaluate_data_path": ("evaluate", [*EVAL_SMOKE, "eval.checkpoint={run}", "data.path={maps}"], 2,
                           "data.path={maps} names training maps, which evaluation never reads; evaluate on them "
                           "with eval.maps={maps}"),
    "evaluate_data_source": ("evaluate", [*EVAL_SMOKE, "eval.controller=corner", "data.source={cwd}"], 2,
                             "data.source={cwd} names training maps, which evaluation never reads"),
    "evaluate_allowed": ("evaluate", [*EVAL_SMOKE, "eval.checkpoint={run}", "eval.maps={maps}",
                                      "eval.allow_training_maps=true", "eval.report={cwd}/report.md",
                                      "eval.out={cwd}/eval.json", "hydra.run.dir={cwd}/h"], 0, None),
    # item 7: evaluation runs in their own tree; a Hydra group override (hydra/...) still works
    "evaluate_tree": ("evaluate", [*EVAL_SMOKE, "eval.controller=corner", "hydra/job_logging=disabled"], 0, None),
}


HYDRA_PACKAGE_CONFIGS = Path(__import__("hydra").__file__).parent / "conf"


def nobody_can_read(directory: Path) -> bool:
    """Whether the user nobody can list `directory` and read its files (checked in a forked child)."""
    pid = os.fork()
    if pid == 0:
        try:
            os.seteuid(NOBODY)
            def refuse(error):  # os.walk and rglob alone skip an unreadable directory silently
                raise error

            for root, _, files in os.walk(directory, onerror=refuse):
                for name in files:
                    Path(root, name).read_bytes()
            os._exit(0)
        except BaseException:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """Runs every CLI case in one interpreter; returns (results per id, paths)."""
    from swarm_ppo.maps.dataset import training_maps

    shared = Path(tempfile.mkdtemp(prefix="swarm_ppo_cli_"))  # enterable by nobody, unlike pytest's folders
    shared.chmod(0o755)
    config = ["experiment=exp1", *SMOKE, "logger.tensorboard=false", "data.seed=5"]
    paths = {"run": shared / "run", "maps": shared / "train.npz", "ro": shared / "ro_run"}
    train(compose_config(*config), paths["run"])
    dataset.save(training_maps(validate(compose_config(*config))), paths["maps"])
    shutil.copytree(paths["run"], paths["ro"])
    paths["ro"].chmod(0o555)
    shutil.copytree(CONFIG_DIR, shared / "conf")  # for the cases run as nobody, who may not enter the checkout
    base = tmp_path_factory.mktemp("cli")
    cases, paths["skipped"] = [], {}
    if os.geteuid() == 0 and not nobody_can_read(HYDRA_PACKAGE_CONFIGS):
        # as root the read-only directory is writable: only nobody can see the refusal, and Hydra reads its
        # package configs on every run (the modules, imported already, and conf/, copied, are no obstacle)
        paths["skipped"]["read_only_resume"] = (f"as root this case runs as nobody, who cannot read Hydra's package "
                                                f"configs in {HYDRA_PACKAGE_CONFIGS} (a private checkout or venv); "
                                                "test_a_read_only_run_directory_is_one_line_in_code_too checks the "
                                                "same refusal in-process")
    for case_id, (module, argv, _, _) in CLI_CASES.items():
        if case_id in paths["skipped"]:
            continue
        cwd = (shared if case_id == "read_only_resume" else base) / case_id
        cases.append({"id": case_id, "module": f"swarm_ppo.{module}", "cwd": str(cwd),
                      "argv": [a.format(cwd=cwd, **paths) for a in argv],
                      "as_nobody": case_id == "read_only_resume" and os.geteuid() == 0,
                      "config_dir": str(shared / "conf")})
        paths[case_id] = cwd
    (base / "cases.json").write_text(json.dumps(cases))
    r = subprocess.run([sys.executable, "-c", DRIVER, str(base / "cases.json")], capture_output=True, text=True,
                       timeout=600, cwd=base)
    assert r.returncode == 0, r.stderr[-3000:]
    yield json.loads(r.stdout.splitlines()[-1]), paths
    paths["ro"].chmod(0o755)
    shutil.rmtree(shared)


@pytest.mark.parametrize("case_id", CLI_CASES)
def test_cli_case(cli, case_id):
    results, paths = cli
    if case_id in paths["skipped"]:
        pytest.skip(paths["skipped"][case_id])
    _, _, code, needle = CLI_CASES[case_id]
    result, cwd = results[case_id], paths[case_id]
    assert result["code"] == code, result["stderr"][-3000:]
    if code == 2:
        needle = needle.format(cwd=cwd, **{k: v for k, v in paths.items() if k in ("run", "maps", "ro")})
        assert result["stderr"].startswith("error: ") and needle in result["stderr"], result["stderr"]
        assert len(result["stderr"].strip().splitlines()) == 1, result["stderr"]
        assert not list(cwd.iterdir()), list(cwd.rglob("*"))  # nothing left behind, no run directory either


def test_cli_successes_write_where_they_say(cli):
    results, paths = cli
    # generate wrote its data set; the refused overwrite left the training maps as they were
    assert dataset.load(paths["generate"] / "maps.npz").num_maps == 7
    assert dataset.load(paths["maps"]).meta["seed"] == 5
    # evaluation on generated held-out maps records their seed (data.path is refused: evaluate_data_path)
    strict = {"parse_constant": lambda name: pytest.fail(f"non-strict JSON constant {name}")}
    repro = json.loads((paths["evaluate_repro"] / "eval.json").read_text(), **strict)
    assert repro["data_seed"] == 123 and repro["maps"]["source"] == "generated" and repro["maps"]["seed"] == 123
    assert repro["held_out"]["checked"] and repro["held_out"]["held_out"]
    trained = checkpoint.load(paths["run"])["data_fingerprint"]
    assert repro["training_data"]["sha256"] == trained["sha256"] == dataset.fingerprint(dataset.load(paths["maps"]))[
        "sha256"]
    assert "held out: " in results["evaluate_repro"]["stdout"]
    # allowed on the training maps: said in eval.json, on the terminal and in the report
    allowed = json.loads((paths["evaluate_allowed"] / "eval.json").read_text(), **strict)
    assert allowed["data_seed"] is None and allowed["maps"]["source"] == "file"
    assert allowed["maps"]["path"] == str(paths["maps"])
    assert allowed["maps"]["file_sha256"] == hashlib.sha256(paths["maps"].read_bytes()).hexdigest()
    assert allowed["held_out"] == {"checked": True, "held_out": False, "maps_in_training": 8,
                                   "allowed_training_maps": True, "reason": allowed["held_out"]["reason"]}
    assert "WARNING: not held-out maps" in results["evaluate_allowed"]["stdout"]
    assert (paths["evaluate_allowed"] / "report.md").read_text().startswith("**WARNING: not held-out maps")
    # evaluation runs have their own tree, apart from training runs
    found = list((paths["evaluate_tree"] / "outputs").rglob("eval.json"))
    assert len(found) == 1 and found[0].relative_to(paths["evaluate_tree"]).parts[:4] == ("outputs", "exp1", "eval",
                                                                                           "corner")


def test_trajectories_notebook_finds_the_newest_run_or_says_how_to_make_one(tmp_path):
    import nbformat

    notebook = Path(__file__).resolve().parent.parent / "notebooks" / "trajectories.ipynb"
    cell = nbformat.read(notebook, as_version=4).cells[1].source
    namespace: dict = {}
    exec(cell[:cell.index("\nRUN_DIR = ")], namespace)  # the imports and newest_run, not the default itself
    with pytest.raises(FileNotFoundError, match="no training run with a checkpoint under .*python -m swarm_ppo.train"):
        namespace["newest_run"](str(tmp_path))
    for name, age in (("old", 100), ("new", 0), ("broken", -100)):
        run = tmp_path / name
        (run / "checkpoints").mkdir(parents=True)
        if name != "broken":  # no checkpoint: not a run to show
            (run / "checkpoints" / "latest.pt").write_bytes(b"")
            os.utime(run / "checkpoints" / "latest.pt", (time.time() - age, time.time() - age))
    assert namespace["newest_run"](str(tmp_path)) == str(tmp_path / "new")
