"""B - A on the episodes two evaluations share (task, episode index: the same initial states), for cells
``harness compare`` cannot name apart (another train.steps, eval.n_exec, data version, demo count):

    python experiments/paired_episodes.py A/episodes.csv B/episodes.csv [C/episodes.csv ...] [--count=OUTCOMES]

Prints each file's success, the paired difference with ``harness.protocol.stats.paired``'s stratified bootstrap
interval, the discordant pairs (only A, only B) and McNemar's exact two-sided p on them, and the successes per
task. With three or more files (e.g. one recipe trained at several seeds: the training-to-training spread), every
pair's difference, the per-task successes side by side, the mean success and its standard deviation over the files.
With ``--count=success,missed_grasp`` an episode counts when its outcome column is one of those (here: the
instructed target engaged, grasped or not) instead of when it succeeded.
"""
from __future__ import annotations

import csv
import math
import sys

import numpy as np

from harness.protocol.stats import paired


def read(path: str, count: frozenset = frozenset()) -> dict[tuple[str, int], int]:
    """(task, episode) → 1 if the episode succeeded (or, with ``count``, if its outcome is one of them), else 0."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if count and rows and "outcome" not in rows[0]:
        raise SystemExit(f"{path} has no outcome column: --count needs episodes.csv files written with outcomes")
    return {(r["task"], int(r["episode"])): int(r["outcome"] in count if count else float(r["success"])) for r in rows}


def mcnemar(only_a: int, only_b: int) -> float:
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def shared(runs: list[dict[tuple[str, int], int]], paths: list[str]) -> tuple[list[str], dict[str, list[int]]]:
    """The tasks and, per task, the episode indices every file holds (the same count for every task)."""
    keys = sorted(set.intersection(*(set(r) for r in runs)))
    if not keys:
        raise SystemExit(f"no (task, episode) shared by {', '.join(paths)}: were they evaluated on the same suite?")
    tasks = sorted({t for t, _ in keys})
    E = min(sum(1 for t2, _ in keys if t2 == t) for t in tasks)
    return tasks, {t: sorted(e for t2, e in keys if t2 == t)[:E] for t in tasks}


def main(paths: list[str], count: frozenset = frozenset()) -> None:
    runs = [read(p, count) for p in paths]
    tasks, eps = shared(runs, paths)
    E = len(eps[tasks[0]])
    X = [np.array([[[r[(t, e)] for e in eps[t]] for t in tasks]], dtype=float) for r in runs]  # (1, T, E) each
    names = [chr(ord("A") + i) for i in range(len(paths))]
    for n, p, x in zip(names, paths, X):
        print(f"{n} {100 * x.mean():.1f} %  {p}")
    print(f"({len(tasks)} tasks x {E} episodes, paired)")
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            res = paired(X[i], X[j])
            oa, ob = int(((X[i] == 1) & (X[j] == 0)).sum()), int(((X[j] == 1) & (X[i] == 0)).sum())
            print(f"{names[j]} - {names[i]} = {100 * res['diff']:+.1f} [{100 * res['lo']:+.1f}, {100 * res['hi']:+.1f}]; "
                  f"only {names[i]} {oa}, only {names[j]} {ob}; McNemar p = {mcnemar(oa, ob):.3f}")
    if len(X) > 2:
        rates = np.array([100 * x.mean() for x in X])
        print(f"mean {rates.mean():.1f} %, standard deviation over the {len(X)} files {rates.std(ddof=1):.1f} points")
    sep = " -> " if len(X) == 2 else " | "
    for k, t in enumerate(tasks):
        print(f"  {t}: " + sep.join(f"{int(x[0, k].sum())}/{E}" for x in X))


if __name__ == "__main__":
    files = [a for a in sys.argv[1:] if not a.startswith("--count=")]
    counted = frozenset(o for a in sys.argv[1:] if a.startswith("--count=") for o in a.split("=", 1)[1].split(",") if o)
    if len(files) < 2:
        raise SystemExit(__doc__)
    main(files, counted)
