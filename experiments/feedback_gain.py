"""Does a policy act on the small offsets its demonstrator corrects? (issue 21, libero-goal)

The scripted demonstrators move the hand by GAIN * (target - hand) (``suites.libero_demos.GAIN`` = 10), so
at a demo's first step the arm command is an exact linear function of where the grasped object lies from
the hand. This fits, per task and per axis, the slope of that command on the object's offset from the hand
over the training demos' first states, for the demonstrator's recorded action and for the policy's first
predicted action on the same states (teacher-forced: the policy reads the demo's state and instruction).
A policy that learnt the feedback has the demonstrator's slope (10) and R^2 near 1; one that learnt the
average approach has a slope near 0. Tasks whose demo moves no object are skipped. For a token method
(VQActFlow, Discrete Policy, VQ-BeT's tokenizer) one more column: the demonstrator's own first chunk through
the policy's tokenizer (normalise, encode, nearest codes, decode: the tokens ceiling's codec), so a slope the
codes cannot carry is told apart from one the policy did not learn.

Usage: experiments/feedback_gain.py RUN_DIR [DEMO_CACHE.npz]
  RUN_DIR: a finished libero-goal training (results/runs/libero-goal/<method>/<key>); DEMO_CACHE: the demo
  file it trained on, when it is not the current suite version's (results/cache/demos/<name>.npz).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from harness.stages.ceiling import TokenCodec  # noqa: E402
from harness.stages.data import split_episodes  # noqa: E402
from harness.stages.pipeline import ensure_demos, load_policy  # noqa: E402
from methods.base import Guidance  # noqa: E402
from suites.base import Episode  # noqa: E402
from suites.libero_demos import GAIN  # noqa: E402

POS, POSE = 18, 9  # libero state: proprioception (hand position first), then a 9-d pose per object


def fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Slope and R^2 of y ~ a x + b."""
    a, b = np.polyfit(x, y, 1)
    r2 = 1.0 - ((a * x + b - y) ** 2).sum() / max(((y - y.mean()) ** 2).sum(), 1e-12)
    return float(a), float(r2)


def load_cache(path: Path) -> list[Episode]:
    with np.load(path, allow_pickle=False) as z:
        tasks, lengths, obs, actions, starts = (z[k] for k in ("task_ids", "lengths", "obs", "actions", "starts"))
    off = np.concatenate([[0], np.cumsum(lengths)])
    return [Episode(str(t), obs[a:b], actions[a:b], True, start=tuple(s))
            for t, a, b, s in zip(tasks, off[:-1], off[1:], starts)]


def main(run_dir: str, cache: str | None = None) -> None:
    run = Path(run_dir)
    policy = load_policy(run)
    cfg = policy.cfg
    episodes = load_cache(Path(cache)) if cache else ensure_demos(cfg, run.parents[3], progress=False)[1]
    train, _ = split_episodes(episodes, cfg.data.val_every)
    print(f"{run.name}: {cfg.method}, {cfg.train.steps} steps, {len(train)} training demos")
    tok = getattr(policy.method, "tokenizer", None)
    codec = TokenCodec(tok, policy.norm) if tok is not None else None
    print(f"{'task':44s} axis  start offset std (cm)  demonstrator slope, R2   policy slope, R2   |policy - demo|"
          + ("   demo through the tokenizer: slope, R2" if codec else ""))
    fed = []  # (policy slope, R^2) on the axes where the demonstrator's slope is its GAIN
    for task in dict.fromkeys(e.task_id for e in train):
        eps = [e for e in train if e.task_id == task]
        first, last = np.stack([e.obs[0] for e in eps]), np.stack([e.obs[-1] for e in eps])
        n_pose = (first.shape[1] - POS) // POSE
        moved = [np.abs(last[:, POS + POSE * k:POS + POSE * k + 3] - first[:, POS + POSE * k:POS + POSE * k + 3]).mean()
                 for k in range(n_pose)]
        k = int(np.argmax(moved))
        if moved[k] < 0.02:
            continue
        rel = first[:, POS + POSE * k:POS + POSE * k + 3] - first[:, 0:3]
        demo = np.stack([e.actions[0] for e in eps])
        gens = [torch.Generator().manual_seed(i) for i in range(len(eps))]
        pred = policy.act(first, [task] * len(eps), Guidance(), gens)[:, 0]
        keep = np.array([len(e.actions) >= cfg.data.horizon for e in eps])  # demos with a whole first chunk
        coded = np.stack([codec(e.actions[:cfg.data.horizon])[0] for e, k in zip(eps, keep) if k]) if codec else None
        for d, axis in enumerate("xyz"):
            (da, dr), (pa, pr) = fit(rel[:, d], demo[:, d]), fit(rel[:, d], pred[:, d])
            line = (f"{task[:44]:44s} {axis}     {100 * rel[:, d].std():5.2f}               {da:6.2f}, {dr:.3f}"
                    f"          {pa:6.2f}, {pr:.3f}       {np.abs(pred[:, d] - demo[:, d]).mean():.3f}")
            if coded is not None:
                ta, tr = fit(rel[keep, d], coded[:, d])
                line += f"              {ta:6.2f}, {tr:.3f}"
            print(line, flush=True)
            if abs(da - GAIN) < 0.01:
                fed.append((pa, pr))
    if fed:
        slope, r2 = np.mean(fed, axis=0)
        print(f"over the {len(fed)} axes where the demonstrator's slope is {GAIN:g}: the policy's mean slope {slope:.2f}, "
              f"mean R2 {r2:.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
