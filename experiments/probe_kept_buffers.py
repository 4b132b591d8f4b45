"""The probe behind windows.Workspace (docs/performance.md, "Kept buffers"): exp2's windowed Linear, its input
gradient `grad @ W` into a fresh tensor and into a kept one, and allocating and zeroing a fresh (1024, 32768) fp32
tensor. Medians of 7 calls, printed as JSON: python experiments/probe_kept_buffers.py [--threads 2]"""

import argparse
import json
import statistics
import time

import torch

parser = argparse.ArgumentParser()
parser.add_argument("--threads", type=int, default=2)
args = parser.parse_args()
torch.set_num_threads(args.threads)
samples, inputs, outputs = 1024, 8 * 16**3, 64  # exp2's minibatch, c2 O^3 conv outputs, the Linear's width
weight, grad = torch.randn(outputs, inputs), torch.randn(samples, outputs)
kept = torch.empty(samples, inputs)


def median_ms(call, repeats=7):
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return round(1e3 * statistics.median(times), 1)


print(json.dumps({"threads": args.threads,
                  "grad_x_fresh_ms": median_ms(lambda: grad @ weight),
                  "grad_x_kept_ms": median_ms(lambda: torch.mm(grad, weight, out=kept)),
                  "fresh_zeroed_ms": median_ms(lambda: torch.zeros(samples, inputs))}))
