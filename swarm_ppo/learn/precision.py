"""`compute.precision`: fp32, bf16, or auto, which is bf16 only where the hardware runs it natively.

bf16 autocast paid 1.75-2.8x on a CPU with AVX-512-BF16 and AMX, but a CPU without bf16 instructions emulates it:
on an AVX2-only AMD EPYC the paper network's forward+backward ran 4.9x slower in bf16 than in fp32, and exp1
trained 4.3x slower (docs/performance.md).
So the fast preset asks for `auto`, and an explicit bf16 on such a CPU is warned about at the start of training.
"""

from __future__ import annotations

import functools
import platform

import torch


@functools.cache
def native_bf16(device_type: str) -> bool:
    """Whether devices of this type ("cpu", "cuda") here run bf16 convolutions and matrix products in hardware."""
    if device_type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False)
    if device_type != "cpu":
        return False
    if platform.machine().lower() in ("x86_64", "amd64", "i386", "i686"):
        return torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())  # Arm: oneDNN's own check for bf16 instructions


def uses_bf16(precision: str, device_type: str) -> bool:
    """Whether `compute.precision` autocasts to bf16 on devices of this type."""
    return precision == "bf16" or (precision == "auto" and native_bf16(device_type))


def resolved(precision: str, device_type: str) -> str:
    """The precision `compute.precision` computes in on devices of this type: fp32 or bf16."""
    return "bf16" if uses_bf16(precision, device_type) else "fp32"
