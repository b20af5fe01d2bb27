"""Whether two demo caches hold the same demos (issue 21: a suite version that changes no demonstrator
decision, or a larger cache whose first demos per task should be a smaller one's): per task, the first
min(n_a, n_b) demos' lengths, observations and actions compared bit for bit.

Usage: experiments/same_demos.py A.npz B.npz   (demo caches: <results>/cache/demos/*.npz, `harness demos`)
Exit status 0 when every task's shared prefix is equal, 1 otherwise.
"""
from __future__ import annotations

import sys

import numpy as np


def per_task(path: str) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """{task: [(obs, actions) per demo, in cache order]} of the demo cache at ``path``."""
    z = np.load(path)
    obs, actions = z["obs"], z["actions"]  # each read of an .npz entry decompresses it: once
    offsets = np.concatenate([[0], np.cumsum(z["lengths"])])
    out: dict[str, list] = {}
    for i, task in enumerate(z["task_ids"].tolist()):
        sl = slice(offsets[i], offsets[i + 1])
        out.setdefault(task, []).append((obs[sl], actions[sl]))
    return out


def main(a: str, b: str) -> int:
    da, db = per_task(a), per_task(b)
    same = set(da) == set(db)
    for task in sorted(set(da) | set(db)):
        xa, xb = da.get(task, []), db.get(task, [])
        n = min(len(xa), len(xb))
        equal = n > 0 and all(np.array_equal(oa, ob) and np.array_equal(aa, ab) for (oa, aa), (ob, ab) in zip(xa[:n], xb[:n]))
        same &= equal
        print(f"{task}: the first {n} demos {'equal' if equal else 'differ'} ({len(xa)} in A, {len(xb)} in B)")
    print("same demos" if same else "different demos")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
