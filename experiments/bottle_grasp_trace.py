"""Where a libero-goal policy's wine-bottle grasps go wrong (issue 21): roll the policy out as the evaluator
does (its chunks, n_exec open loop, w = 1) on the two wine-bottle tasks, and beside it the scripted
demonstrator from the same start. Prints per episode, for each of the two: the outcome, the step the gripper
first closes, the grip site's offset from the bottle's neck grasp point (12 cm up the bottle, where the
script closes) at that step, the bottle's largest tilt from upright before the close, and how high the bottle
was lifted.

Usage: experiments/bottle_grasp_trace.py RUN_DIR [EPISODES_PER_TASK] [eval|val|train]
  RUN_DIR: a finished libero-goal training (results/runs/libero-goal/<method>/<key>).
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

TASKS = ("put_the_wine_bottle_on_top_of_the_cabinet", "put_the_wine_bottle_on_the_rack")
NECK = np.array([0.0, 0.0, 0.12])  # the scripts' grasp point over the bottle's origin


def trace(env, act, max_steps: int) -> dict:
    """Run ``act(obs)`` (None: the episode's script) to the end; the grasp's figures."""
    d = env.raw.sim.data
    bid = env.raw.obj_body_id["wine_bottle_1"]
    z0 = float(d.xpos[bid][2])
    site = env._arm.eef_site_id["right"]
    close, offset, tilt, lift, success, t, path = None, None, 0.0, 0.0, False, 0, []
    obs = act("reset")
    for t in range(max_steps):
        a = act(obs)
        if a is None:
            break
        if close is None and t % 8 == 0:
            path.append(np.array(d.site_xpos[site]) - (np.array(d.xpos[bid]) + NECK))
        if close is None and a[6] > 0:
            close = t
            offset = np.array(d.site_xpos[site]) - (np.array(d.xpos[bid]) + NECK)
        if close is None:
            tilt = max(tilt, float(np.degrees(np.arccos(np.clip(d.xmat[bid].reshape(3, 3)[2, 2], -1, 1)))))
        obs, _, _, truncated, info = env.step(np.clip(a, -1, 1))
        lift = max(lift, float(d.xpos[bid][2]) - z0)
        if info["success"]:
            success = True
            break
        if truncated:
            break
    return {"success": success, "steps": t + 1, "close": close, "offset": offset, "tilt": tilt, "lift": lift,
            "path": path}


def line(who: str, r: dict) -> str:
    off = "-" if r["offset"] is None else " ".join(f"{1000 * v:+.0f}" for v in r["offset"])
    return (f"{who} {'success' if r['success'] else 'fail   '} {r['steps']:3d} steps, close at {r['close']}, "
            f"grip - neck (mm) {off}, tilt before close {r['tilt']:.0f} deg, lift {100 * r['lift']:.1f} cm; "
            f"x, y, z every 8 steps before (cm): " + " ".join("%.1f,%.1f,%.1f" % tuple(100 * p) for p in r["path"]))


def actors(env, policy, suite, cfg, task: str, k: int):
    """(policy, demonstrator) for ``trace``, each starting from episode ``k``'s state of ``task`` ("reset"
    resets ``env`` there): the policy as the evaluator runs it (its chunks, ``eval.n_exec`` open loop, w = 1,
    episode k's generator), the task's scripted demonstrator."""
    from suites.libero_demos import SCRIPTS

    seed, init = suite.eval_init(task, k)
    exe, gen = ev.ChunkExecutor(cfg.eval.n_exec), torch.Generator().manual_seed(k)

    def pol(obs):
        if isinstance(obs, str):
            return env.reset(seed=seed, options={"init_index": init})[0]
        if exe.needs_plan():
            exe.push(policy.act(np.asarray(obs)[None], [task], ev.Guidance(), [gen])[0])
        return exe.next()

    script = []

    def demo(obs):
        if isinstance(obs, str):
            o = env.reset(seed=seed, options={"init_index": init})[0]
            script[:] = [SCRIPTS["libero-goal"](env, task)]
            return o
        return script[0].action()

    return pol, demo


def load_run(run_dir: str, starts: str = "eval"):
    """(cfg, policy, suite) of a finished training, loaded as an evaluation worker loads it (``starts``:
    eval, val or train, ``eval.starts``)."""
    from harness.stages.pipeline import load_policy

    run = Path(run_dir)
    cfg = load_policy(run).cfg
    ev._init_worker(str(run), {"cfg_weight": 1.0, "critic_lambda": 0.0}, 1, None,
                    starts=training_starts(cfg, run.parents[3], starts) if starts != "eval" else None)
    return cfg, ev._W["policy"], ev._W["suite"]


def main(run_dir: str, per_task: int = 10, starts: str = "eval") -> None:
    cfg, policy, suite = load_run(run_dir, starts)
    for task in TASKS:
        env = suite.make_env(task)
        for k in range(per_task):
            pol, demo = actors(env, policy, suite, cfg, task, k)
            print(f"{task} start {k}:\n  {line('policy      ', trace(env, pol, suite.max_steps))}\n"
                  f"  {line('demonstrator', trace(env, demo, suite.max_steps))}", flush=True)
        env.close()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 10, sys.argv[3] if len(sys.argv) > 3 else "eval")
