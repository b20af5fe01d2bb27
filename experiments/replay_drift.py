"""How far a replay of a suite's cached demos drifts when it steps the stored float32 actions instead of the
demonstrator's own (float64) actions (docs/vision.md, "Demo images are rendered once and cached").

For the first K demos of every task: the largest |state - demo state| over the replay of the stored actions,
and the step where it occurs; beside it, the same for a replay that re-runs the demonstrator
(``harness.stages.pipeline.replay_demonstrator``, what the image cache does), which must be 0.

Usage: experiments/replay_drift.py ROOT SUITE N_DEMOS [K]   (e.g. results/lg_powered libero-goal 50 1)
  ROOT: a results root whose cache holds the suite's scripted demos (`harness demos --suite SUITE --n N_DEMOS`).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from harness.protocol.config import resolve  # noqa: E402
from harness.stages.pipeline import ensure_demos, replay_demonstrator  # noqa: E402


def drift(suite, env, e, rerun: bool) -> tuple[float, int]:
    obs, _ = env.reset(seed=e.start[0], options={"init_index": e.start[1]})
    demo = replay_demonstrator(suite, env, e) if rerun else None
    worst, at = 0.0, 0
    for t, a in enumerate(e.actions):
        d = float(np.abs(np.asarray(obs["state"] if isinstance(obs, dict) else obs, np.float32) - e.obs[t]).max())
        if d > worst:
            worst, at = d, t
        if t + 1 < len(e.actions):
            obs, *_ = env.step(demo(t, a) if demo else a)
    return worst, at


def main(root: str, suite_name: str, n: int, k: int = 1) -> None:
    cfg = resolve("cpu", overrides=[f"data.suite={suite_name}", f"data.n_demos={n}"])
    suite, episodes, _ = ensure_demos(cfg, Path(root), progress=False)
    envs, seen = {}, {}
    print(f"{suite.name}: the first {k} demo(s) of each task, largest |state - demo state| over the replay")
    print("| task | steps | stored float32 actions (at step) | demonstrator re-run |")
    print("|---|---|---|---|")
    for e in episodes:
        if seen.get(e.task_id, 0) >= k:
            continue
        seen[e.task_id] = seen.get(e.task_id, 0) + 1
        env = envs.setdefault(e.task_id, suite.make_env(e.task_id))
        (d, at), (d2, _) = drift(suite, env, e, False), drift(suite, env, e, True)
        print(f"| {e.task_id} | {len(e.actions)} | {d:.2e} ({at}) | {d2:.1e} |", flush=True)
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]) if len(sys.argv) > 4 else 1)
