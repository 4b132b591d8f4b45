"""`make_controller(config)`: the one factory of the controller `eval.controller` names, a trained policy loaded
from `eval.checkpoint` or a baseline. It sits above `learn/` because it loads checkpoints."""

from __future__ import annotations

import dataclasses

import torch

from swarm_ppo.control.baselines import make_baseline
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.core.config import Config, ConfigError
from swarm_ppo.learn import checkpoint


def make_controller(config: Config):
    """The controller `config.eval` names, on `config.device`: the policy of `eval.checkpoint`, checked
    against the config's data and env, or a baseline with its arguments from the config."""
    ev = config.eval
    if ev.controller == "checkpoint":
        if not ev.checkpoint:
            raise ConfigError("eval.controller=checkpoint needs eval.checkpoint=RUN_DIR_OR_FILE")
        model = checkpoint.load_policy(ev.checkpoint, dataclasses.asdict(config), torch.device(config.device))
        return PolicyController(model, ev.greedy, ev.shield, ev.avoid_revisits, ev.stack_descend, ev.hold_hand_off)
    kwargs = {"oracle": {"budget": ev.oracle_budget, "objective": ev.oracle_objective},
              "oracle_mpc": {"budget": ev.oracle_mpc_budget, "objective": ev.oracle_objective},
              "random": {"seed": config.seed},
              "descend": {"shield": ev.shield, "avoid_revisits": ev.avoid_revisits},
              "drift_descend": {"shield": ev.shield, "avoid_revisits": ev.avoid_revisits,
                                "drift_aware": ev.drift_aware},
              "drift_track": {"shield": ev.shield, "avoid_revisits": ev.avoid_revisits,
                              "drift_aware": ev.drift_aware}}.get(ev.controller, {})
    return make_baseline(ev.controller, **kwargs)
