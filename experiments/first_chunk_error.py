"""How well a trained policy reproduces its own training demos, per action dimension and per time in the
demo (issue 21, robosuite-pick4): the mean |predicted chunk - demo chunk| of the first chunk predicted
from step t of each training demo, for t in TIMES, and at t = 0 again with another task's instruction
(does the instruction change the first chunk?). Errors are in the suite's action units (robosuite:
[-1, 1] per dimension).

With ``posterior`` (MT-ACT only), each first chunk is decoded twice: from z = 0, as at inference, and from
the CVAE posterior's mean given the demo's own chunk, which sees the target: where the second error is
far below the first, the decision is carried by z in training and is not learnt from (o, c).

On suites whose demos are paired (robosuite-pick4: demo i of every task starts from the same state), the
"instruction's grip" line compares, on the starts with a demo of every task, how far each task's first demo
chunk lies from their mean over the tasks with how far the policy's first chunk under each task's instruction
lies from its mean: a ratio near 1 follows the instruction, near 0 gives every instruction one averaged chunk.

The last lines look at the yaw command alone (action dimension 5, robosuite's wrist turn) at each of the
first steps t in YAW_TIMES: over the demos whose yaw command at t is clear of zero (|a| > 0.5), the share
where the policy's first command from step t has the demonstrator's sign, and the mean |command| of each
(a policy that averages the two turns has a small |command|, one that turns the wrong way has the
demonstrator's size and the other sign), and the R^2 over all demos. From step 1 on, the arm's own first
motion is in the observation (its wrist has left the start pose one way or the other), so a policy that
copies its own motion scores there without knowing why: step 0 is the decision.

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
YAW_TIMES = (0, 1, 2, 3)  # the turn's first steps: from step 1 on the arm's own motion shows which way it turns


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


def instruction_grip(policy, episodes) -> tuple[int, np.ndarray, np.ndarray]:
    """On a suite whose demos are paired (robosuite-pick4: demo i of every task starts from the same state),
    the first chunks from each shared start under each task's instruction: (starts with a demo of every task,
    the demos' spread |demo_c - mean over c' of demo_c'| per action dimension, the policy's spread
    |chunk(o, c) - mean over c' of chunk(o, c')|). Their ratio is how much of the difference between the
    tasks' first chunks the instruction moves in the policy: 1 when it follows each task, 0 when it gives
    every instruction the same (an average) chunk."""
    H, ids = policy.cfg.data.horizon, sorted({e.task_id for e in episodes})
    by_start: dict[bytes, dict] = {}
    for e in episodes:
        if len(e.actions) >= H:
            by_start.setdefault(e.obs[0].tobytes(), {})[e.task_id] = e
    groups = [g for g in by_start.values() if len(g) == len(ids)]
    if not groups:
        return 0, np.zeros(0), np.zeros(0)
    demo = np.stack([[g[c].actions[:H] for c in ids] for g in groups])  # (S, C, H, A)
    obs = np.stack([g[c].obs[0] for g in groups for c in ids])
    gens = [torch.Generator().manual_seed(i) for i in range(len(obs))]
    chunks = policy.act(obs, [c for _ in groups for c in ids], Guidance(), gens).reshape(demo.shape)
    spread = lambda x: np.abs(x - x.mean(1, keepdims=True)).mean((0, 1, 2))  # noqa: E731
    return len(groups), spread(demo), spread(chunks)


def text_spread(policy) -> float:
    """The rms per entry of the policy's instruction vectors minus their mean over the suite's tasks (what tells
    the instructions apart; text.scale = "standard" makes it 1)."""
    t = policy.text.numpy()
    return float(np.sqrt(((t - t.mean(0)) ** 2).mean()))


def first_yaw(policy, episodes, t: int = 0, dim: int = 5) -> tuple[int, float, float, float, float]:
    """(demos with a clear turn at step t, share turned the demonstrator's way, mean |demo|, mean |policy|, and
    the R^2 of the policy's first command from step t as a predictor of the demonstrator's over all demos)."""
    obs = np.stack([e.obs[t] for e in episodes])
    gens = [torch.Generator().manual_seed(i) for i in range(len(episodes))]
    pred = policy.act(obs, [e.task_id for e in episodes], Guidance(), gens)[:, 0, dim]
    demo = np.array([e.actions[t, dim] for e in episodes])
    clear = np.abs(demo) > 0.5
    r2 = 1.0 - float(((pred - demo) ** 2).sum() / max(((demo - demo.mean()) ** 2).sum(), 1e-12))
    return (int(clear.sum()), float((np.sign(pred[clear]) == np.sign(demo[clear])).mean()),
            float(np.abs(demo[clear]).mean()), float(np.abs(pred[clear]).mean()), r2)


def main(run_dir: str, max_demos: int = 400, posterior: bool = False) -> None:
    run = Path(run_dir)
    policy = load_policy(run)
    _, episodes, _ = ensure_demos(policy.cfg, run.parents[3], progress=False)
    all_episodes, episodes = episodes, episodes[::max(1, len(episodes) // max_demos)][:max_demos]  # every task
    np.set_printoptions(precision=3, suppress=True, linewidth=160)
    print(f"{run.name}: {policy.cfg.method}, {policy.cfg.train.steps} steps, {len(episodes)} demos")
    for t in TIMES:
        print(f"  t = {t:3d}: mean |chunk - demo| per action dimension {errors(policy, episodes, t)}")
    ids = list(make_suite(policy.cfg.data.suite).task_ids)
    other = {a: ids[(i + 1) % len(ids)] for i, a in enumerate(ids)}
    print(f"  t =   0, another task's instruction: {errors(policy, episodes, 0, [other[e.task_id] for e in episodes])}")
    n, d, q = instruction_grip(policy, all_episodes)
    if n:
        print(f"  t =   0, the instruction's grip on the first chunk ({n} starts with a demo of every task): the "
              f"tasks' demos differ from their mean by {d}, the policy's chunks under the tasks' instructions by "
              f"{q} per action dimension (ratio {q.sum() / max(d.sum(), 1e-12):.2f}); the policy's instruction "
              f"vectors differ from their mean by an rms of {text_spread(policy):.3f} per entry")
    if policy.cfg.data.suite.startswith("robosuite-"):
        for t in YAW_TIMES:
            n, agree, d, q, r2 = first_yaw(policy, episodes, t)
            print(f"  t = {t:3d}, the yaw command: {n} demos turn clearly (|a| > 0.5); the policy turns their way in "
                  f"{100 * agree:.0f} %; mean |command| demonstrator {d:.2f}, policy {q:.2f}; R2 of the policy's "
                  f"command against the demonstrator's, all demos: {r2:.2f}")
    if posterior:
        policy.method.eval()
        for t in TIMES:
            print(f"  t = {t:3d}, z from the posterior given the demo's chunk: {errors(policy, episodes, t, posterior=True)}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400, "posterior" in sys.argv[3:])
