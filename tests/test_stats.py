"""Confidence intervals against textbook values, their defining equations and scipy."""

import math

import numpy as np
import pytest
from scipy import stats

from swarm_ppo.core.stats import Z95, clopper_pearson_upper, mean_normal_ci, mean_t_halfwidth, wilson_interval

T_975_2 = 4.302652729911275  # t_{0.975} with 2 degrees of freedom, from a t table


def test_z95_is_the_normal_quantile():
    assert Z95 == pytest.approx(stats.norm.ppf(0.975), abs=1e-12)


def test_wilson_and_mean_intervals_by_hand():
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)  # textbook Wilson interval for 8/10
    assert wilson_interval(0, 50)[0] == pytest.approx(0.0, abs=1e-12)
    m = mean_normal_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 1.959964 * np.std([1, 2, 3, 4], ddof=1) / 2
    assert m["mean"] == 2.5 and m["ci95"] == pytest.approx([2.5 - half, 2.5 + half])


@pytest.mark.parametrize("successes, n", [(3, 20), (17, 40), (50, 50), (1, 1000)])
def test_wilson_bounds_solve_the_score_equation(successes, n):
    # The Wilson interval is every p0 the score test does not reject: |p - p0| <= z sqrt(p0 (1 - p0) / n),
    # so both bounds solve it with equality.
    p = successes / n
    for p0 in wilson_interval(successes, n):
        assert abs(p - p0) == pytest.approx(Z95 * math.sqrt(p0 * (1 - p0) / n), abs=1e-12)


def test_wilson_without_trials_is_nan():
    assert all(math.isnan(b) for b in wilson_interval(0, 0))


def test_mean_normal_ci_matches_scipy_and_degenerate_samples():
    x = np.array([3.0, 7.0, 1.0, 4.0, 10.0])
    lo, hi = stats.norm.interval(0.95, loc=x.mean(), scale=stats.sem(x))
    m = mean_normal_ci(x)
    assert m["n"] == 5 and m["mean"] == pytest.approx(5.0) and m["ci95"] == pytest.approx([lo, hi])
    one = mean_normal_ci(np.array([2.0]))
    assert one["mean"] == 2.0 and one["n"] == 1 and all(math.isnan(b) for b in one["ci95"])
    none = mean_normal_ci(np.array([]))
    assert none["n"] == 0 and math.isnan(none["mean"]) and all(math.isnan(b) for b in none["ci95"])


def test_t_interval_matches_scipy_for_five_seeds():
    x = np.array([3.0, 7.0, 1.0, 4.0, 10.0])
    mean, half = mean_t_halfwidth(x)
    lo, hi = stats.t.interval(0.95, df=4, loc=x.mean(), scale=stats.sem(x))
    assert (mean - half, mean + half) == pytest.approx((lo, hi))
    means, halves = mean_t_halfwidth(np.array([[1.0, 10.0], [2.0, 10.0], [4.0, 10.0]]))  # per block, over runs
    assert means.tolist() == pytest.approx([7 / 3, 10.0])
    assert halves.tolist() == pytest.approx([T_975_2 * math.sqrt(7 / 3) / math.sqrt(3), 0.0])
    columns, per_column = mean_t_halfwidth(np.array([[1.0, 2.0, 4.0], [10.0, 10.0, 10.0]]), axis=1)
    assert columns.tolist() == pytest.approx(means.tolist()) and per_column.tolist() == pytest.approx(halves.tolist())


def test_t_interval_of_a_single_run_is_nan():
    mean, half = mean_t_halfwidth(np.array([[1.5, 2.5]]))
    assert mean.tolist() == [1.5, 2.5] and np.isnan(half).all()


@pytest.mark.parametrize("successes, n", [(0, 1), (0, 40), (3, 10), (17, 20), (99, 100)])
def test_clopper_pearson_upper_bound_is_exact(successes, n):
    """The exact upper bound u solves P(X <= k | n, u) = 0.025 for a binomial X; with no successes that is
    the closed form 1 - 0.025^(1/n)."""
    upper = clopper_pearson_upper(successes, n)
    assert stats.binom.cdf(successes, n, upper) == pytest.approx(0.025, abs=1e-9)
    if successes == 0:
        assert upper == pytest.approx(1 - 0.025 ** (1 / n), rel=1e-12)
    assert clopper_pearson_upper(n, n) == 1.0
