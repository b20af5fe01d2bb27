"""Where libero-goal's top-drawer demonstrator fails (issue 21): its script from the first N training starts
(``demo_init``, seed 0) or evaluation states, one line per start: success, the bowl's start relative to the
cabinet (m), how high the bowl was ever lifted, the drawer joint at the end, and the step each phase began
(the 300-step budget ends the episode where a phase is missing).

Usage: MUJOCO_GL=egl python experiments/top_drawer_phases.py N [demo|eval] [--slide]
  --slide: the slide variant (``top_drawer_and_bowl(phi=0.35, slide_margin=0.015)``, tried as version 6 and
  not kept: docs/results.md) instead of the suite's script.
"""
from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

TASK = "open_the_top_drawer_and_put_the_bowl_inside"


def main(n: int, kind: str = "demo", slide: bool = False) -> None:
    from harness.protocol.registry import make_suite
    from suites.libero_demos import SCRIPTS, top_drawer_and_bowl

    suite = make_suite("libero-goal")
    env = suite.make_env(TASK)
    m = env.raw.sim.model
    joint, bowl, cabinet = (m.joint_name2id("wooden_cabinet_1_top_level"), m.body_name2id("akita_black_bowl_1_main"),
                            m.body_name2id("wooden_cabinet_1_base"))
    ok = 0
    for i in range(n):
        seed, k = suite.demo_init(TASK, i, 0) if kind == "demo" else suite.eval_init(TASK, i)
        env.reset(seed=seed, options={"init_index": k})
        d = env.raw.sim.data
        script = top_drawer_and_bowl(env, phi=0.35, slide_margin=0.015) if slide else SCRIPTS["libero-goal"](env, TASK)
        b0, starts, lift, success = np.array(d.xpos[bowl]), {}, 0.0, None
        for t in range(suite.max_steps):
            a = script.action()
            if a is None:
                break
            if script.i < len(script.phases):
                starts.setdefault(f"{script.i}:{script.phases[script.i].name}", t)
            _, _, _, truncated, info = env.step(a)
            lift = max(lift, float(d.xpos[bowl][2] - b0[2]))
            if info["success"] and success is None:
                success = t + 1
            if truncated:
                break
        ok += success is not None
        rel = b0 - np.array(d.xpos[cabinet])
        print(f"{kind} {i:2d} {'success' if success else 'fail   '} bowl from cabinet x y {rel[0]:+.3f} {rel[1]:+.3f}, "
              f"lifted {100 * lift:4.1f} cm, drawer q {float(d.qpos[m.jnt_qposadr[joint]]):+.3f}; phases from step: "
              + " ".join(f"{p}@{s}" for p, s in starts.items()), flush=True)
    print(f"{ok}/{n} succeed")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--slide"]
    main(int(args[0]), args[1] if len(args) > 1 else "demo", "--slide" in sys.argv)
