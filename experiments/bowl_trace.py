"""What a libero-goal policy does with the bowl (issue 21): roll the policy out as the evaluator does (its chunks,
n_exec open loop, w = 1) on one of the bowl tasks, and beside it the scripted demonstrator from the same LIBERO
state. Prints per episode, for each: success, the first close of the gripper (step, the grip site's offset from
the bowl's origin in mm, the hand's yaw and tilt from pointing down in degrees; on the top drawer the first
close is the handle's), how high the bowl was lifted, where it ended relative to the task's target (the plate
or the top drawer's region, cm), the top drawer's joint at the end, and the gripper command every 10 steps
after the close.

Usage: MUJOCO_GL=egl python experiments/bowl_trace.py RUN_DIR N [TASK]
  RUN_DIR: a finished libero-goal training (results/runs/libero-goal/<method>/<key>); TASK: a bowl task
  (default put_the_bowl_on_the_plate; open_the_top_drawer_and_put_the_bowl_inside, put_the_bowl_on_the_stove, ...)
"""
from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


TARGETS = {"put_the_bowl_on_the_plate": "plate_1", "put_the_bowl_on_the_stove": "flat_stove_1_cook_region",
           "put_the_bowl_on_top_of_the_cabinet": "wooden_cabinet_1_top_side",
           "open_the_top_drawer_and_put_the_bowl_inside": "wooden_cabinet_1_top_region"}


def trace(env, act, max_steps: int, target: str) -> str:
    """Run ``act(obs)`` ("reset" first) to the end of the episode; one line of figures."""
    m, d = env.raw.sim.model, env.raw.sim.data
    bid, site = env.raw.obj_body_id["akita_black_bowl_1"], env._arm.eef_site_id["right"]
    q = m.jnt_qposadr[m.joint_name2id("wooden_cabinet_1_top_level")]
    obs, close, success, grip = act("reset"), None, False, []
    z0, lift = float(d.xpos[bid][2]), 0.0
    for t in range(max_steps):
        a = act(obs)
        if a is None:
            break
        if close is None and a[6] > 0:
            r = np.array(d.site_xmat[site]).reshape(3, 3)
            off = 1000 * (np.array(d.site_xpos[site]) - np.array(d.xpos[bid]))
            close = (f"close at {t}, grip - bowl (mm) " + " ".join(f"{v:+.0f}" for v in off)
                     + f", yaw {math.degrees(math.atan2(r[1, 0], r[0, 0])):.0f}, tilt "
                     f"{math.degrees(math.acos(np.clip(-r[2, 2], -1, 1))):.0f}")
        elif close is not None and t % 10 == 0:
            grip.append(f"{t}:{a[6]:+.0f}")
        obs, _, _, truncated, info = env.step(np.clip(a, -1, 1))
        lift = max(lift, float(d.xpos[bid][2]) - z0)
        if info["success"]:
            success = True
            break
        if truncated:
            break
    end = 100 * (np.array(d.xpos[bid]) - env._place(target))
    return (f"{'success' if success else 'fail   '} {t + 1:3d} steps, {close}, lift {100 * lift:.1f} cm, bowl - target "
            f"(cm) {end[0]:+.1f} {end[1]:+.1f} {end[2]:+.1f}, drawer q {float(d.qpos[q]):+.3f}; grip after the close: "
            + " ".join(grip[:12]))


def main(run_dir: str, n: int, task: str = "put_the_bowl_on_the_plate") -> None:
    from bottle_grasp_trace import actors, load_run  # this folder is on sys.path when the script runs

    cfg, policy, suite = load_run(run_dir)
    env = suite.make_env(task)
    for k in range(n):
        pol, demo = actors(env, policy, suite, cfg, task, k)
        print(f"{task} start {k}:\n  policy       {trace(env, pol, suite.max_steps, TARGETS[task])}\n"
              f"  demonstrator {trace(env, demo, suite.max_steps, TARGETS[task])}", flush=True)
    env.close()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else "put_the_bowl_on_the_plate")
