"""The confidence intervals the example scripts report (algos.intervals)."""

import numpy as np
import pytest
from scipy import stats

from algos import intervals


def test_mean_interval_is_students_t_over_the_seed_axis():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(5, 7))  # 5 seeds x 7 curve points
    mean, lo, hi = intervals.mean_interval(x, axis=0)
    for j in range(7):
        want = stats.t.interval(0.95, 4, loc=x[:, j].mean(), scale=stats.sem(x[:, j]))
        np.testing.assert_allclose([lo[j], hi[j]], want, rtol=1e-12)
    np.testing.assert_allclose(mean, x.mean(axis=0))
    assert np.all(lo < mean) and np.all(mean < hi)


def test_mean_interval_of_one_sample_is_the_point():
    assert intervals.mean_interval([2.5]) == (2.5, 2.5, 2.5)


@pytest.mark.parametrize(
    ("rate", "n", "want"),
    # Wilson (1927) score intervals, z = 1.959964
    [(0.5, 100, (0.40383, 0.59617)), (0.0, 20, (0.0, 0.16113)), (1.0, 10, (0.72247, 1.0))],
)
def test_wilson_interval_known_values(rate, n, want):
    np.testing.assert_allclose(intervals.wilson(rate, n), want, atol=1e-5)
