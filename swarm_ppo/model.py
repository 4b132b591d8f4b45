"""Conv3d actor-critic (paper §3.3, Figure 1).

features: Conv3d(C->4) -> ReLU -> Conv3d(4->8) -> ReLU -> flatten -> Linear(-> feature_dim) -> ReLU
actor:    Linear(feature_dim -> head_dim) -> ReLU -> Linear(head_dim -> |A|)   (softmax via Categorical)
critic:   Linear(feature_dim -> head_dim) -> ReLU -> Linear(head_dim -> 1) -> Tanh (model.value_head)
Stride 1, no padding. The ReLU after the feature layer is our reading (docs/paper.md).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.distributions import Categorical

from swarm_ppo.config import ModelConfig


def _init(layer: nn.Module, gain: float = math.sqrt(2)) -> nn.Module:
    # Orthogonal init with small output gains is the usual PPO choice (e.g. CleanRL); the paper is silent.
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class ActorCritic(nn.Module):
    def __init__(self, cfg: ModelConfig, in_channels: int, map_size: tuple[int, int, int], num_actions: int):
        super().__init__()
        k = cfg.kernel_size
        c1, c2 = cfg.conv_channels
        self.precision = cfg.precision
        # channels-last-3d: oneDNN's Conv3d kernels for these 4-8 channel layers are faster in fp32 with the
        # channels innermost (docs/performance.md); the layout changes memory order only, not the function.
        self.memory_format = torch.channels_last_3d if cfg.channels_last else torch.contiguous_format
        self.inference_chunk = cfg.inference_chunk
        conv_out = [s - 2 * (k - 1) for s in map_size]
        self.features = nn.Sequential(
            _init(nn.Conv3d(in_channels, c1, k)), nn.ReLU(),
            _init(nn.Conv3d(c1, c2, k)), nn.ReLU(),
            nn.Flatten(),
            _init(nn.Linear(c2 * math.prod(conv_out), cfg.feature_dim)), nn.ReLU(),
        )
        self.actor = nn.Sequential(_init(nn.Linear(cfg.feature_dim, cfg.head_dim)), nn.ReLU(),
                                   _init(nn.Linear(cfg.head_dim, num_actions), gain=0.01))
        self.critic = nn.Sequential(_init(nn.Linear(cfg.feature_dim, cfg.head_dim)), nn.ReLU(),
                                    _init(nn.Linear(cfg.head_dim, 1), gain=1.0),
                                    nn.Tanh() if cfg.value_head == "tanh" else nn.Identity())
        self.features.to(memory_format=self.memory_format)

    def _autocast(self, obs: torch.Tensor):
        # bf16 runs the convolutions on AMX/AVX-512-BF16 (CPU) or tensor cores (CUDA); weights, the
        # optimiser and the returned logits and values stay fp32.
        return torch.autocast(obs.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    def _input(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float().contiguous(memory_format=self.memory_format)

    def _pieces(self, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        # Without gradients the samples are independent, so a large batch runs in cache-sized pieces
        # (model.inference_chunk); with gradients the trainer splits minibatches itself (ppo.microbatch_size).
        if self.inference_chunk and not torch.is_grad_enabled():
            return obs.split(self.inference_chunk)
        return (obs,)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs: (B, C, X, Y, Z) uint8 -> action logits (B, A), value (B,), both fp32."""
        logits, values = [], []
        for piece in self._pieces(obs):
            with self._autocast(piece):
                h = self.features(self._input(piece))
                logits.append(self.actor(h).float())
                values.append(self.critic(h).squeeze(-1).float())
        return torch.cat(logits), torch.cat(values)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self(obs)[1]  # the actor head costs < 1% of the convolutions it shares them with

    def act(self, obs: torch.Tensor, greedy: bool = False):
        """Sampled (or greedy) actions with their log-probabilities and the values, all (B,)."""
        logits, value = self(obs)
        dist = Categorical(logits=logits)
        action = logits.argmax(-1) if greedy else dist.sample()
        return action, dist.log_prob(action), value
