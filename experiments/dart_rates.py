"""How often LIBERO's scripts still succeed under DART noise: the choice of ``data.demo_noise`` and of the
dimensions it perturbs (``LiberoSuite.demo_noise_dims``, docs/protocol.md).

Usage: MUJOCO_GL=egl python experiments/dart_rates.py SIGMA DIMS N [TASK,TASK,...]
  SIGMA  the noise's std in action units (0 = the clean scripts)
  DIMS   the action dimensions perturbed, comma-separated (0-2 the hand's position deltas, 3-5 its
         orientation deltas, 6 the gripper)
  N      attempts per task, from the first N of ``demo_init``'s training starts (seed 0)
Prints each task's successes over its attempts and the seconds they took."""
from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str]) -> None:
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
        env, ok, t0 = suite.make_env(tid), 0, time.time()
        for i in range(n):
            seed, k = suite.demo_init(tid, i, 0)
            ok += rollout(env, tid, seed, k, suite.max_steps, noise=sigma, noise_dims=dims)["success_step"] is not None
        env.close()
        print(f"{tid:50s} {ok}/{n}  {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
