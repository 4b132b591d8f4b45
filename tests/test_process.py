"""Process-wide settings (swarm_ppo/process.py): every entry point that computes honours `torch_threads`."""

import pytest
import torch

from tests.learning import compose_config


@pytest.mark.parametrize("entry", ["evaluate", "imitate"])
def test_entry_points_other_than_train_honour_torch_threads(tmp_path, entry):
    """`torch_threads` was read by train alone: evaluate and imitate computed with PyTorch's default thread count
    whatever it was set to."""
    from swarm_ppo.evaluation.evaluate import evaluate
    from swarm_ppo.learn.imitate import imitate

    threads = torch.get_num_threads()
    wanted = threads + 2
    try:
        if entry == "evaluate":
            evaluate(compose_config("experiment=exp1", "eval.controller=corner", "eval.num_maps=2",
                                    f"torch_threads={wanted}", "logger.progress=false"), tmp_path)
        else:
            imitate(compose_config("experiment=target1", "data.num_maps=30", "ppo.num_envs=8", "logger.progress=false",
                                   "imitate.episodes=4", "imitate.epochs=1", f"torch_threads={wanted}"), tmp_path)
        assert torch.get_num_threads() == wanted
    finally:
        torch.set_num_threads(threads)
