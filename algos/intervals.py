"""95% confidence intervals for the results the example scripts report: a mean over a few
training seeds (Student's t) and a rate over episodes (Wilson)."""

import numpy as np
from scipy import stats

LEVEL = 0.95


def mean_interval(values, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and its 95% Student-t interval over `axis` (e.g. the seeds of a training run).

    Args:
        values: array-like with n >= 1 samples along `axis` (NaN-free).

    Returns:
        (mean, low, high), each `values` without `axis`. With one sample the interval is
        the point itself (no spread to estimate).
    """
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[axis]
    mean = x.mean(axis=axis)
    if n < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.5 + LEVEL / 2, n - 1) * x.std(axis=axis, ddof=1) / np.sqrt(n)
    return mean, mean - half, mean + half


def wilson(rate: float, n: int) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate observed over `n` >= 1 trials."""
    z = stats.norm.ppf(0.5 + LEVEL / 2)
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n))
    return float(centre - half), float(centre + half)
