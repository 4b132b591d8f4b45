"""Process-wide settings every entry point that computes applies first: how many threads torch computes with."""

from __future__ import annotations

import logging
import os

import torch

from swarm_ppo.core.config import Config

log = logging.getLogger(__name__)


def usable_cores() -> int:
    """The cores this process may run on: a container's cpuset or `taskset` can give fewer than the machine has."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def default_threads() -> int:
    """All usable cores for a single run; under a Hydra launcher, the cores given to each job: submitit's
    `cpus_per_task`, or an equal share per job for joblib, so parallel jobs do not oversubscribe."""
    cores = usable_cores()
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = HydraConfig.get().launcher
    except ValueError:  # not running under Hydra
        return cores
    if launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    n_jobs = launcher.get("n_jobs") or 1
    n_jobs = cores if n_jobs < 0 else n_jobs  # joblib's -1 means one job per core
    return max(1, cores // n_jobs)


def apply(config: Config) -> None:
    """`torch_threads` (0: `default_threads`), logged: train, imitate, evaluate and replay read it."""
    torch.set_num_threads(config.torch_threads or default_threads())
    log.info("torch threads: %d", torch.get_num_threads())
