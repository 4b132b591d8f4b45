"""Wall time per named part of a PPO iteration, for `python -m swarm_ppo.bench train --profile`.

The trainer wraps each part in `with sections("backward"):`; sections nest, and each is recorded
under its path ("update/backward"). Disabled (the default), a section costs one branch; enabled, it
adds the part's wall time to `totals`. On CUDA an enabled section waits for the device at its end,
so kernels are charged to the part that launched them.
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import torch


class Sections:
    def __init__(self, enabled: bool = False, device: torch.device | None = None):
        self.enabled = enabled
        self.sync = device is not None and device.type == "cuda"
        self.totals: dict[str, float] = defaultdict(float)  # seconds per section path since the last reset
        self.stack: list[str] = []

    @contextmanager
    def __call__(self, name: str):
        if not self.enabled:
            yield
            return
        self.stack.append(name)
        path = "/".join(self.stack)
        start = time.perf_counter()
        try:
            yield
        finally:
            if self.sync:
                torch.cuda.synchronize()
            self.totals[path] += time.perf_counter() - start
            self.stack.pop()

    def reset(self) -> dict[str, float]:
        """The totals so far; starts a new count."""
        totals, self.totals = dict(self.totals), defaultdict(float)
        return totals


def exclusive(totals: dict[str, float]) -> dict[str, float]:
    """Each section's own time: its total less the totals of the sections directly inside it."""
    own = dict(totals)
    for path, seconds in totals.items():
        parent = path.rpartition("/")[0]
        if parent in own:
            own[parent] -= seconds
    return own
