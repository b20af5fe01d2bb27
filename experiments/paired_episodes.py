"""B - A on the episodes two evaluations share (task, episode index: the same initial states), for cells
``harness compare`` cannot name apart (another train.steps, eval.n_exec, data version, demo count):

    python experiments/paired_episodes.py A/episodes.csv B/episodes.csv

Prints each file's success, the paired difference with ``harness.protocol.stats.paired``'s stratified bootstrap
interval, the discordant pairs (only A, only B) and McNemar's exact two-sided p on them.
"""
from __future__ import annotations

import csv
import math
import sys

import numpy as np

from harness.protocol.stats import paired


def read(path: str) -> dict[tuple[str, int], int]:
    with open(path, newline="") as f:
        return {(r["task"], int(r["episode"])): int(float(r["success"])) for r in csv.DictReader(f)}


def mcnemar(only_a: int, only_b: int) -> float:
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def main(a_path: str, b_path: str) -> None:
    a, b = read(a_path), read(b_path)
    keys = sorted(set(a) & set(b))
    if not keys:
        raise SystemExit(f"no shared (task, episode) between {a_path} and {b_path}: were they evaluated on the same suite?")
    tasks = sorted({t for t, _ in keys})
    E = min(sum(1 for t2, _ in keys if t2 == t) for t in tasks)
    eps = {t: sorted(e for t2, e in keys if t2 == t)[:E] for t in tasks}
    A = np.array([[[a[(t, e)] for e in eps[t]] for t in tasks]], dtype=float)
    B = np.array([[[b[(t, e)] for e in eps[t]] for t in tasks]], dtype=float)
    res = paired(A, B)
    oa, ob = int(((A == 1) & (B == 0)).sum()), int(((B == 1) & (A == 0)).sum())
    print(f"A {100 * A.mean():.1f} %  B {100 * B.mean():.1f} %  ({len(tasks)} tasks x {E} episodes, paired)")
    print(f"B - A = {100 * res['diff']:+.1f} [{100 * res['lo']:+.1f}, {100 * res['hi']:+.1f}]; only A {oa}, only B {ob}; "
          f"McNemar p = {mcnemar(oa, ob):.3f}")
    for i, t in enumerate(tasks):
        print(f"  {t}: {int(A[0, i].sum())}/{E} -> {int(B[0, i].sum())}/{E}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2])
