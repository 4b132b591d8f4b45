"""Conv3d actor-critic (paper §3.3, Figure 1).

features: Conv3d(C->4) -> ReLU -> Conv3d(4->8) -> ReLU -> flatten -> Linear(-> feature_dim) -> ReLU
actor:    Linear(feature_dim -> head_dim) -> ReLU -> Linear(head_dim -> |A|)   (softmax via Categorical)
critic:   Linear(feature_dim -> head_dim) -> ReLU -> Linear(head_dim -> 1) -> Tanh (model.value_head)
Stride 1, no padding. The ReLU after the feature layer is our reading (docs/paper.md).
With env.obs=ego (ours) the feature network is `EgoEncoder`: the same two Conv3d layers over each particle's
view, pooled over the particles; actor and critic are unchanged.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.distributions import Categorical

from swarm_ppo.control.shield import mask_unsafe
from swarm_ppo.core.config import EGO_CONSTANT_CHANNELS, ComputeConfig, EnvConfig, ModelConfig, obs_channels
from swarm_ppo.learn import windows
from swarm_ppo.learn.precision import uses_bf16


def _init(layer: nn.Module, gain: float = math.sqrt(2)) -> nn.Module:
    # Orthogonal init with small output gains is the usual PPO choice (e.g. CleanRL); the paper is silent.
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _conv_stack(cfg: ModelConfig, in_channels: int, extent: list[int]) -> tuple[nn.Sequential, int]:
    """The two unpadded Conv3d layers of Figure 1, flattened; returns the stack and its output width."""
    k = cfg.kernel_size
    c1, c2 = cfg.conv_channels
    conv_out = [s - 2 * (k - 1) for s in extent]
    stack = nn.Sequential(_init(nn.Conv3d(in_channels, c1, k)), nn.ReLU(),
                          _init(nn.Conv3d(c1, c2, k)), nn.ReLU(), nn.Flatten())
    return stack, c2 * math.prod(conv_out)


class EgoEncoder(nn.Module):
    """obs=ego (ours): one Conv3d encoder shared by every particle's view, pooled over the active particles.

    (B, P, C, k, k, k) -> (B, 2 * feature_dim + 1): the max and the mean of the per-particle features over
    the particles not yet delivered, and the active fraction. Max pooling lets one particle's obstacle veto a
    move for the whole swarm; pooling makes the network independent of the particle count and map size.
    C = 5: obstacle, outside, cost-to-go step (convolved), active and own distance (constant over the view); with
    env.ego_flow three more, the flow's expected carry per axis (convolved with the first three)."""

    def __init__(self, cfg: ModelConfig, view: int, flow: bool = False):
        super().__init__()
        # convolved: every channel that varies over the view; the constant ones (active, own distance) enter once
        # each, read at the view's centre
        self.varying = [0, 1, 2] + [5, 6, 7] * flow
        self.convs, width = _conv_stack(cfg, len(self.varying), [view] * 3)
        self.constants = list(EGO_CONSTANT_CHANNELS)
        self.particle = nn.Sequential(_init(nn.Linear(width + len(self.constants), cfg.feature_dim)), nn.ReLU())
        self.out_dim = 2 * cfg.feature_dim + 1

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.pool(*self.particles(obs))

    def particles(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-particle features (B, P, F) and which particles are still active (B, P) bool."""
        b, p, _, k = obs.shape[:4]
        r = k // 2
        grids = obs[:, :, :3] if len(self.varying) == 3 else obs[:, :, self.varying]
        grids = self.convs(grids.reshape(b * p, len(self.varying), k, k, k))  # (B*P, width)
        # (B*P, 2) active, own distance
        scalars = obs[:, :, self.constants, r, r, r].reshape(b * p, -1)
        h = self.particle(torch.cat([grids, scalars], 1)).view(b, p, -1)  # (B, P, F)
        return h, obs[:, :, 3, r, r, r] > 0.5

    def pool(self, h: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        count = active.sum(1, keepdim=True)  # (B, 1)
        pooled_max = torch.where(active[..., None], h, 0.0).amax(1)  # features are >= 0 after the ReLU
        pooled_mean = torch.where(active[..., None], h, 0.0).sum(1) / count.clamp(min=1)
        return torch.cat([pooled_max, pooled_mean, count / h.shape[1]], 1)


class ActorCritic(nn.Module):
    def __init__(self, cfg: ModelConfig, in_channels: int, map_size: tuple[int, int, int], num_actions: int,
                 ego_view: int = 0, compute: ComputeConfig | None = None, obs_mode: str = "paper",
                 ego_flow: bool = False):
        super().__init__()
        compute = compute or ComputeConfig()  # how it computes; `cfg` says what
        self.precision = compute.precision
        # channels-last-3d: oneDNN's Conv3d kernels for these 4-8 channel layers are faster in fp32 with the
        # channels innermost (docs/performance.md); the layout changes memory order only, not the function.
        self.memory_format = (torch.channels_last_3d if compute.channels_last and not ego_view
                              else torch.contiguous_format)
        self.inference_chunk = compute.inference_chunk
        # compute.particle_windows: the conv stack once per map plus windows around the particles (windows.py);
        # the same function, so checkpoints are interchangeable. Maps too small for a window run densely.
        self.particle_windows = (compute.particle_windows and not ego_view
                                 and windows.applies(map_size, cfg.kernel_size))
        self.obs_mode, self.kernel_size = obs_mode, cfg.kernel_size
        self.windows_workspace = windows.Workspace()  # buffers the windowed Linear keeps between minibatches
        if ego_view:  # obs=ego: views of side ego_view around each particle
            self.features = EgoEncoder(cfg, ego_view, flow=ego_flow)
            width = self.features.out_dim
        else:
            convs, conv_width = _conv_stack(cfg, in_channels, list(map_size))
            self.features = nn.Sequential(*convs, _init(nn.Linear(conv_width, cfg.feature_dim)), nn.ReLU())
            width = cfg.feature_dim
        self.actor = nn.Sequential(_init(nn.Linear(width, cfg.head_dim)), nn.ReLU(),
                                   _init(nn.Linear(cfg.head_dim, num_actions), gain=0.01))
        self.critic = nn.Sequential(_init(nn.Linear(width, cfg.head_dim)), nn.ReLU(),
                                    _init(nn.Linear(cfg.head_dim, 1), gain=1.0),
                                    nn.Tanh() if cfg.value_head == "tanh" else nn.Identity())
        self.features.to(memory_format=self.memory_format)

    def _autocast(self, obs: torch.Tensor):
        # bf16 runs the convolutions on AMX/AVX-512-BF16 (CPU) or tensor cores (CUDA); weights, the
        # optimiser and the returned logits and values stay fp32.
        bf16 = uses_bf16(self.precision, obs.device.type)  # auto: only where the device has bf16 instructions
        return torch.autocast(obs.device.type, dtype=torch.bfloat16, enabled=bf16)

    def _input(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 5:  # ego views (B, P, C, k, k, k)
            return obs.float()
        return obs.float().contiguous(memory_format=self.memory_format)

    def _pieces(self, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        # Without gradients the samples are independent, so a large batch runs in cache-sized pieces
        # (compute.inference_chunk); with gradients the trainer splits minibatches itself (compute.microbatch_size).
        if self.inference_chunk and not torch.is_grad_enabled():
            return obs.split(self.inference_chunk)
        return (obs,)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs: (B, C, X, Y, Z) uint8 (or ego views) -> action logits (B, A), value (B,), both fp32."""
        logits, values = [], []
        for piece in self._pieces(obs):
            with self._autocast(piece):
                h = self._features(piece)
                logits.append(self.actor(h).float())
                values.append(self.critic(h).squeeze(-1).float())
        return torch.cat(logits), torch.cat(values)

    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        # Windows pay in the update, whose minibatches hold each map many times. A rollout step holds each
        # environment's map once, and caching its features per episode was slower at 64 environments than the
        # dense stack (docs/performance.md): forwards without gradients run densely.
        if self.particle_windows and torch.is_grad_enabled():
            return windows.features(self.features[:4], self.features[5], self.features[6:], obs, self.obs_mode,
                                    self.kernel_size, self._input, self.windows_workspace)
        return self.features(self._input(obs))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self(obs)[1]  # the actor head costs < 1% of the convolutions it shares them with

    def act(self, obs: torch.Tensor, greedy: bool = False, safe: torch.Tensor | None = None):
        """Sampled (or greedy) actions with their log-probabilities and the values, all (B,); with `safe` (B, A) bool,
        among the safe actions only (the shield)."""
        logits, value = self(obs)
        if safe is not None:
            logits = mask_unsafe(logits, safe)
        dist = Categorical(logits=logits, validate_args=False)  # the argument checks are host syncs on CUDA
        action = logits.argmax(-1) if greedy else dist.sample()
        return action, dist.log_prob(action), value


def build(cfg: ModelConfig, env: EnvConfig, map_size: tuple[int, int, int], num_actions: int,
          compute: ComputeConfig | None = None) -> ActorCritic:
    """The actor-critic that reads the observations of `env` (`env.obs` picks the feature network)."""
    view = 2 * env.ego_radius + 1 if env.obs == "ego" else 0
    return ActorCritic(cfg, obs_channels(env), map_size, num_actions, ego_view=view, compute=compute, obs_mode=env.obs,
                       ego_flow=env.ego_flow)
