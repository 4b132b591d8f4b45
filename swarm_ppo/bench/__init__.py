"""Benchmarks that print JSON: `python -m swarm_ppo.bench env|train|network|memory|eval|vs-sb3|planner|decide|flow`.

One module per benchmark, each with `add_arguments(parser)` and `bench(args) -> dict`; `__main__` dispatches.
What each measures, and the figures on the project machine: docs/performance.md.

Every figure is a median over repeats, and every comparison is measured side by side in one run. The speed
variants a benchmark compares are config overrides (`compute.precision=bf16`, `compute=fast`; variants.py).
"""
