"""95% confidence intervals, one function per kind of interval.

Evaluation (`swarm_ppo.evaluate`) reports rates over held-out episodes with Wilson intervals and
per-episode means with normal intervals (many episodes); aggregation over seeds (`swarm_ppo.aggregate`,
`swarm_ppo.curves`) uses t-intervals, as a handful of seeds is far too few for the normal one.
"""

from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054  # the normal 0.975 quantile


def wilson_interval(successes: float, n: int) -> list[float]:
    """Wilson score interval [lo, hi] for a proportion of `successes` in `n` trials; NaNs for n = 0."""
    if n == 0:
        return [math.nan, math.nan]
    p = successes / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return [centre - half, centre + half]


def clopper_pearson_upper(successes: int, n: int) -> float:
    """The exact (Clopper-Pearson) 95% upper bound of a proportion of `successes` in `n` trials; 1 when all
    succeeded. Used where a bound must hold even for tiny n (the data generator's feasibility check)."""
    from scipy.stats import beta  # imported here: scipy.stats takes ~1 s to import, every CLI start would pay it

    return 1.0 if successes >= n else float(beta.ppf(0.975, successes + 1, n - successes))


def mean_normal_ci(x: np.ndarray) -> dict:
    """{"mean", "ci95", "n"} of the samples `x` (1-D): the normal interval mean ± z_{0.975} s / sqrt(n),
    NaN bounds for a single sample and everything NaN for none."""
    if len(x) == 0:
        return {"mean": math.nan, "ci95": [math.nan, math.nan], "n": 0}
    half = Z95 * x.std(ddof=1) / math.sqrt(len(x)) if len(x) > 1 else math.nan
    return {"mean": float(x.mean()), "ci95": [float(x.mean() - half), float(x.mean() + half)], "n": len(x)}


def mean_t_halfwidth(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean over `axis` (the runs) and the half-width of its 95% t-interval: t_{0.975, n-1} * s / sqrt(n),
    NaN for a single run."""
    from scipy.stats import t as student_t  # imported here, as in clopper_pearson_upper

    n = values.shape[axis]
    mean = values.mean(axis)
    if n < 2:
        return mean, np.full_like(mean, np.nan)
    return mean, student_t.ppf(0.975, n - 1) * values.std(axis, ddof=1) / math.sqrt(n)
