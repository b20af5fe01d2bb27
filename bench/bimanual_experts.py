"""Measure the scripted two-arm robosuite experts of suites/robosuite_bimanual_experts.py.

    MUJOCO_GL=egl .venv/bin/python bench/bimanual_experts.py --episodes 10 [--tasks TwoArmLift,...] [-v]
    MUJOCO_GL=egl .venv/bin/python bench/bimanual_experts.py --check-repro

Runs each task's expert on seeds 100..100+N−1 (state only, no rendering), one env per task made once
(``hard_reset=False``, reseeded before every reset), until the script has ``finished``; success is
robosuite's check on the final state. Prints per task: successes/N, mean steps per episode, mean wall
(and CPU) seconds per episode (reset + rollout) and ms per control step (rollout only).

``--check-repro`` runs seed 103 of each task, then seed 104, then 103 again in the same process and
compares the md5 of the final ``qpos`` bytes of the two seed-103 runs.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from suites.robosuite_bimanual_experts import (  # noqa: E402
    TASKS,
    check_success,
    engaged,
    engaged_state,
    make_expert,
)
from suites.robosuite_suites import reseed  # noqa: E402

MAX_STEPS = 2000


def make_env(task: str):
    import robosuite

    return robosuite.make(task, robots=["Panda", "Panda"], env_configuration="parallel",
                          has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
                          control_freq=20, horizon=2000, ignore_done=True, hard_reset=False, seed=0)


def run_episode(task: str, env, seed: int) -> dict:
    w0, c0 = time.perf_counter(), time.process_time()
    reseed(env, seed)
    env.reset()
    state = engaged_state(task, env)
    expert = make_expert(task, env)
    w1 = time.perf_counter()
    first_success = first_engaged = None
    steps = 0
    while not expert.finished and steps < MAX_STEPS:
        a = expert.act()
        assert a.shape == (env.action_dim,) and a.dtype == np.float64 and np.all(np.abs(a) <= 1.0)
        env.step(a)
        steps += 1
        if first_success is None and check_success(task, env):
            first_success = steps
        if first_engaged is None and engaged(task, env, state):
            first_engaged = steps
    w2, c2 = time.perf_counter(), time.process_time()
    return {"seed": seed, "success": check_success(task, env), "steps": steps, "wall": w2 - w0,
            "cpu": c2 - c0, "ms_step": 1e3 * (w2 - w1) / max(steps, 1), "first_success": first_success,
            "first_engaged": first_engaged, "qpos_md5": hashlib.md5(env.sim.data.qpos.tobytes()).hexdigest()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed0", type=int, default=100)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--check-repro", action="store_true", help="seed 103 twice (104 in between), compare qpos md5")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per episode")
    args = ap.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]

    if args.check_repro:
        ok = True
        for task in tasks:
            env = make_env(task)
            a, _, b = (run_episode(task, env, s) for s in (103, 104, 103))
            same = a["qpos_md5"] == b["qpos_md5"]
            ok &= same
            print(f"{task}: seed 103 md5 {a['qpos_md5']} / {b['qpos_md5']} -> {'identical' if same else 'DIFFERENT'}")
            env.close()
        raise SystemExit(0 if ok else 1)

    seeds = range(args.seed0, args.seed0 + args.episodes)
    print(f"## scripted two-arm experts, seeds {seeds.start}..{seeds.stop - 1}, success on the final state")
    print("| task | success | steps/episode | s/episode wall (CPU) | ms/step | first success step | first engaged step |")
    print("|---|---|---|---|---|---|---|")
    for task in tasks:
        t0 = time.perf_counter()
        env = make_env(task)
        t_make = time.perf_counter() - t0
        res = []
        for s in seeds:
            r = run_episode(task, env, s)
            res.append(r)
            if args.verbose:
                print(f"  {task} seed {s}: success={r['success']} steps={r['steps']} wall={r['wall']:.1f}s "
                      f"first_success={r['first_success']} first_engaged={r['first_engaged']}", flush=True)
        env.close()
        n_ok = sum(r["success"] for r in res)
        fs = [r["first_success"] for r in res if r["first_success"] is not None]
        fe = [r["first_engaged"] for r in res if r["first_engaged"] is not None]
        fmt = lambda v: f"{min(v)}-{max(v)}" if v else "-"  # noqa: E731
        print(f"| {task} | {n_ok}/{len(res)} | {np.mean([r['steps'] for r in res]):.0f} | "
              f"{np.mean([r['wall'] for r in res]):.2f} ({np.mean([r['cpu'] for r in res]):.2f}) | "
              f"{np.mean([r['ms_step'] for r in res]):.1f} | {fmt(fs)} | {fmt(fe)} |  (make {t_make:.1f}s)", flush=True)


if __name__ == "__main__":
    main()
