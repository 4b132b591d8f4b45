"""The probe behind windows.TiledLinear (docs/performance.md, "The Linear over tiles"): the windowed Linear over
the tiles of the output grid its entries touch, against the one dense product over every sample's whole
(B, c2 O^3) input that the code ran before (`Dense` below, into kept buffers as windows.ScatteredLinear did).
Captures the (change, row, voxel) of a real exp2 minibatch (a rollout of a fresh exp2 trainer), checks both
against each other and times forward+backward, alternating; medians, printed as JSON:
python experiments/probe_tiled_linear.py [--threads 2] [--tiles 2 4 8]"""

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch

from swarm_ppo.bench import variants
from swarm_ppo.learn import windows
from swarm_ppo.learn.train import Trainer

parser = argparse.ArgumentParser()
parser.add_argument("--threads", type=int, default=2)
parser.add_argument("--tiles", type=int, nargs="+", default=[4])
parser.add_argument("--repeats", type=int, default=7)
args = parser.parse_args()


class Dense(torch.autograd.Function):
    """x W^T as one product over the whole (B, C, T) input, zero except `change` at (row, :, voxel)."""

    @staticmethod
    def forward(ctx, change, weight, row, voxel, workspace, shape):
        x = workspace.get("x", shape, change.dtype, change.device)
        x.zero_()
        x[row, :, voxel] = change
        ctx.save_for_backward(weight, row, voxel, x)
        ctx.workspace = workspace
        return x.flatten(1) @ weight.t()

    @staticmethod
    def backward(ctx, grad):
        weight, row, voxel, x = ctx.saved_tensors
        grad_weight = grad.t() @ x.flatten(1)
        grad_x = ctx.workspace.get("grad_x", (x.shape[0], weight.shape[1]), x.dtype, x.device)
        torch.mm(grad, weight, out=grad_x)
        return grad_x.view(x.shape)[row, :, voxel], grad_weight, None, None, None, None


config = variants.compose("exp2", "compute=paper compute.particle_windows=true",
                          ["data.num_maps=256", "logger.progress=false", "logger.tensorboard=false",
                           f"torch_threads={args.threads}"])
with tempfile.TemporaryDirectory() as tmp:
    trainer = Trainer(config, Path(tmp))
    torch.set_num_threads(args.threads)
    with open(Path(tmp, "m.jsonl"), "w") as f:
        trainer.iterate(None, f)
    p = config.ppo
    steps = p.num_envs * p.rollout_steps
    picked = torch.randperm(steps, generator=torch.Generator().manual_seed(0))[:steps // p.minibatches]
    obs = trainer.rollout.observations(picked, trainer.env)

captured = {}
original = windows.TiledLinear.apply


def capture(change, weight, row, voxel, num_samples, out, tile, workspace):
    captured.update(change=change.detach().clone(), weight=weight.detach().clone(), row=row, voxel=voxel,
                    num_samples=num_samples, out=out)
    return original(change, weight, row, voxel, num_samples, out, tile, workspace)


windows.TiledLinear.apply = capture
trainer.model(obs)
windows.TiledLinear.apply = original
change, weight, row, voxel, b, out = (captured[k] for k in ("change", "weight", "row", "voxel", "num_samples", "out"))
shape = (b, change.shape[1], out[0] * out[1] * out[2])
grad = torch.randn(b, weight.shape[0])
def dense_call():
    c, w = change.clone().requires_grad_(), weight.clone().requires_grad_()
    y = Dense.apply(c, w, row, voxel, dense_space, shape)
    y.backward(grad)
    return y.detach(), c.grad, w.grad


def tiled_call(tile):
    space = windows.Workspace()

    def call():
        c, w = change.clone().requires_grad_(), weight.clone().requires_grad_()
        y = windows.TiledLinear.apply(c, w, row, voxel, b, out, tile, space)
        y.backward(grad)
        return y.detach(), c.grad, w.grad
    return call


dense_space = windows.Workspace()
calls = {"dense": dense_call, **{f"tile{t}": tiled_call(t) for t in args.tiles}}
reference = dense_call()
result = {"threads": args.threads, "entries": len(row), "samples": b}
for tile in args.tiles:  # output, gradient of the entries, weight gradient: max |tiled - dense| / max |dense|
    got = calls[f"tile{tile}"]()
    x, y, z = voxel // (out[1] * out[2]), voxel // out[2] % out[1], voxel % out[2]
    tiles_across = [-(-o // tile) for o in out]
    pairs = ((x // tile * tiles_across[1] + y // tile) * tiles_across[2] + z // tile) * b + row
    result[f"tile{tile}_tiles_per_sample"] = round(len(torch.unique(pairs)) / b, 2)
    result[f"tile{tile}_max_rel_err"] = [float((a - r).abs().max() / r.abs().max())
                                         for a, r in zip(got, reference, strict=True)]
times = {name: [] for name in calls}
for _ in range(args.repeats + 1):  # the first round warms up
    for name, call in calls.items():
        start = time.perf_counter()
        call()
        times[name].append(time.perf_counter() - start)
for name, t in times.items():
    result[f"{name}_ms"] = round(1e3 * statistics.median(t[1:]), 1)
print(json.dumps(result))
