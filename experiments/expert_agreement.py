"""Where a trained policy leaves its demonstrator (issue 21): roll the policy out on a robosuite suite as
the evaluator does (its chunks, n_exec open loop, w = 1) and, at every step, ask the scripted demonstrator
for its action at the same state (DAgger's labelling question; the demonstrator follows the policy's
trajectory, it never acts). Prints, per 20-step window, the mean |policy - demonstrator| of the arm
dimensions and the share of steps whose gripper command has the other sign, then the outcome; then the
demonstrator's phase at the start of each window (on pick4: hover, descend, close, lift, ...), which says
how far along the demonstrator's plan the policy's state is (a policy stuck above the object keeps the
demonstrator in its hover); and, on suites whose observation holds each object's position relative to the
grip site (``object_relative``), per window the horizontal distance (cm) from the grip site to the target
and the nearest object's name: which object the arm heads for. On pick4, every time the policy closes the
gripper (its grip command turns from open to close), the grip site's offset from the target (x, y, z, cm) and
its yaw's error from the nearer of the target's two grasps (degrees): where a missed grasp closed.

Usage: experiments/expert_agreement.py RUN_DIR [EPISODES_PER_TASK] [train]
  RUN_DIR: a finished training (results/runs/<suite>/<method>/<key>); "train": start from the training
  demos' starts (eval.starts = train) instead of the evaluation starts.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from harness.stages import evaluator as ev  # noqa: E402
from harness.stages.pipeline import training_starts  # noqa: E402

WINDOW = 20


def nearest(suite, obs: np.ndarray, task: str) -> str:
    """'<the target's horizontal distance from the grip site, cm>/<the nearest object>' from an observation
    whose object slots end in their position relative to the grip site and name their tasks
    (``slot_tasks``: robosuite-pick4); '' on other suites."""
    if not (getattr(suite, "object_relative", False) and getattr(suite, "slot_tasks", None)):
        return ""
    ids, base, k = list(suite.slot_tasks), suite.arm_dim * suite.n_arms, suite.object_dim
    xy = [np.linalg.norm(obs[base + k * j + k - 3: base + k * j + k - 1]) for j in range(len(ids))]
    return f"{100 * xy[ids.index(task)]:.0f}/{ids[int(np.argmin(xy))]}"


def close_pose(env, task: str) -> str:
    """'<dx>,<dy>,<dz> cm / <yaw error> deg' of the grip site against the target of a pick4 demonstrator
    (``env._expert``, a ``PickPlaceExpert``): the offset from the object's body origin (the demonstrator's
    grasp point) and the yaw error modulo π (the two fingers are symmetric); '' on other suites."""
    expert = getattr(env, "_expert", None)
    if expert is None or not hasattr(expert, "_object"):
        return ""
    from suites.robosuite_pick4_expert import GRASP_YAW, wrap_half_pi

    site, R = expert._site()
    pos, yaw = expert._object()
    err = wrap_half_pi(float(np.arctan2(R[1, 0], R[0, 0])) - yaw - GRASP_YAW[expert.target])
    d = 100 * (site - pos)
    return f"{d[0]:+.1f},{d[1]:+.1f},{d[2]:+.1f} cm / {np.degrees(err):+.0f} deg"


def main(run_dir: str, per_task: int = 2, starts: str = "eval") -> None:
    run = Path(run_dir)
    from harness.stages.pipeline import load_policy

    cfg = load_policy(run).cfg
    ev._init_worker(str(run), {"cfg_weight": 1.0, "critic_lambda": 0.0}, 1, None,
                    starts=training_starts(cfg, run.parents[3]) if starts == "train" else None)
    policy, suite = ev._W["policy"], ev._W["suite"]
    grip = [d for d in range(suite.action_dim) if d not in (suite.demo_noise_dims or ())]
    arm = list(suite.demo_noise_dims or range(suite.action_dim))
    n_exec = cfg.eval.n_exec
    for task in suite.task_ids:
        env = suite.make_env(task)
        for k in range(per_task):
            seed, init = suite.eval_init(task, k)
            obs, info = env.reset(seed=seed, options={"init_index": init})
            exe = ev.ChunkExecutor(n_exec)
            gen = torch.Generator().manual_seed(k)
            arm_err, grip_flip, phases, near, closes, success, turn0 = [], [], [], [], [], False, None
            prev_grip = -1.0
            for t in range(suite.max_steps):
                if exe.needs_plan():
                    exe.push(policy.act(np.asarray(obs)[None], [task], ev.Guidance(), [gen])[0])
                a = np.clip(exe.next(), -1, 1)
                e = env.expert_action()
                if t == 0 and hasattr(env._expert, "yaw"):  # the demonstrator's grasp turn from the start pose
                    _, R0 = env._expert._site()
                    turn0 = float(np.degrees(env._expert.yaw - np.arctan2(R0[1, 0], R0[0, 0])))
                phases.append(str(getattr(env._expert, "phase", "-")))
                near.append(nearest(suite, np.asarray(obs), task))
                arm_err.append(float(np.abs(a[arm] - e[arm]).mean()))
                grip_flip.append(float(np.any(np.sign(a[grip]) != np.sign(e[grip]))))
                if grip and prev_grip <= 0 < a[grip[0]] and (pose := close_pose(env, task)):
                    closes.append(f"t{t} {pose} ({phases[-1]})")
                prev_grip = float(a[grip[0]]) if grip else prev_grip
                obs, _, _, truncated, info = env.step(a)
                if info["success"]:
                    success = True
                    break
                if truncated:
                    break
            w = [f"{np.mean(arm_err[i:i + WINDOW]):.2f}/{np.mean(grip_flip[i:i + WINDOW]):.1f}"
                 for i in range(0, len(arm_err), WINDOW)]
            print(f"{task} {starts} start {k}: {'success' if success else 'fail'} at step {t + 1}; "
                  f"|arm diff| / gripper flips per {WINDOW} steps: {' '.join(w)}", flush=True)
            print(f"  the demonstrator's phase per {WINDOW} steps: {' '.join(phases[::WINDOW])}", flush=True)
            if near[0]:
                print(f"  target's distance (cm) / the nearest object per {WINDOW} steps: {' '.join(near[::WINDOW])}",
                      flush=True)
            if closes:
                print(f"  the policy closes at (grip site - target, yaw error; the demonstrator's phase): "
                      f"{'; '.join(closes)}; the demonstrator's turn from the start: {turn0:+.0f} deg", flush=True)
        env.close()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 2, sys.argv[3] if len(sys.argv) > 3 else "eval")
