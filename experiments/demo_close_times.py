"""When the scripted demos first close the gripper (issue 21): per demo cache, the first step whose gripper
command (the last action dimension) is positive, as a median and 10-90 % range over the demos, per task, and
the share at or after a step (default 80, robosuite-pick4's PHASE_STEPS, where a phase that has not reached
its waypoint gives up: a close there is a counted step, not an observed one).

Usage: experiments/demo_close_times.py CACHE.npz [CACHE.npz ...] [--after 80]
  CACHE.npz: a demo cache, <results>/cache/demos/<suite>-v<version>-seed<seed>-n<n>.npz (`harness demos`)
"""
from __future__ import annotations

import argparse

import numpy as np


def first_closes(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(task id, first step with a positive gripper command) per demo of the cache at ``path``."""
    z = np.load(path)
    lengths, actions = z["lengths"], z["actions"]
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    first = np.array([int(np.argmax(actions[offsets[i]:offsets[i + 1], -1] > 0)) for i in range(len(lengths))])
    return z["task_ids"], first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("caches", nargs="+")
    ap.add_argument("--after", type=int, default=80)
    args = ap.parse_args()
    for path in args.caches:
        tasks, first = first_closes(path)
        lo, hi = np.percentile(first, [10, 90])
        per_task = ", ".join(f"{t} {int(np.median(first[tasks == t]))}" for t in dict.fromkeys(tasks.tolist()))
        print(f"{path}: {len(first)} demos, first close at a median step {np.median(first):.0f} "
              f"(10-90 %: {lo:.0f}-{hi:.0f}), {100 * np.mean(first >= args.after):.0f} % at or after step "
              f"{args.after}; median per task: {per_task}")


if __name__ == "__main__":
    main()
