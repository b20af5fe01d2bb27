"""How well a trained policy reproduces its own training demos, per action dimension and per time in the
demo (issue 21, robosuite-pick4): the mean |predicted chunk - demo chunk| of the first chunk predicted
from step t of each training demo, for t in TIMES, and at t = 0 again with another task's instruction
(does the instruction change the first chunk?). Errors are in the suite's action units (robosuite:
[-1, 1] per dimension).

With ``posterior`` (MT-ACT only), each first chunk is decoded twice: from z = 0, as at inference, and from
the CVAE posterior's mean given the demo's own chunk, which sees the target: where the second error is
far below the first, the decision is carried by z in training and is not learnt from (o, c).

The last line looks at the first yaw command alone (action dimension 5, robosuite's wrist turn): over the
demos whose first yaw command is clear of zero (|a| > 0.5), the share where the policy's first command has
the demonstrator's sign, and the mean |command| of each: a policy that averages the two turns has a small
|command|, one that turns the wrong way has the demonstrator's size and the other sign.

Usage: experiments/first_chunk_error.py RUN_DIR [MAX_DEMOS] [posterior]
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

from harness.protocol.registry import make_suite  # noqa: E402
from harness.stages.pipeline import ensure_demos, load_policy  # noqa: E402
from methods.base import Guidance  # noqa: E402

TIMES = (0, 40, 80)


def errors(policy, episodes, t: int, tasks=None, posterior: bool = False) -> np.ndarray:
    eps = [e for e in episodes if len(e.actions) >= t + policy.cfg.data.horizon]
    obs = np.stack([e.obs[t] for e in eps])
    tasks = tasks or [e.task_id for e in eps]
    target = np.stack([e.actions[t:t + policy.cfg.data.horizon] for e in eps])
    if posterior:  # MT-ACT's decoder from the posterior mean of z given the target chunk
        m = policy.method
        o = policy.obs_batch(obs)
        txt = policy.text[[policy.task_ids.index(k) for k in tasks[:len(eps)]]]
        with torch.no_grad():
            mu, _ = m.posterior(o, torch.as_tensor(policy.norm.act(target), dtype=torch.float32))
            chunks = policy.norm.unact(m.decode(mu, o, txt).numpy())
    else:
        gens = [torch.Generator().manual_seed(i) for i in range(len(eps))]
        chunks = policy.act(obs, tasks[:len(eps)], Guidance(), gens)
    return np.abs(chunks - target).mean((0, 1))


def first_yaw(policy, episodes, dim: int = 5) -> tuple[int, float, float, float, float]:
    """(demos with a clear first turn, share turned the demonstrator's way, mean |demo|, mean |policy|, and the
    R^2 of the policy's first command as a predictor of the demonstrator's over all demos)."""
    obs = np.stack([e.obs[0] for e in episodes])
    gens = [torch.Generator().manual_seed(i) for i in range(len(episodes))]
    pred = policy.act(obs, [e.task_id for e in episodes], Guidance(), gens)[:, 0, dim]
    demo = np.array([e.actions[0, dim] for e in episodes])
    clear = np.abs(demo) > 0.5
    r2 = 1.0 - float(((pred - demo) ** 2).sum() / max(((demo - demo.mean()) ** 2).sum(), 1e-12))
    return (int(clear.sum()), float((np.sign(pred[clear]) == np.sign(demo[clear])).mean()),
            float(np.abs(demo[clear]).mean()), float(np.abs(pred[clear]).mean()), r2)


def main(run_dir: str, max_demos: int = 400, posterior: bool = False) -> None:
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
    if policy.cfg.data.suite.startswith("robosuite-"):
        n, agree, d, q, r2 = first_yaw(policy, episodes)
        print(f"  t =   0, the first yaw command: {n} demos turn clearly (|a| > 0.5); the policy turns their way in "
              f"{100 * agree:.0f} %; mean |command| demonstrator {d:.2f}, policy {q:.2f}; R2 of the policy's "
              f"command against the demonstrator's, all demos: {r2:.2f}")
    if posterior:
        policy.method.eval()
        for t in TIMES:
            print(f"  t = {t:3d}, z from the posterior given the demo's chunk: {errors(policy, episodes, t, posterior=True)}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400, "posterior" in sys.argv[3:])
