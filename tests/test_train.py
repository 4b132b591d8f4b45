"""Trainer: every experiment config trains under a smoke preset, learning beats random, exact resume,
and bad configs fail with one line."""

import dataclasses
import re
import shutil
from pathlib import Path

import pytest
import torch

from swarm_ppo.core.cli import CONFIG_DIR
from swarm_ppo.core.config import ConfigError, validate
from swarm_ppo.learn import checkpoint
from swarm_ppo.learn.train import Trainer, train
from tests.learning import compose_config, exp1_outcome, exp2_outcome, read_metrics

EXPERIMENTS = sorted(p.stem for p in Path(CONFIG_DIR, "experiment").glob("*.yaml"))
# A few hundred env steps: short episodes so that 20^3 maps (slow convolutions on CPU) stay quick too.
SMOKE = ["ppo.total_episodes=16", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=1", "ppo.minibatches=2",
         "env.max_steps=10", "data.num_maps=16", "logger.progress=false", "logger.log_every_episodes=8"]


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_trains_a_smoke_run(experiment, tmp_path):
    summary = train(compose_config(f"experiment={experiment}", *SMOKE), tmp_path)
    assert summary["episodes"] >= 16 and summary["env_steps"] >= 256
    metrics = read_metrics(tmp_path)
    assert len(metrics) >= 2 and all(0 <= m["reached_all_rate"] <= 1 for m in metrics)
    assert (tmp_path / "checkpoints" / "latest.pt").is_file() and (tmp_path / "config.yaml").is_file()
    assert any((tmp_path / "tensorboard").iterdir()) and (tmp_path / "tensorboard" / "hparams").is_dir()


def test_paper_settings_compose():
    c1 = validate(compose_config("experiment=exp1"))
    assert (c1.data.size, c1.data.max_obstacles, c1.data.max_obstacle_size) == ([10] * 3, 8, 3)
    assert (c1.env.num_particles, c1.env.start_box, c1.env.max_steps) == (2, 2, 50)
    assert (c1.ppo.total_episodes, c1.ppo.entropy_coef, c1.model.feature_dim) == (30000, 0.002, 32)
    assert (c1.ppo.gamma, c1.ppo.learning_rate, c1.ppo.clip_eps, c1.ppo.value_coef) == (0.99, 8e-5, 0.2, 0.5)
    c2 = validate(compose_config("experiment=exp2"))
    assert (c2.data.size, c2.data.max_obstacles, c2.data.max_obstacle_size) == ([20] * 3, 15, 4)
    assert (c2.env.num_particles, c2.env.max_steps, c2.ppo.total_episodes) == (3, 100, 160000)
    assert (c2.ppo.entropy_coef, c2.model.feature_dim, c2.model.head_dim) == (0.0008, 64, 32)
    c3 = validate(compose_config("experiment=exp3_p10_10"))
    assert (c3.env.num_particles, c3.env.start_box, c3.data.size) == (10, 3, [10] * 3)


# The fixed-seed learning regression test: the paper's fp32, the compute=fast preset, and each speed lever
# alone (docs/performance.md). The preset and the single levers run under `make test-slow` (the preset left the
# fast suite when the suite reached 10 min on 2 AMD cores, docs/reliability.md); the fast suite checks each lever
# against fp32 directly (test_model.py, test_windows.py; microbatches and state storage below). The bound's margin
# over seeds and perturbed rounding is measured in docs/reliability.md ("Learning tests on other machines").
@pytest.mark.parametrize("lever", ["compute.precision=fp32",
                                   *(pytest.param(lever, marks=pytest.mark.slow) for lever in
                                     ("compute=fast", "compute.precision=bf16", "compute.channels_last=true",
                                      "compute.microbatch_size=256"))])
def test_short_exp1_run_learns(tmp_path, lever):
    outcome = exp1_outcome(tmp_path, lever)
    assert outcome["random"] < 0.1
    assert outcome["reached"] >= 0.8 and outcome["reached"] > outcome["random"] + 0.7, outcome


@pytest.mark.slow
def test_short_exp2_run_learns_with_particle_windows(tmp_path):
    """exp2 (20^3, 3 particles) under compute=fast, whose windows apply at 20^3 (10^3 runs densely): 2,000 of its
    160,000 episodes (about 3 minutes) already reach t with every particle."""
    outcome = exp2_outcome(tmp_path)
    assert outcome["random"] < 0.1
    assert outcome["reached"] >= 0.8 and outcome["reached"] > outcome["random"] + 0.7, outcome


@pytest.mark.parametrize("obs_mode", ["paper", "channels"])
def test_state_storage_rerenders_exactly_the_observations_obs_storage_holds(obs_mode, tmp_path):
    # Short episodes, so that many environments reset inside the rollout.
    common = ["experiment=exp1", "ppo.num_envs=8", "ppo.rollout_steps=16", "env.max_steps=5", "data.num_maps=16",
              f"env.obs={obs_mode}"]
    trainers = {}
    for storage in ("obs", "state"):  # one after the other: each Trainer seeds the global generator
        trainers[storage] = Trainer(validate(compose_config(*common, f"compute.rollout_storage={storage}")),
                                    tmp_path / storage)
        trainers[storage].collect()
    held, state = trainers["obs"].rollout, trainers["state"].rollout
    assert state.obs is None and held.positions is None  # each holds only its own form
    everything = torch.arange(8 * 16)
    assert torch.equal(state.observations(everything, trainers["state"].env), held.obs.flatten(0, 1))
    # the sample order matters too: a shuffled minibatch picks the same rows
    mb = torch.randperm(8 * 16)[:32]
    assert torch.equal(state.observations(mb, trainers["state"].env), held.obs.flatten(0, 1)[mb])


def test_state_storage_trains_to_identical_metrics(tmp_path):
    common = ["experiment=exp1", *SMOKE, "ppo.total_episodes=40", "logger.tensorboard=false"]
    for storage in ("obs", "state"):
        train(compose_config(*common, f"compute.rollout_storage={storage}"), tmp_path / storage)
    assert read_metrics(tmp_path / "obs") == read_metrics(tmp_path / "state")
    assert len(read_metrics(tmp_path / "obs")) >= 4


def test_microbatches_give_the_minibatch_update(tmp_path):
    # 7 does not divide the minibatch of 64: the last microbatch is shorter and must weigh less
    common = ["experiment=exp1", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=2", "ppo.minibatches=2",
              "data.num_maps=16"]
    results = []
    for micro in (0, 7):
        trainer = Trainer(validate(compose_config(*common, f"compute.microbatch_size={micro}")),
                          tmp_path / str(micro))
        trainer.collect()
        stats = trainer.update()
        results.append((stats, [w.detach().clone() for w in trainer.model.parameters()]))
    (whole_stats, whole), (micro_stats, micro) = results
    for a, b in zip(whole, micro, strict=True):
        assert torch.allclose(a, b, atol=1e-6, rtol=1e-5)
    assert not all(torch.equal(a, b) for a, b in zip(whole, micro, strict=True))  # float rounding differs: it ran
    for key in ("loss_total", "loss_policy", "loss_value", "loss_entropy", "approx_kl", "clip_fraction"):
        assert micro_stats[key] == pytest.approx(whole_stats[key], rel=1e-4, abs=1e-6), key


@pytest.mark.parametrize("lever", [[], ["ppo.shield=true"]])
def test_resume_gives_the_same_metrics(tmp_path, lever):
    common = ["experiment=exp1", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=2", "ppo.minibatches=2",
              "env.max_steps=12", "data.num_maps=16", "logger.progress=false", "logger.log_every_episodes=5",
              "logger.tensorboard=false", "logger.checkpoint_every_iterations=2", *lever]
    train(compose_config(*common, "ppo.total_episodes=60"), tmp_path / "whole")
    first = train(compose_config(*common, "ppo.total_episodes=25"), tmp_path / "split")
    assert 0 < first["episodes"] < 60
    # a later checkpoint left behind must not matter: resume from an earlier one, rewriting what followed
    train(compose_config(*common, "ppo.total_episodes=60", f"resume={tmp_path / 'split'}"))
    whole, split = read_metrics(tmp_path / "whole"), read_metrics(tmp_path / "split")
    assert len(whole) >= 10
    assert split == whole
    early = sorted((tmp_path / "split" / "checkpoints").glob("iter*.pt"))[0]
    train(compose_config(*common, "ppo.total_episodes=60", f"resume={early}"))
    assert read_metrics(tmp_path / "split") == whole
    # a resume may switch the rollout storage: it renders the same observations, so nothing changes
    train(compose_config(*common, "ppo.total_episodes=60", "compute.rollout_storage=state", f"resume={early}"))
    assert read_metrics(tmp_path / "split") == whole


# Every compute.* key and a value other than its default (ComputeConfig), and an algorithm key of each group.
COMPUTE_CHANGES = ["compute.precision=bf16", "compute.channels_last=true", "compute.inference_chunk=4",
                   "compute.microbatch_size=7", "compute.rollout_storage=state", "compute.particle_windows=true"]
ALGORITHM_CHANGES = ["ppo.learning_rate=0.001", "model.feature_dim=16", "env.reward_collision=-1.0",
                     "data.max_obstacles=5"]


def test_a_resume_may_change_every_compute_key_but_no_algorithm_key(tmp_path):
    from swarm_ppo.core.config import ComputeConfig
    from swarm_ppo.learn.train import resumed_config

    assert sorted(c.split("=")[0] for c in COMPUTE_CHANGES) == sorted(
        f"compute.{f}" for f in ComputeConfig.__dataclass_fields__)  # the list covers every key
    common = ["experiment=exp1", *SMOKE, "logger.tensorboard=false"]
    train(compose_config(*common), tmp_path)
    path = checkpoint.resolve(tmp_path)
    state = checkpoint.load(path)
    for override in COMPUTE_CHANGES:  # alone, as given on the command line with resume=RUN
        key, value = override.split("=")
        resumed = resumed_config(validate(compose_config(*common, override)), state, path, [override])
        assert str(getattr(resumed.compute, key.split(".")[1])).lower() == value
        assert dataclasses.replace(resumed, compute=ComputeConfig()) == \
            dataclasses.replace(validate(compose_config(*common)), resume=None)  # nothing else moved
    resumed = resumed_config(validate(compose_config(*common, "compute=fast")), state, path, ["compute=fast"])
    assert resumed.compute == validate(compose_config("compute=fast")).compute  # a compute preset too
    for override in ALGORITHM_CHANGES:
        with pytest.raises(checkpoint.CheckpointError, match=re.escape(override.split("=")[0] + ": checkpoint")):
            resumed_config(validate(compose_config(*common, override)), state, path, [override])


def test_evaluation_chooses_how_a_checkpoint_computes(tmp_path):
    train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), tmp_path)
    config = dataclasses.asdict(validate(compose_config("experiment=exp1", "compute.precision=bf16",
                                                        "compute.channels_last=true", "compute.inference_chunk=4")))
    model = checkpoint.load_policy(tmp_path, config)
    assert (model.precision, model.inference_chunk) == ("bf16", 4)
    assert model.features[0].weight.is_contiguous(memory_format=torch.channels_last_3d)
    del config["compute"]  # a config from before these keys: the defaults
    model = checkpoint.load_policy(tmp_path, config)
    assert (model.precision, model.inference_chunk) == ("fp32", 0)
    trained = checkpoint.load(tmp_path)["model"]  # the weights are the trained ones either way
    assert all(torch.equal(w, trained[name]) for name, w in model.state_dict().items())


def test_checkpoint_from_other_config_is_refused(tmp_path):
    train(compose_config("experiment=exp1", *SMOKE), tmp_path)
    with pytest.raises(checkpoint.CheckpointError, match="model.feature_dim: checkpoint 32 vs run 64"):
        train(compose_config("experiment=exp1", *SMOKE, "model=doubled", f"resume={tmp_path}"))
    (tmp_path / "bad.pt").write_bytes((tmp_path / "checkpoints" / "latest.pt").read_bytes()[:1000])
    with pytest.raises(checkpoint.CheckpointError, match="checksum mismatch"):
        checkpoint.load(tmp_path / "bad.pt")


@pytest.mark.parametrize("override, needle", [
    ("model.kernel_size=6", "model.kernel_size=6 does not fit"),
    ("env.num_particles=28", "exceeds the 27 cells"),
    ("data.min_obstacle_size=4", "data.min_obstacle_size=4 must be <= data.max_obstacle_size=3"),
    ("ppo.minibatches=7", "ppo.minibatches=7 must divide"),
    ("ppo.critic_warmup_iterations=-1", "ppo.critic_warmup_iterations=-1 must be >= 0"),
    ("ppo.stack_descend=true", "ppo.stack_descend=true hands stacks to the descent of the field the ego views show: it "
                               "needs env.obs=ego (got env.obs=paper)"),
])
def test_incompatible_values_are_rejected(override, needle):
    with pytest.raises(ConfigError, match=re.escape(needle)):
        validate(compose_config("experiment=exp1", override))


def test_a_checkpoint_without_env_state_is_refused_for_resume_in_one_line(tmp_path):
    """An exported policy (or a checkpoint from before SwarmEnv held its own state) placed in a run's
    checkpoints/ can be evaluated, but a resume names the file and why instead of failing on a missing key."""
    run = tmp_path / "run"
    train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), run)
    checkpoint.export_policy(run, run / "checkpoints" / "policy.pt")
    with pytest.raises(checkpoint.CheckpointError, match=r"policy\.pt: holds no environment state .* not resumed"):
        train(compose_config("experiment=exp1", *SMOKE, f"resume={run / 'checkpoints' / 'policy.pt'}"))


def test_a_checkpoint_from_before_the_fine_tune_keys_left_resumes_the_same_run(tmp_path):
    """A training checkpoint written before ppo.init_kl_coef, ppo.clip_value_loss and imitate.expert left the code
    holds them at their off values, and an "initial_model" entry (None): it resumes exactly as today's checkpoint
    of the same run does. One that used a key is refused."""
    common = ["experiment=exp1", *SMOKE, "logger.tensorboard=false"]
    train(compose_config(*common), tmp_path / "new")
    shutil.copytree(tmp_path / "new", tmp_path / "old")
    state = {k: v for k, v in checkpoint.load(tmp_path / "new").items() if k not in ("format", "version")}
    state["config"]["ppo"].update(init_kl_coef=0.0, clip_value_loss=False)
    state["config"]["imitate"]["expert"] = "oracle"
    state["initial_model"] = None
    checkpoint.save(state, tmp_path / "old" / "checkpoints" / checkpoint.LATEST)
    for run in ("new", "old"):
        train(compose_config(*common, "ppo.total_episodes=32", f"resume={tmp_path / run}"))
    assert read_metrics(tmp_path / "old") == read_metrics(tmp_path / "new")
    assert read_metrics(tmp_path / "new")[-1]["episodes"] >= 32
    state["config"]["ppo"]["init_kl_coef"] = 0.5
    checkpoint.save(state, tmp_path / "kl.pt")
    with pytest.raises(checkpoint.CheckpointError,
                       match=rf"trained with ppo.init_kl_coef=0.5, .*git checkout {checkpoint.REMOVED_AT}"):
        train(compose_config(*common, f"resume={tmp_path / 'kl.pt'}"))


def test_training_under_the_shield_acts_safely_and_updates_the_distribution_that_acted(tmp_path):
    """ppo.shield: every action of the rollout is one the shield allowed (and some steps had an unsafe one to
    avoid); the update scores the actions under the same masks, so its one minibatch, taken before any optimiser
    step, sees ratio 1 (unmasked, the unsafe actions' share would lower every new log-probability)."""
    cfg = validate(compose_config("experiment=nav1", "ppo.shield=true", "ppo.num_envs=8", "ppo.rollout_steps=16",
                                  "ppo.epochs=1", "ppo.minibatches=1", "data.num_maps=16", "logger.tensorboard=false"))
    trainer = Trainer(cfg, tmp_path)
    trainer.collect()
    ro = trainer.rollout
    assert ro.safe.gather(2, ro.actions[..., None]).all()
    assert (~ro.safe).any()
    stats = trainer.update()
    assert abs(stats["approx_kl"]) < 1e-6 and stats["clip_fraction"] == 0.0, stats


def test_training_with_the_stack_hand_off_trains_the_actor_only_where_the_swarm_is_spread(tmp_path):
    """ppo.stack_descend: with one particle the swarm is always a stack, so every step of the rollout may take one
    action only; on the first step it is one of lowest Bellman value (collisions priced as in D, plus D after the move,
    over all moves), and the update leaves the actor head exactly as it was: those steps carry no gradient to it.
    With two particles the spread steps keep the policy's choice among all moves."""
    def trainer_for(particles):
        cfg = validate(compose_config("experiment=nav1", "ppo.stack_descend=true", f"env.num_particles={particles}",
                                      "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=1", "ppo.minibatches=1",
                                      "data.num_maps=16", "logger.tensorboard=false"))
        return Trainer(cfg, tmp_path / str(particles))

    trainer = trainer_for(1)
    env = trainer.env
    positions, maps = env.positions.clone(), env.map_index.clone()  # the first step's state: collect moves on
    dest, hit = env.successors(positions[:, :, None, :], maps, env.moves)  # (B, 1, A, 3), (B, 1, A)
    value = env.cost_at(dest[:, 0]) + env.cfg.potential_collision_cost * hit[:, 0]  # (B, A)
    trainer.collect()
    ro = trainer.rollout
    assert (ro.safe.sum(2) == 1).all() and ro.safe.gather(2, ro.actions[..., None]).all()
    assert torch.equal(value.gather(1, ro.actions[0][:, None])[:, 0], value.min(1).values)
    actor = [param.clone() for param in trainer.model.actor.parameters()]
    trainer.update()
    assert all(torch.equal(a, b) for a, b in zip(actor, trainer.model.actor.parameters(), strict=True))

    spread = trainer_for(2)
    spread.collect()
    assert (spread.rollout.safe.sum(2) > 1).any()  # spread steps: the policy's own choice among all moves
