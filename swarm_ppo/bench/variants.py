"""A speed variant is a list of config overrides, the ones conf/compute/*.yaml set, written as one command-line
argument: `compute=paper` (none of the levers), `compute.precision=bf16`, `"compute.precision=bf16
compute.channels_last=true"`, `compute=fast`. Each is composed over `experiment=<exp>` as `python -m
swarm_ppo.train` composes its command line (swarm_ppo/cli.py)."""

from __future__ import annotations

import shlex

from swarm_ppo.core.cli import compose_config
from swarm_ppo.core.config import Config

BASELINE = "compute=paper"  # the paper's computation: fp32, whole minibatches, rendered rollout storage


def overrides(variant: str) -> list[str]:
    """The overrides of one variant argument, split as a shell splits words."""
    return shlex.split(variant)


def compose(experiment: str, variant: str, extra: list[str]) -> Config:
    """The validated config of `experiment` with the variant's overrides, then `extra` (the benchmark's own)."""
    return compose_config([f"experiment={experiment}", *overrides(variant), *extra])


def check(variant: str) -> None:
    """Raise one ConfigError line naming the key if the variant names an unknown key or a bad value."""
    compose_config(overrides(variant))
