"""Statistics for success rates over tasks × training seeds × episodes (pure numpy, no pandas).

A cell's data is a score matrix: rates (S, T), the success rate of training seed s on task t over
its n (S, T) episodes. Following Agarwal et al. 2021 ("Deep RL at the edge of the statistical
precipice"; the ``rliable`` package):

- ``iqm``: the interquartile mean of the S x T scores (the mean of the middle 50 %, trimming
  int(0.25 n) scores from each end, as ``scipy.stats.trim_mean(x, 0.25)``);
- ``stratified_bootstrap``: percentile intervals of a statistic of the score matrix, resampling the
  seeds with replacement independently within each task (tasks are strata, never resampled). On
  top of rliable's run-level resampling, ``episodes=True`` (the default) also resamples each
  resampled (seed, task) score's episodes, i.e. draws Binomial(n, p^) / n: a two-level bootstrap
  whose interval accounts for both seeds and episodes, and stays meaningful with a single seed
  (rliable's interval is then zero-width);
- ``probability_of_improvement``: P(X > Y) + 1/2 P(X = Y) between the per-task scores of two cells,
  averaged over tasks (rliable's definition, Mann-Whitney per task).

Paired comparisons (``paired``) use episodes that share (task, seed, initial state): the difference
of the two cells, with the same two-level stratified bootstrap applied to the PAIRS, so shared
initial states and seeds cancel out. ``detectable_difference`` and ``plan_power`` state power: the
smallest true difference a two-sided test at level alpha detects with probability ``power``.
"""
from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

Z95 = 1.959963984540054
N_BOOT = 2000


def z(q: float) -> float:
    """The standard normal quantile."""
    return NormalDist().inv_cdf(q)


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


def bootstrap_mean(values, n_boot: int = N_BOOT, seed: int = 0, alpha: float = 0.05) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over tasks (tasks resampled: a spread, not a CI of a cell)."""
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(1)
    return float(np.quantile(means, alpha / 2)), float(np.quantile(means, 1 - alpha / 2))


# ---- aggregate statistics of a score matrix ----------------------------------------------------------
def iqm(scores, axis=None):
    """Interquartile mean: the mean of the scores left after trimming int(0.25 n) from each end
    (``scipy.stats.trim_mean(scores, 0.25, axis)``; axis=None pools every score). With axis=-1 on a
    (..., n) array it returns one IQM per leading index."""
    x = np.asarray(scores, dtype=np.float64)
    if axis is None:
        x = x.reshape(-1)
        axis = -1
    x = np.sort(np.moveaxis(x, axis, -1), axis=-1)
    n = x.shape[-1]
    k = int(0.25 * n)
    return x[..., k:n - k].mean(-1)


def aggregate(rates: np.ndarray, stat: str):
    """``stat`` ("mean" or "iqm") of (..., S, T) score matrices over their last two axes."""
    flat = rates.reshape(*rates.shape[:-2], -1)
    if stat == "mean":
        return flat.mean(-1)
    if stat == "iqm":
        return iqm(flat, axis=-1)
    raise ValueError(f"unknown statistic {stat!r}: mean or iqm")


def stratified_bootstrap(rates, n, stat: str = "mean", reps: int = N_BOOT, seed: int = 0, alpha: float = 0.05,
                         episodes: bool = True) -> tuple[float, float, float]:
    """(point, lo, hi): the statistic of the (S, T) score matrix ``rates`` and its percentile interval.

    Each replicate draws, for every task t independently, S seed indices with replacement; with
    ``episodes`` each drawn score is re-drawn as Binomial(n[s, t], rates[s, t]) / n[s, t] (resampling
    that seed's episodes of the task). Deterministic for a given ``seed``."""
    rates = np.asarray(rates, dtype=np.float64)
    n = np.broadcast_to(np.asarray(n, dtype=np.int64), rates.shape)
    S, T = rates.shape
    point = float(aggregate(rates, stat))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, S, size=(reps, S, T))  # (reps, S, T) seed drawn for each slot of each task
    cols = np.broadcast_to(np.arange(T), idx.shape)
    boot = rates[idx, cols]
    if episodes:
        nn = n[idx, cols]
        boot = rng.binomial(nn, boot) / np.maximum(nn, 1)
    values = aggregate(boot, stat)
    return point, float(np.quantile(values, alpha / 2)), float(np.quantile(values, 1 - alpha / 2))


def bootstrap_se(rates, n, stat: str = "mean", reps: int = N_BOOT, seed: int = 0, episodes: bool = True) -> float:
    """The standard deviation of the two-level stratified bootstrap distribution (a standard error)."""
    rates = np.asarray(rates, dtype=np.float64)
    n = np.broadcast_to(np.asarray(n, dtype=np.int64), rates.shape)
    S, T = rates.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, S, size=(reps, S, T))
    cols = np.broadcast_to(np.arange(T), idx.shape)
    boot = rates[idx, cols]
    if episodes:
        nn = n[idx, cols]
        boot = rng.binomial(nn, boot) / np.maximum(nn, 1)
    return float(aggregate(boot, stat).std())


def probability_of_improvement(a, b) -> float:
    """P(B > A): for each task, the probability that a score of cell B (one of its seeds) exceeds one
    of cell A, ties counting 1/2 (Mann-Whitney), averaged over tasks. a (Sa, T), b (Sb, T)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    gt = (b[:, None, :] > a[None, :, :]).mean((0, 1))  # (T,)
    eq = (b[:, None, :] == a[None, :, :]).mean((0, 1))
    return float((gt + 0.5 * eq).mean())


# ---- paired comparisons ------------------------------------------------------------------------------
def paired_difference(a: dict, b: dict, z: float = Z95) -> dict:
    """Difference in success rate b - a over the episodes both settings ran (a normal interval).

    a, b: {(task, episode): success in {0, 1}}. The interval is the normal interval of the mean of
    the paired differences d_i = b_i - a_i (so shared initial states cancel out)."""
    keys = sorted(set(a) & set(b))
    if not keys:
        return {"n": 0, "diff": float("nan"), "lo": float("nan"), "hi": float("nan")}
    d = np.array([float(b[k]) - float(a[k]) for k in keys])
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
    return {"n": len(d), "diff": mean, "lo": mean - z * se, "hi": mean + z * se}


def paired(a: np.ndarray, b: np.ndarray, reps: int = N_BOOT, seed: int = 0, alpha: float = 0.05) -> dict:
    """B - A on paired episodes: a, b (S, T, E) outcomes in {0, 1} where [s, t, e] of both cells is
    the same (training seed, task, initial state). The difference of the mean success over tasks,
    seeds and episodes, with a two-level stratified bootstrap of the pairs (per task: seeds with
    replacement, then each drawn seed's episode pairs with replacement), the share of episodes where
    only B (only A) succeeded, and P(B > A) on the per-(seed, task) rates."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired cells need the same (seeds, tasks, episodes), got {a.shape} and {b.shape}")
    S, T, E = a.shape
    d = b - a  # (S, T, E)
    rng = np.random.default_rng(seed)
    si = rng.integers(0, S, size=(reps, S, T))  # seed drawn per slot and task
    ei = rng.integers(0, E, size=(reps, S, T, E))  # episode drawn per slot, task and episode slot
    ti = np.broadcast_to(np.arange(T)[None, None, :, None], ei.shape)
    boot = d[si[..., None], ti, ei].mean((1, 2, 3))  # (reps,)
    diff = float(d.mean())
    return {
        "diff": diff, "lo": float(np.quantile(boot, alpha / 2)), "hi": float(np.quantile(boot, 1 - alpha / 2)),
        "se": float(boot.std()), "only_b": float(((b == 1) & (a == 0)).mean()),
        "only_a": float(((a == 1) & (b == 0)).mean()), "p_improve": probability_of_improvement(a.mean(2), b.mean(2)),
        "n_pairs": int(S * T * E),
    }


# ---- sequential evaluation ---------------------------------------------------------------------------
def anytime_interval(successes: int, n: int, look: int, alpha: float = 0.05) -> tuple[float, float, float]:
    """(mean, lo, hi) at the ``look``-th check (look = 1, 2, ...) of a sequence of checks, valid
    simultaneously over ALL checks, so that stopping when it is narrow enough keeps its coverage.

    Each check spends alpha_k = alpha / (k (k + 1)) (they sum to alpha: a union bound over the looks)
    on a two-sided Hoeffding interval for the mean of n independent outcomes in [0, 1], which needs
    neither identical distributions (episodes of different tasks and initial states) nor a normal
    approximation: half-width sqrt(ln(2 / alpha_k) / (2 n)). Conservative by construction."""
    if n == 0:
        return float("nan"), 0.0, 1.0
    a_k = alpha / (look * (look + 1))
    half = math.sqrt(math.log(2 / a_k) / (2 * n))
    m = successes / n
    return m, max(0.0, m - half), min(1.0, m + half)


# ---- power -------------------------------------------------------------------------------------------
def detectable_difference(se_a: float, se_b: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """The smallest true difference between two cells that a two-sided z-test at level ``alpha``
    detects with probability ``power``, given the standard errors of the two cell means:
    (z_{1 - alpha/2} + z_power) sqrt(se_a^2 + se_b^2)."""
    return (z(1 - alpha / 2) + z(power)) * math.sqrt(se_a ** 2 + se_b ** 2)


def cell_variance(tasks: int, seeds: int, episodes: int, p: float = 0.5, seed_sd: float = 0.0) -> float:
    """Variance of a cell's mean success over T tasks x S seeds x E episodes per (seed, task): each
    (seed, task) rate has between-seed variance seed_sd^2 plus binomial variance p (1 - p) / E; the
    cell mean averages S T of them. p = 0.5 is the worst case."""
    per = seed_sd ** 2 + p * (1 - p) / episodes
    return per / (tasks * seeds)


def plan_power(delta: float, tasks: int, p: float = 0.5, seed_sd: float = 0.1, alpha: float = 0.05,
               power: float = 0.8, max_seeds: int = 10, max_episodes: int = 500) -> list[tuple[int, int, float]]:
    """For each seed count S = 1..max_seeds, the fewest episodes per (seed, task) E whose two-cell
    detectable difference is <= delta: [(S, E, detectable difference)] (a seed count that cannot reach
    delta with max_episodes episodes, because the between-seed spread alone is too large, is left out).
    Unpaired two-sample design (a paired one, on shared initial states, needs fewer)."""
    k = z(1 - alpha / 2) + z(power)
    out = []
    for S in range(1, max_seeds + 1):
        for E in range(1, max_episodes + 1):
            mde = k * math.sqrt(2 * cell_variance(tasks, S, E, p, seed_sd))
            if mde <= delta:
                out.append((S, E, mde))
                break
    return out
