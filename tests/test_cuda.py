"""device=cuda against device=cpu (issue 14): the env steps bit-identically, one PPO update agrees within a
stated tolerance, a short fixed-seed run learns, evaluation and the oracle agree, checkpoints cross devices.

Every test here is marked `cuda` and skipped where torch sees no GPU; `pytest -m cuda` runs them alone
(experiments/gpu_check.sh does, on the device machine). The CPU run is the reference each CUDA result is
checked against. Floating-point comparisons run with TF32 off (the `exact_fp32` fixture): cuDNN's default
lets Conv3d round its inputs to 10-bit mantissas, which is a different function, not a device difference.
"""

import dataclasses

import pytest
import torch

from swarm_ppo.control.baselines import CornerController
from swarm_ppo.core.config import validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.evaluate import evaluate
from swarm_ppo.learn import checkpoint
from swarm_ppo.learn.train import Rollout, Trainer, train
from swarm_ppo.maps.dataset import training_maps
from tests.learning import compose_config, random_policy_reached_rate, read_metrics
from tests.test_train import SMOKE

pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (torch sees none)")]
QUIET = ["logger.progress=false", "logger.tensorboard=false"]


@pytest.fixture
def exact_fp32():
    """Full-precision fp32 convolutions and matrix products for the test's duration."""
    saved = torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32
    torch.backends.cudnn.allow_tf32 = torch.backends.cuda.matmul.allow_tf32 = False
    yield
    torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32 = saved


def assert_identical(cpu: torch.Tensor, cuda: torch.Tensor, what: str) -> None:
    assert cuda.device.type == "cuda", what
    assert cuda.dtype == cpu.dtype and cuda.shape == cpu.shape, (what, cuda.dtype, cpu.dtype, cuda.shape, cpu.shape)
    assert torch.equal(cuda.cpu(), cpu), what


def assert_same_observations(cpu: torch.Tensor, cuda: torch.Tensor, what: str, ego: bool) -> None:
    """Bit-identical, except one channel of the ego views: D(p) / max_steps (env.py `_ego_views`) divides by a
    Python number, which CUDA computes as a product with its reciprocal (PyTorch's div_true_kernel_cuda), CPU
    as a division, so it may differ by one float32 ulp; every other value of every view must be identical."""
    if not ego:
        return assert_identical(cpu, cuda, what)
    assert_identical(cpu[:, :, :4], cuda[:, :, :4], what)
    assert cuda.dtype == cpu.dtype == torch.float32
    torch.testing.assert_close(cuda[:, :, 4].cpu(), cpu[:, :, 4], rtol=2**-23, atol=0, msg=what)


# ---------------------------------------------------------------- the batched env
@pytest.mark.parametrize("obs", ["paper", "channels", "ego"])
@pytest.mark.parametrize("obstacles", ["pass", "block"])
def test_env_on_cuda_steps_bit_identically_to_cpu(obs, obstacles):
    # Start sets from the data set: env.starts=random draws from a per-device generator (CUDA's Philox
    # stream is not CPU's Mersenne Twister), so only the stepping itself can be identical.
    config = validate(compose_config("experiment=exp1", f"env.obs={obs}", f"env.obstacles={obstacles}",
                                     "env.starts=dataset", "env.max_steps=25", "data.num_maps=24"))
    maps = training_maps(config)
    b = 16
    cpu, cuda = (SwarmEnv(config.env, maps, num_envs=b, device=d, seed=0) for d in ("cpu", "cuda"))
    ego = obs == "ego"
    assert_same_observations(cpu.reset(), cuda.reset(), "first observation", ego)
    corner, g = CornerController(), torch.Generator().manual_seed(0)
    pushed = torch.arange(b) % 2 == 0  # half the envs push to the corner, so that episodes also terminate
    seen = {"terminated": 0, "truncated": 0}
    for t in range(80):  # > 3 episodes of 25 steps: resets onto later maps and the data-set cursor wrap-around
        actions = torch.where(pushed, corner(cpu, None), torch.randint(0, cpu.num_actions, (b,), generator=g))
        want = cpu.step(actions)
        got = cuda.step(actions.to("cuda"))
        assert_same_observations(want[0], got[0], f"step {t}: obs", ego)
        assert_same_observations(want[4].final_obs, got[4].final_obs, f"step {t}: info.final_obs", ego)
        for name, w, x in zip(("reward", "terminated", "truncated"), want[1:4], got[1:4], strict=True):
            assert_identical(w, x, f"step {t}: {name}")
        for field in (f.name for f in dataclasses.fields(want[4]) if f.name != "final_obs"):
            assert_identical(getattr(want[4], field), getattr(got[4], field), f"step {t}: info.{field}")
        for name in ("positions", "delivered", "map_index", "steps", "episode_id"):
            assert_identical(getattr(cpu, name), getattr(cuda, name), f"step {t}: env.{name}")
        assert (cuda.next_map, cuda.episodes_started) == (cpu.next_map, cpu.episodes_started)
        seen["terminated"] += int(want[2].sum())
        seen["truncated"] += int(want[3].sum())
    assert seen["terminated"] > 0 and seen["truncated"] > 0, seen  # both ends of an episode were compared


# ---------------------------------------------------------------- one PPO update
# One minibatch per epoch: the update's only random draw, the minibatch order (torch.randperm on the
# device's generator), then only permutes sums, so CPU and CUDA take the same step up to float rounding.
UPDATE = ["experiment=exp1", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=1", "ppo.minibatches=1",
          "data.num_maps=16", "compute.rollout_storage=obs", *QUIET]
# Adam's first step moves each weight by about lr = 8e-5; 1e-6 is 1/80 of that, and some 100 float32 ulps of
# a weight of size 0.1. Reduction order (cuDNN's convolution algorithms, the loss means) stays far below it.
UPDATE_ATOL = 1e-6


def test_one_ppo_update_on_cuda_matches_cpu(tmp_path, exact_fp32):
    cpu = Trainer(validate(compose_config(*UPDATE)), tmp_path / "cpu")
    cpu.collect()
    cuda = Trainer(validate(compose_config(*UPDATE, "device=cuda")), tmp_path / "cuda")
    cuda.model.load_state_dict(cpu.model.state_dict())  # the same weights, the same rollout
    for field in dataclasses.fields(Rollout):
        value = getattr(cpu.rollout, field.name)
        setattr(cuda.rollout, field.name, None if value is None else value.to("cuda"))
    cuda.obs = cpu.obs.to("cuda")
    before = {name: w.detach().clone() for name, w in cpu.model.named_parameters()}
    stats_cpu, stats_cuda = cpu.update(), cuda.update()
    moved = 0.0
    for (name, w_cpu), (_, w_cuda) in zip(cpu.model.named_parameters(), cuda.model.named_parameters(), strict=True):
        assert w_cuda.device.type == "cuda"
        torch.testing.assert_close(w_cuda.detach().cpu(), w_cpu.detach(), rtol=0, atol=UPDATE_ATOL, msg=name)
        moved = max(moved, (w_cpu.detach() - before[name]).abs().max().item())
    assert moved > 10 * UPDATE_ATOL, moved  # the update did move the weights: the tolerance is not the whole step
    for key in ("loss_total", "loss_policy", "loss_value", "loss_entropy"):
        assert stats_cuda[key] == pytest.approx(stats_cpu[key], rel=1e-4, abs=1e-7), key


# ---------------------------------------------------------------- learning (tests/test_train.py's criterion)
def test_short_exp1_run_learns_on_cuda(tmp_path):
    cfg = compose_config("experiment=exp1", "ppo.total_episodes=2000", "device=cuda", *QUIET)
    train(cfg, tmp_path)
    learned = sum(m["reached_all_rate"] for m in read_metrics(tmp_path)[-3:]) / 3
    random_rate = random_policy_reached_rate(validate(compose_config("experiment=exp1")))
    assert random_rate < 0.1
    assert learned >= 0.8 and learned > random_rate + 0.7, (learned, random_rate)


# ---------------------------------------------------------------- evaluation and the oracle
@pytest.mark.parametrize("controller", ["oracle", "checkpoint", "checkpoint_shield", "descend_shield"])
def test_evaluation_on_cuda_matches_cpu(controller, tmp_path, exact_fp32):
    controller, _, shield = controller.partition("_")  # *_shield: under eval.shield
    extra = ["eval.oracle_budget=20000"] if controller == "oracle" else []
    if controller == "checkpoint":  # a CPU-trained policy, so this also loads a checkpoint CPU -> CUDA
        train(compose_config("experiment=exp1", *SMOKE, *QUIET), tmp_path / "run")
        extra = [f"eval.checkpoint={tmp_path / 'run'}", "eval.greedy=true"]  # argmax: no sampling generator
    if shield:
        extra.append("eval.shield=true")
    results = {device: evaluate(compose_config("experiment=exp1", f"eval.controller={controller}",
                                               "eval.num_maps=24", "eval.num_envs=8", f"device={device}", *extra),
                                tmp_path / device)
               for device in ("cpu", "cuda")}
    rows_cpu, rows_cuda = results["cpu"]["rows"], results["cuda"]["rows"]
    assert len(rows_cpu) == len(rows_cuda) == 1
    assert rows_cuda[0]["episodes"] == rows_cpu[0]["episodes"]  # every episode: reached, collisions, steps, return
    assert rows_cuda[0]["summary"] == rows_cpu[0]["summary"]
    if controller == "oracle":
        assert sum(rows_cpu[0]["episodes"]["reached_all"]) > 0  # the plans were replayed, not just the corner push


# ---------------------------------------------------------------- checkpoints across devices
def test_policy_checkpoints_load_on_the_other_device(tmp_path, exact_fp32):
    reader = validate(compose_config("experiment=exp1", "data.num_maps=16"))  # the run that feeds the policy
    config = dataclasses.asdict(reader)
    obs = SwarmEnv(reader.env, training_maps(reader), num_envs=16).reset()  # (16, 1, 10, 10, 10) on the CPU
    for trained, other in (("cpu", "cuda"), ("cuda", "cpu")):
        run = tmp_path / trained
        train(compose_config("experiment=exp1", *SMOKE, *QUIET, f"device={trained}"), run)
        saved = checkpoint.load(run)["model"]  # checkpoint.load maps every tensor to the CPU
        here = checkpoint.load_policy(run, config, trained)
        there = checkpoint.load_policy(run, config, other)
        assert {w.device.type for w in there.parameters()} == {other}
        for name, w in there.state_dict().items():
            assert torch.equal(w.cpu(), saved[name]), (trained, name)
        with torch.no_grad():
            (logits_here, values_here), (logits_there, values_there) = here(obs.to(trained)), there(obs.to(other))
        torch.testing.assert_close(logits_there.cpu(), logits_here.cpu(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(values_there.cpu(), values_here.cpu(), rtol=1e-5, atol=1e-6)


# Known to fail (strict: a fix turns this into an XPASS failure, the cue to drop the mark): the checkpoint
# keeps the env generator's state and the CUDA generator's state of the device it was written on, and
# Trainer.load_state_dict hands them to the other device's generators, which refuse their size.
@pytest.mark.xfail(strict=True, raises=RuntimeError,
                   reason="Trainer.load_state_dict sets env_rng/cuda_rng of one device on the other's generators")
@pytest.mark.parametrize("saved_on, resumed_on", [("cuda", "cpu"), ("cpu", "cuda")])
def test_a_run_resumes_on_the_other_device(saved_on, resumed_on, tmp_path):
    common = ["experiment=exp1", *SMOKE, *QUIET]
    first = train(compose_config(*common, f"device={saved_on}"), tmp_path)
    before = read_metrics(tmp_path)
    resumed = train(compose_config(*common, f"device={resumed_on}", "ppo.total_episodes=48", f"resume={tmp_path}"))
    assert resumed["episodes"] >= 48 > first["episodes"]
    after = read_metrics(tmp_path)
    assert after[:len(before)] == before and len(after) > len(before)
