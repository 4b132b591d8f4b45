"""The network of Figure 1: shapes, bounds, parameter count by hand, and bf16 agreeing with fp32."""

import torch

from swarm_ppo.core.config import ComputeConfig, ModelConfig
from swarm_ppo.learn.model import ActorCritic


def test_shapes_bounds_and_parameter_count():
    net = ActorCritic(ModelConfig(), in_channels=1, map_size=(10, 10, 10), num_actions=12)
    obs = torch.randint(0, 5, (7, 1, 10, 10, 10), dtype=torch.uint8)
    logits, value = net(obs)
    assert logits.shape == (7, 12) and value.shape == (7,) and (value.abs() < 1).all()  # Tanh critic
    # conv 1->4 (27*1*4+4), conv 4->8 (27*4*8+8), fc 8*6^3 -> 32, heads 32->16->12 and 32->16->1
    expected = (27 * 4 + 4) + (27 * 32 + 8) + (8 * 216 * 32 + 32) + (32 * 16 + 16) * 2 + (16 * 12 + 12) + (16 + 1)
    assert sum(p.numel() for p in net.parameters()) == expected


def test_bf16_agrees_with_fp32():
    torch.manual_seed(0)
    fp32 = ActorCritic(ModelConfig(feature_dim=64, head_dim=32), 1, (12, 12, 12), 12)
    bf16 = ActorCritic(ModelConfig(feature_dim=64, head_dim=32), 1, (12, 12, 12), 12,
                       compute=ComputeConfig(precision="bf16"))
    bf16.load_state_dict(fp32.state_dict())
    obs = torch.randint(0, 5, (16, 1, 12, 12, 12), dtype=torch.uint8)
    (l32, v32), (l16, v16) = fp32(obs), bf16(obs)
    assert l16.dtype == torch.float32 and v16.dtype == torch.float32
    assert torch.allclose(l16, l32, atol=0.05) and torch.allclose(v16, v32, atol=0.05)
    assert not torch.equal(l16, l32)  # the lever is really on


def test_channels_last_computes_the_same_function_and_gradients():
    torch.manual_seed(0)
    plain = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12)
    last = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12, compute=ComputeConfig(channels_last=True))
    last.load_state_dict(plain.state_dict())
    assert last.features[2].weight.is_contiguous(memory_format=torch.channels_last_3d)  # the lever is really on
    obs = torch.randint(0, 5, (16, 1, 10, 10, 10), dtype=torch.uint8)
    outputs = []
    for net in (plain, last):
        logits, value = net(obs)
        (logits.square().sum() + value.sum()).backward()
        outputs.append((logits, value, [p.grad for p in net.parameters()]))
    (l0, v0, g0), (l1, v1, g1) = outputs
    assert torch.allclose(l0, l1, atol=1e-5) and torch.allclose(v0, v1, atol=1e-5)
    for a, b in zip(g0, g1, strict=True):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


def test_inference_chunks_give_the_one_pass_outputs():
    torch.manual_seed(0)
    whole = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12)
    chunked = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12, compute=ComputeConfig(inference_chunk=4))
    chunked.load_state_dict(whole.state_dict())
    obs = torch.randint(0, 5, (10, 1, 10, 10, 10), dtype=torch.uint8)  # pieces of 4, 4 and 2
    with torch.no_grad():
        (l0, v0), (l1, v1) = whole(obs), chunked(obs)
        assert torch.allclose(l0, l1, atol=1e-6) and torch.allclose(v0, v1, atol=1e-6)
        assert torch.allclose(whole.value(obs), chunked.value(obs), atol=1e-6)
    assert len(chunked._pieces(obs)) == 1  # with gradients on, the trainer splits, not the model
    with torch.no_grad():
        assert [len(p) for p in chunked._pieces(obs)] == [4, 4, 2]
