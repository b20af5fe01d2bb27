"""How often LIBERO's scripts still succeed under DART noise: the choice of ``data.demo_noise`` and of the
dimensions it perturbs (``LiberoSuite.demo_noise_dims``, docs/protocol.md).

Usage: MUJOCO_GL=egl python experiments/dart_rates.py SIGMA DIMS N [TASK,TASK,...] [--until=engaged]
  SIGMA  the noise's std in action units (0 = the clean scripts)
  DIMS   the action dimensions perturbed, comma-separated (0-2 the hand's position deltas, 3-5 its
         orientation deltas, 6 the gripper)
  N      attempts per task, from the first N of ``demo_init``'s training starts (seed 0)
  --until=engaged  the noise stops once the task's target is engaged (``data.demo_noise_until``)
Prints each task's successes over its attempts, the seconds they took, and how far the noise moves the hand
from the clean script's path from the same start: the median over the attempts of the largest |noisy - clean|
hand position per axis over the first 40 steps, in cm (the scale of the off-path states the demos then show;
DART (Laskey et al., 2017) sizes the noise to the learner's own errors)."""
from __future__ import annotations

import os
import sys
import time

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


WINDOW = 40  # steps: the approach to the first grasp


def main(argv: list[str]) -> None:
    until = next((a.split("=", 1)[1] for a in argv if a.startswith("--until=")), "end")
    argv = [a for a in argv if not a.startswith("--until=")]
    if len(argv) not in (3, 4):
        sys.exit(__doc__)
    from harness.protocol.registry import make_suite
    from suites.libero_demos import rollout

    suite = make_suite("libero-goal")
    sigma, dims, n = float(argv[0]), tuple(int(x) for x in argv[1].split(",")), int(argv[2])
    tasks = argv[3].split(",") if len(argv) == 4 else suite.task_ids
    unknown = sorted(set(tasks) - set(suite.task_ids))
    if unknown:
        sys.exit(f"unknown task {unknown[0]!r}; tasks: {', '.join(suite.task_ids)}")
    for tid in tasks:
        env, ok, t0, dev = suite.make_env(tid), 0, time.time(), []
        for i in range(n):
            seed, k = suite.demo_init(tid, i, 0)
            ep = rollout(env, tid, seed, k, suite.max_steps, noise=sigma, noise_dims=dims, noise_until=until)
            ok += ep["success_step"] is not None
            if sigma:
                clean = rollout(env, tid, seed, k, suite.max_steps)["obs"]
                t = min(WINDOW, len(clean), len(ep["obs"]))
                dev.append(np.abs(ep["obs"][:t, :3] - clean[:t, :3]).max(0))
        env.close()
        off = "" if not dev else "  hand off the clean path (cm, x y z): " + " ".join(
            f"{100 * v:.2f}" for v in np.median(dev, 0))
        print(f"{tid:50s} {ok}/{n}  {time.time() - t0:.0f} s{off}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
