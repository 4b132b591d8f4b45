"""Counter-based random draws: a value is a hash of its coordinates, not the next number of a generator stream.

`key(seed, a, b, ...)` chains SplitMix64 (Steele, Lea, Flood 2014) over int64 tensors: key = s(seed), then
key = s(key ^ c) for each counter c in order. The random targets hash (seed, episode); the perturbations hash
(seed, stream, episode, step, particle). Every controller evaluated on the same maps therefore meets the same draws
however its episodes interleave, and a plain reference reproduces them bit for bit (`env/reference.py` restates the
hash on Python ints).
"""

from __future__ import annotations

import torch


def _signed(value: int) -> int:
    """An unsigned 64-bit constant as the int64 with the same bits."""
    return value - (1 << 64) if value >= 1 << 63 else value


def shift_right(x: torch.Tensor, bits: int) -> torch.Tensor:
    """Logical right shift of int64 bit patterns (torch shifts int64 arithmetically)."""
    return (x >> bits) & ((1 << (64 - bits)) - 1)


def splitmix64(x: torch.Tensor) -> torch.Tensor:
    """SplitMix64 of int64 tensors, bit for bit: int64 products wrap modulo 2^64."""
    x = x + _signed(0x9E3779B97F4A7C15)
    x = (x ^ shift_right(x, 30)) * _signed(0xBF58476D1CE4E5B9)
    x = (x ^ shift_right(x, 27)) * _signed(0x94D049BB133111EB)
    return x ^ shift_right(x, 31)


def key(seed: int, *counters: torch.Tensor | int) -> torch.Tensor:
    """int64 hash of `seed` and the `counters` (tensors broadcast together), chained in order."""
    device = next((c.device for c in counters if isinstance(c, torch.Tensor)), None)
    return extend(splitmix64(torch.tensor(seed, dtype=torch.long, device=device)), *counters)


def extend(k: torch.Tensor, *counters: torch.Tensor | int) -> torch.Tensor:
    """The chain of the keys `k` continued over `counters`: key(seed, a, b) == extend(key(seed, a), b), so a prefix
    drawn every step (seed and stream) is hashed once. The chain grows to the broadcast shape only as its counters
    do: with counters (B, 1), (B, 1), (1, P) only the last mix runs on (B, P)."""
    for c in counters:
        k = splitmix64(k ^ c)
    return k


def uniform(k: torch.Tensor) -> torch.Tensor:
    """float64 in [0, 1) from the top 53 bits of the keys `k`."""
    return shift_right(k, 11).double() * 2.0**-53


def below(k: torch.Tensor, n: int | torch.Tensor) -> torch.Tensor:
    """int64 in [0, n) from the keys `k` (modulo of the top 63 bits: a bias below n / 2^63)."""
    return shift_right(k, 1) % n
