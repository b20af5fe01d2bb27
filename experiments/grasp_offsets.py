"""Where a trained policy closes its gripper against where its demonstrator does (issue 21's libero-goal
failures: "timeout" episodes whose target object never moved). For each evaluation episode of the named
tasks, the policy runs exactly as in its evaluation (``evaluator.run_group``, the same starts, generators
and rows: the outcome is checked against the evaluation's episodes.csv when one is given), and the
scripted demonstrator runs closed loop from the same start. Prints, per episode, the hand's position
relative to the task's first target object (LIBERO's BDDL goal) at the first step the gripper is
commanded closed, for the policy and for the demonstrator, and the object's largest displacement.

Usage: experiments/grasp_offsets.py RUN_DIR TASK[,TASK...] [EPISODES] [EVAL_DIR]
"""
from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from harness.stages import evaluator as ev  # noqa: E402


class Trace:
    """An evaluator observer that keeps the hand, the gripper command and the target object per step."""

    def __init__(self):
        self.eef, self.grip, self.obj = [], [], []

    def reset(self, env, obs, info) -> None:
        self.env, self.name = env, env.targets[0][1]
        self.start = env._place(self.name)
        self.obj.append(self.start)
        self.eef.append(np.asarray(info["ee_pos"]))

    def plan(self, step, chunk, trace) -> None:
        pass

    def step(self, t, env, obs, action, info) -> None:
        self.eef.append(np.asarray(info["ee_pos"]))
        self.grip.append(float(action[6]))
        self.obj.append(env._place(self.name))


def first_close(tr) -> tuple[int, np.ndarray] | None:
    """(step, hand - object at that step) of the first closed-gripper command, or None."""
    for t, g in enumerate(tr.grip):
        if g > 0:
            return t, tr.eef[t] - tr.obj[t]
    return None


def demonstrator(suite, task: str, seed: int, init: int) -> Trace:
    env = suite.make_env(task)
    obs, info = env.reset(seed=seed, options={"init_index": init})
    tr = Trace()
    tr.reset(env, obs, info)
    demo = suite.demonstrator(env, task, seed)
    for t in range(suite.max_steps):
        a = demo.act()
        if a is None:
            break
        obs, _, _, truncated, info = env.step(np.clip(a, -1, 1))
        tr.step(t, env, obs, a, info)
        if info["success"] or truncated:
            break
    tr.success = bool(info["success"])
    return tr


def fmt(v) -> str:
    return "none" if v is None else f"step {v[0]:3d} at ({100 * v[1][0]:+5.1f}, {100 * v[1][1]:+5.1f}, {100 * v[1][2]:+5.1f}) cm"


def main(run_dir: str, tasks: str, episodes: int = 10, eval_dir: str | None = None) -> None:
    from harness.stages.pipeline import load_policy

    run = Path(run_dir)
    cfg = load_policy(run).cfg
    ev._init_worker(str(run), {"cfg_weight": 1.0, "critic_lambda": 0.0}, 1, None)
    suite = ev._W["suite"]
    want = {}
    if eval_dir:
        with open(Path(eval_dir) / "episodes.csv") as f:
            want = {(r["task"], int(r["episode"])): r["outcome"] for r in csv.DictReader(f)}
    base = {"suite": suite.name, "method": cfg.method}
    for task in tasks.split(","):
        for e in range(episodes):
            tr = Trace()
            row = ev.run_group([(task, e)], cfg.eval.n_exec, cfg.eval.temporal_ensemble, cfg.eval.seed, base, [tr])[0]
            if want and want.get((task, e)) != row["outcome"]:
                raise RuntimeError(f"{task} episode {e}: {row['outcome']} here, {want.get((task, e))} in {eval_dir}")
            seed, init = suite.eval_init(task, e)
            dm = demonstrator(suite, task, seed, init)
            moved = max(float(np.linalg.norm(p - tr.start)) for p in tr.obj)
            near = min(float(np.linalg.norm(p - o - (first_close(dm) or (0, 0))[1])) for p, o in zip(tr.eef, tr.obj))
            print(f"{task} ep {e}: policy {row['outcome']:>12} close {fmt(first_close(tr))}, object moved "
                  f"{100 * moved:4.1f} cm, nearest the demonstrator's grasp {100 * near:4.1f} cm | demonstrator "
                  f"{'success' if dm.success else 'fail'} close {fmt(first_close(dm))}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 10,
         sys.argv[4] if len(sys.argv) > 4 else None)
