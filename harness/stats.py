"""Statistics for success rates: Wilson intervals, mean ± std across tasks, bootstrap over tasks,
and paired differences over the same (task, initial state) episodes."""
from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (returns (lo, hi) in [0, 1])."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mean_std(values) -> tuple[float, float]:
    """Mean and population std across tasks (the paper's ±1 std band over tasks)."""
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std())


def bootstrap_mean(values, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over tasks."""
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(1)
    return float(np.quantile(means, alpha / 2)), float(np.quantile(means, 1 - alpha / 2))


def paired_difference(a: dict, b: dict, z: float = Z95) -> dict:
    """Difference in success rate b - a over the episodes both settings ran.

    a, b: {(task, episode): success in {0, 1}}. The interval is the normal interval of the mean of
    the paired differences d_i = b_i - a_i (so shared initial states cancel out)."""
    keys = sorted(set(a) & set(b))
    if not keys:
        return {"n": 0, "diff": float("nan"), "lo": float("nan"), "hi": float("nan")}
    d = np.array([float(b[k]) - float(a[k]) for k in keys])
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
    return {"n": len(d), "diff": mean, "lo": mean - z * se, "hi": mean + z * se}
