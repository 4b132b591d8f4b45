"""Seed sweeps through Hydra multirun on real launchers: distinct job directories, no oversubscription."""

import os
import subprocess
import sys

import pytest

from tests.test_train import SMOKE

SWEEP = [sys.executable, "-m", "swarm_ppo.train", "-m", "experiment=exp1", "seed=0,1", *SMOKE]


def run_sweep(tmp_path, *launcher):
    r = subprocess.run([*SWEEP, *launcher, f"hydra.sweep.dir={tmp_path}/sweep"], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    return sorted(p for p in (tmp_path / "sweep").iterdir() if p.is_dir() and p.name.startswith("job"))


def test_joblib_two_jobs(tmp_path):
    jobs = run_sweep(tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert [j.name for j in jobs] == ["job0_seed0", "job1_seed1"]
    metrics = [(j / "metrics.jsonl").read_text() for j in jobs]
    assert all(metrics) and metrics[0] != metrics[1]  # two seeds, two different runs
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    for j in jobs:  # the cores this process may use, shared by 2 jobs
        assert f"torch threads: {max(1, cores // 2)}" in (j / "train.log").read_text()


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform")
def test_a_run_pinned_to_one_core_uses_one_thread(tmp_path):
    """`taskset -c K` (or a container's cpuset) leaves fewer cores than the machine has: one thread, not
    os.cpu_count()."""
    core = min(os.sched_getaffinity(0))
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.train", "experiment=exp1", *SMOKE,
                        f"hydra.run.dir={tmp_path}/run"], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       preexec_fn=lambda: os.sched_setaffinity(0, {core}))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "torch threads: 1" in (tmp_path / "run" / "train.log").read_text()


@pytest.mark.slow
def test_submitit_local_two_jobs(tmp_path):
    jobs = run_sweep(tmp_path, "hydra/launcher=submitit_local", "hydra.launcher.cpus_per_task=1")
    assert [j.name for j in jobs] == ["job0_seed0", "job1_seed1"]
    for j in jobs:
        assert (j / "metrics.jsonl").read_text() and "torch threads: 1" in (j / "train.log").read_text()
