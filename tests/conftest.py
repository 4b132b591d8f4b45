import os

import numpy as np
import pytest
import torch

from swarm_ppo.core import process
from swarm_ppo.maps.dataset import MapSet


def pytest_xdist_auto_num_workers(config):
    """`-n auto`: one worker per core this process may use. xdist itself counts the machine's physical cores
    (psutil), which a container's cpuset or `taskset` may not give: eight workers on two allowed cores would each
    get both (below) and oversubscribe them four times."""
    return process.usable_cores()


def pytest_configure(config):
    """Under pytest-xdist (`make test` runs one worker per core), each worker gets its own share of the cores,
    so that workers do not oversubscribe them: it is pinned to that share (Linux), which the CLI runs it starts
    inherit and `process.default_threads` reads, and its own torch computes with that many threads."""
    workers, worker = os.environ.get("PYTEST_XDIST_WORKER_COUNT"), os.environ.get("PYTEST_XDIST_WORKER")
    if not workers or not worker:
        return
    workers, index = int(workers), int(worker.removeprefix("gw"))
    if hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        share = cores[index::workers] if len(cores) >= workers else cores
        os.sched_setaffinity(0, share)
        torch.set_num_threads(len(share))
    else:
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // workers))


@pytest.fixture(scope="session")
def chromium() -> str:
    """The chromium the browser tests drive, and the dev extra's playwright that drives it; skipped without them."""
    from swarm_ppo.figures import browser

    path = browser.find_chromium()
    if path is None:
        pytest.skip("no chromium on PATH: `apt-get install chromium` (Debian; .ci/run does) or set SWARM_CHROMIUM")
    pytest.importorskip("playwright.sync_api", reason="the dev extra's playwright is not installed")
    return path


def make_mapset(obstacles, paths, starts) -> MapSet:
    """A MapSet from explicit obstacle grids (N, X, Y, Z), path voxel lists and start sets (N, P, 3)."""
    obstacles = np.asarray(obstacles, dtype=bool)
    lengths = np.array([len(p) for p in paths], dtype=np.int32)
    padded = np.full((len(paths), lengths.max(), 3), -1, dtype=np.int16)
    for i, p in enumerate(paths):
        padded[i, : len(p)] = p
    return MapSet(obstacles, padded, lengths, np.asarray(starts, dtype=np.int16), {"moves": "paper12"})


@pytest.fixture
def tiny_maps():
    return make_mapset
