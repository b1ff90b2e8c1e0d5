"""Two-sample tests for the statistical parity runs (`parity.statistics`,
`parity.reset_statistics`): chi-square homogeneity with merged sparse bins, an
episode-permutation chi-square for correlated per-step samples, and a two-proportion test,
each returning a dict with its p-value."""

import math

import numpy as np
from scipy import stats


def _f(x) -> float:
    return float(x)


def mean_diff(a, b) -> dict:
    """Difference of means a - b with a normal (Welch) 95% CI."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = a.mean() - b.mean()
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    return {"diff": d, "ci95": [d - 1.96 * se, d + 1.96 * se]}


def merge_groups(totals, min_total: float = 10.0) -> np.ndarray:
    """Bin -> group map merging adjacent bins (left to right) until every group has a
    pooled count >= `min_total` (with two groups of similar size, expected counts >= ~5)."""
    groups, g, acc = np.zeros(len(totals), np.int64), 0, 0.0
    for i, t in enumerate(totals):
        groups[i], acc = g, acc + t
        if acc >= min_total:
            g, acc = g + 1, 0.0
    if 0 < acc < min_total and g > 0:  # a short last group joins the one before
        groups[groups == g] = g - 1
    return groups


def _merged(counts, groups) -> np.ndarray:
    counts = np.asarray(counts, np.float64)
    out = np.zeros((*counts.shape[:-1], int(groups.max()) + 1))
    np.add.at(out, (..., groups), counts)
    return out


def pearson_chi2(a, b) -> np.ndarray:
    """Pearson chi-square of 2 x k tables (rows a, b; leading axes batched)."""
    total = a + b
    n_a, n_b = a.sum(-1, keepdims=True), b.sum(-1, keepdims=True)
    n = n_a + n_b
    e_a, e_b = total * n_a / n, total * n_b / n
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.where(total > 0, (a - e_a) ** 2 / e_a + (b - e_b) ** 2 / e_b, 0.0)
    return terms.sum(-1)


def chi2_homogeneity(counts_a, counts_b, min_total: float = 10.0) -> dict:
    """Chi-square homogeneity test of two count vectors over the same bins (sparse adjacent
    bins merged, see `merge_groups`), with the total variation distance of the two
    normalised histograms."""
    a, b = np.asarray(counts_a, np.float64), np.asarray(counts_b, np.float64)
    groups = merge_groups(a + b, min_total)
    ma, mb = _merged(a, groups), _merged(b, groups)
    k = ma.size
    tv = 0.5 * np.abs(a / a.sum() - b / b.sum()).sum()
    if k < 2:
        return {"chi2": 0.0, "dof": 0, "p": 1.0, "tv_distance": _f(tv)}
    chi2 = float(pearson_chi2(ma, mb))
    return {"chi2": chi2, "dof": k - 1, "p": _f(stats.chi2.sf(chi2, k - 1)), "tv_distance": _f(tv)}


def episode_histograms(values, lengths, bins) -> np.ndarray:
    """(episodes, bins - 1) histogram of each episode's per-step values (values are the
    episodes' steps concatenated in order, `lengths` steps each)."""
    n = len(lengths)
    episode = np.repeat(np.arange(n), lengths)
    idx = np.clip(np.searchsorted(bins, values, side="right") - 1, 0, len(bins) - 2)
    out = np.zeros((n, len(bins) - 1))
    np.add.at(out, (episode, idx), 1.0)
    return out


def permutation_chi2(hist_a, hist_b, reps: int = 2000, seed: int = 0) -> dict:
    """Chi-square homogeneity of per-step histograms with an episode-level permutation
    null: whole episodes are reassigned between the two samples, so the correlation of
    steps within an episode is kept (valid where the naive chi-square is not)."""
    pooled = np.concatenate([hist_a, hist_b])
    groups = merge_groups(pooled.sum(0))
    g = _merged(pooled, groups)
    n_a, n = len(hist_a), len(pooled)
    total = g.sum(0)
    a = g[:n_a].sum(0)
    observed = float(pearson_chi2(a, total - a))
    rng = np.random.default_rng(seed)
    hits, block = 0, 250
    for start in range(0, reps, block):
        r = min(block, reps - start)
        mask = np.zeros((r, n), np.float32)
        for i in range(r):
            mask[i, rng.permutation(n)[:n_a]] = 1.0
        pa = mask @ g.astype(np.float32)
        hits += int((pearson_chi2(pa.astype(np.float64), total - pa) >= observed - 1e-9).sum())
    return {"chi2": observed, "reps": reps, "p": (hits + 1) / (reps + 1)}


def proportion_test(x_a, x_b) -> dict:
    """Crash rates: two-proportion z-test (pooled), Fisher's exact test, difference CI."""
    x_a, x_b = np.asarray(x_a, bool), np.asarray(x_b, bool)
    na, nb, ka, kb = x_a.size, x_b.size, int(x_a.sum()), int(x_b.sum())
    pa, pb = ka / na, kb / nb
    pool = (ka + kb) / (na + nb)
    se0 = math.sqrt(max(pool * (1 - pool) * (1 / na + 1 / nb), 1e-300))
    z = (pa - pb) / se0
    se = math.sqrt(pa * (1 - pa) / na + pb * (1 - pb) / nb)
    fisher = stats.fisher_exact([[ka, na - ka], [kb, nb - kb]]).pvalue
    return {
        "rate_a": pa,
        "rate_b": pb,
        "diff": pa - pb,
        "ci95": [pa - pb - 1.96 * se, pa - pb + 1.96 * se],
        "z": z,
        "p_z": _f(2 * stats.norm.sf(abs(z))),
        "p_fisher": _f(fisher),
    }


def counts_of(x, top: int) -> np.ndarray:
    return np.bincount(np.minimum(np.asarray(x), top), minlength=top + 1)
