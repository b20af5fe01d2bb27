"""How well a trained policy reproduces its own training demos, per action dimension and per time in the
demo (issue 21, robosuite-pick4): the mean |predicted chunk - demo chunk| of the first chunk predicted
from step t of each training demo, for t in TIMES, and at t = 0 again with another task's instruction
(does the instruction change the first chunk?). Errors are in the suite's action units (robosuite:
[-1, 1] per dimension).

Usage: experiments/first_chunk_error.py RUN_DIR [MAX_DEMOS]
  RUN_DIR: a finished training under a results root (results/runs/<suite>/<method>/<key>); the demos are
  read from that root's cache (the same suite version as the tree that runs this script).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from harness.pipeline import ensure_demos, load_policy  # noqa: E402
from harness.registry import make_suite  # noqa: E402
from methods.base import Guidance  # noqa: E402

TIMES = (0, 40, 80)


def errors(policy, episodes, t: int, tasks=None) -> np.ndarray:
    eps = [e for e in episodes if len(e.actions) >= t + policy.cfg.data.horizon]
    obs = np.stack([e.obs[t] for e in eps])
    tasks = tasks or [e.task_id for e in eps]
    gens = [torch.Generator().manual_seed(i) for i in range(len(eps))]
    chunks = policy.act(obs, tasks[:len(eps)], Guidance(), gens)
    target = np.stack([e.actions[t:t + policy.cfg.data.horizon] for e in eps])
    return np.abs(chunks - target).mean((0, 1))


def main(run_dir: str, max_demos: int = 400) -> None:
    run = Path(run_dir)
    policy = load_policy(run)
    _, episodes, _ = ensure_demos(policy.cfg, run.parents[3], progress=False)
    episodes = episodes[::max(1, len(episodes) // max_demos)][:max_demos]  # every task, evenly
    np.set_printoptions(precision=3, suppress=True, linewidth=160)
    print(f"{run.name}: {policy.cfg.method}, {policy.cfg.train.steps} steps, {len(episodes)} demos")
    for t in TIMES:
        print(f"  t = {t:3d}: mean |chunk - demo| per action dimension {errors(policy, episodes, t)}")
    ids = list(make_suite(policy.cfg.data.suite).task_ids)
    other = {a: ids[(i + 1) % len(ids)] for i, a in enumerate(ids)}
    print(f"  t =   0, another task's instruction: {errors(policy, episodes, 0, [other[e.task_id] for e in episodes])}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400)
