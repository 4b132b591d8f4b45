"""compute.precision=auto: bf16 exactly where the CPU has bf16 instructions, fp32 elsewhere, and a warning for an
explicit bf16 that the hardware would only emulate."""

import logging
import platform
from pathlib import Path

import pytest
import torch

from swarm_ppo.core.config import ComputeConfig, ModelConfig
from swarm_ppo.learn import precision, train
from swarm_ppo.learn.model import ActorCritic


@pytest.mark.skipif(platform.machine() != "x86_64" or not Path("/proc/cpuinfo").is_file(),
                    reason="the reference reads the x86 flags of Linux's /proc/cpuinfo")
def test_native_bf16_on_the_cpu_is_what_the_kernel_reports():
    flags = next(line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")).split()
    assert precision.native_bf16("cpu") == ("avx512_bf16" in flags or "amx_bf16" in flags)
    assert precision.resolved("auto", "cpu") == ("bf16" if precision.native_bf16("cpu") else "fp32")
    assert (precision.resolved("fp32", "cpu"), precision.resolved("bf16", "cpu")) == ("fp32", "bf16")


@pytest.mark.parametrize("native", [False, True])
def test_auto_computes_bit_for_bit_as_the_precision_it_resolves_to(monkeypatch, native):
    monkeypatch.setattr(precision, "native_bf16", lambda device_type: native)
    torch.manual_seed(0)
    nets = {p: ActorCritic(ModelConfig(feature_dim=64, head_dim=32), 1, (12, 12, 12), 12,
                           compute=ComputeConfig(precision=p)) for p in ("fp32", "bf16", "auto")}
    for net in nets.values():
        net.load_state_dict(nets["fp32"].state_dict())
    obs = torch.randint(0, 5, (16, 1, 12, 12, 12), dtype=torch.uint8)
    logits = {p: net(obs)[0] for p, net in nets.items()}
    assert not torch.equal(logits["bf16"], logits["fp32"])  # the two precisions are distinguishable here
    assert torch.equal(logits["auto"], logits["bf16" if native else "fp32"])


@pytest.mark.parametrize(("asked", "native", "warned"), [("bf16", False, True), ("bf16", True, False),
                                                         ("auto", False, False), ("fp32", False, False)])
def test_training_warns_of_bf16_that_the_hardware_would_emulate(monkeypatch, caplog, asked, native, warned):
    monkeypatch.setattr(precision, "native_bf16", lambda device_type: native)
    with caplog.at_level(logging.INFO, logger=train.log.name):
        train._log_precision(asked, "cpu")
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert bool(warnings) == warned
    if warned:
        assert warnings[0].startswith("compute.precision=bf16 on a cpu without bf16 instructions")
    info = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert info == [f"precision: {'bf16' if asked == 'bf16' or native else 'fp32'}"
                    + (" (compute.precision=auto)" if asked == "auto" else "")]
