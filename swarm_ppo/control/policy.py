"""A trained network as a controller, `controller(env, obs) -> actions (B,)`, under the decision-time rules
(`control/rules.py`)."""

from __future__ import annotations

import time

import torch

from swarm_ppo.control.revisits import RevisitGuard
from swarm_ppo.control.rules import allowed_actions, stack_descent, track_descent


class PolicyController:
    """A trained network as a controller: greedy (argmax) or sampled actions. With `shield` (eval.shield) the
    actions that `safe_actions` rules out get probability 0 and the rest keep their ratios: the policy's own
    choice among the safe moves. With `avoid_revisits` (eval.avoid_revisits) the actions that lead back to a state of
    the episode are ruled out the same way, wherever another action leads to a new one (`revisits.RevisitGuard`).
    With `stack_descend` (eval.stack_descend) a swarm stacked on one voxel takes `stack_descent`'s action instead of
    the network's (the network still acts, so the random stream is the same with and without it). A swarm once
    handed off stays with the field to its episode's end (`hold_hand_off`, eval.hold_hand_off; false: its
    ablation): where a drift splits the stack, `track_descent` moves the undelivered particle nearest to delivery
    (unshielded) instead of returning the swarm to a network that never learned to move a stack. Without drift a
    stack never splits. Under drift (docs/drift.md) `decision_seconds` keeps each step's wall time per environment,
    as the planners' do, so that evaluate reports ms per decision beside theirs; without drift it stays empty and
    evaluations are as before."""

    def __init__(self, model: torch.nn.Module, greedy: bool, shield: bool = False, avoid_revisits: bool = False,
                 stack_descend: bool = False, hold_hand_off: bool = True):
        self.model, self.greedy, self.shield, self.stack_descend = model, greedy, shield, stack_descend
        self.hold_hand_off = hold_hand_off
        self.handed_off: torch.Tensor | None = None  # (B,) bool: stacked at some step of this episode
        self.guard = RevisitGuard() if avoid_revisits else None
        self.decision_seconds: list[float] = []

    def __call__(self, env, obs: torch.Tensor) -> torch.Tensor:
        if env.perturbations is None:
            return self.decide(env, obs)
        started = time.perf_counter()
        actions = self.decide(env, obs)
        self.decision_seconds.append((time.perf_counter() - started) / env.num_envs)
        return actions

    @torch.no_grad()
    def decide(self, env, obs: torch.Tensor) -> torch.Tensor:
        allowed = allowed_actions(env, self.shield, self.guard)
        actions = self.model.act(obs, greedy=self.greedy, safe=allowed)[0]
        if not self.stack_descend:
            return actions
        stacked, descent = stack_descent(env, allowed)
        if not self.hold_hand_off:
            return torch.where(stacked, descent, actions)
        if self.handed_off is None or len(self.handed_off) != env.num_envs:
            self.handed_off = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
        self.handed_off = (self.handed_off & (env.steps > 0)) | stacked  # a new episode starts with the network
        split = self.handed_off & ~stacked  # handed off, then split by a drift (never without one: skip the work)
        tracked = torch.where(split, track_descent(env), actions) if split.any() else actions
        return torch.where(stacked, descent, tracked)
