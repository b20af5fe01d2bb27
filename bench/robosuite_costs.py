"""What the robosuite suites cost on this machine, and how good their scripted demonstrators are.

    MUJOCO_GL=egl python bench/robosuite_costs.py [--suite robosuite-pick4] [--episodes 10] [--steps 100]

Per task: env build (s), reset (ms), ms per env step with state observations and with one 128x128
camera (random actions in [-0.3, 0.3], grippers open; the env's step includes its info: success,
grasp and contact checks), then the demonstrator on evaluation starts 0..N-1 (``Suite.eval_init``): its
success rate, its mean steps to the first success (or to its end) and seconds per episode
(``expert_rollout`` stopping at the first success: a demo adds 10 steps after it). Wall-clock medians; CPU time beside them. On a loaded machine the
times are upper bounds (the load average is printed).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _step_ms(env, action_dim: int, steps: int, seed: int) -> tuple[float, float]:
    """(median wall ms, mean CPU ms) per ``env.step`` over ``steps`` random actions."""
    rng = np.random.default_rng(0)
    env.reset(seed=seed, options={"init_index": 0})
    walls, c0 = [], time.process_time()
    for _ in range(steps):
        a = rng.uniform(-0.3, 0.3, action_dim)
        a[6::7] = -1.0  # grippers open
        t = time.perf_counter()
        env.step(a)
        walls.append(time.perf_counter() - t)
    return 1e3 * statistics.median(walls), 1e3 * (time.process_time() - c0) / steps


def measure(suite_name: str, episodes: int, steps: int, camera: bool) -> list[dict]:
    from harness.protocol.registry import make_suite
    from suites.robosuite_suites import expert_rollout

    suite = make_suite(suite_name)
    rows = []
    for tid in suite.task_ids:
        r: dict = {"task": tid}
        t = time.perf_counter()
        env = suite.make_env(tid)
        r["build_s"] = time.perf_counter() - t
        seed, _ = suite.eval_init(tid, 0)
        resets = []
        for i in range(3):
            t = time.perf_counter()
            env.reset(seed=seed + i, options={"init_index": i})
            resets.append(time.perf_counter() - t)
        r["reset_ms"] = 1e3 * statistics.median(resets)
        r["step_ms"], r["step_cpu_ms"] = _step_ms(env, suite.action_dim, steps, seed)
        ok, lengths, secs = 0, [], []
        for i in range(episodes):
            s, k = suite.eval_init(tid, i)
            ep = expert_rollout(env, s, k, suite.max_steps, tail=None)
            ok += ep["success_step"] is not None
            lengths.append(ep["steps"])
            secs.append(ep["seconds"])
        r.update(success=ok, episodes=episodes, demo_steps=statistics.fmean(lengths), demo_s=statistics.fmean(secs))
        env.close()
        if camera:
            cam = suite.cameras[0]
            env = suite.make_env(tid, cameras=(cam,), image_size=128)
            r["camera"] = cam
            r["step_cam_ms"], r["step_cam_cpu_ms"] = _step_ms(env, suite.action_dim, max(10, steps // 4), seed)
            env.close()
        rows.append(r)
        print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in r.items()}), flush=True)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", default="robosuite-pick4", choices=("robosuite-pick4", "robosuite-bimanual"))
    p.add_argument("--episodes", type=int, default=10, help="demonstrator episodes per task")
    p.add_argument("--steps", type=int, default=100, help="random-action steps timed per setting")
    p.add_argument("--no-camera", action="store_true", help="skip the one-camera timing")
    a = p.parse_args(argv)
    rows = measure(a.suite, a.episodes, a.steps, not a.no_camera)
    print(f"\n{a.suite}   (MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f})")
    head = "| task | demonstrator | steps/demo | s/demo | build s | reset ms | ms/step state (CPU) | ms/step + 1 camera 128² (CPU) |"
    print(head)
    print("|" + "---|" * 8)
    for r in rows:
        cam = f"{r['step_cam_ms']:.1f} ({r['step_cam_cpu_ms']:.1f})" if "step_cam_ms" in r else "–"
        print(f"| {r['task']} | {r['success']}/{r['episodes']} | {r['demo_steps']:.0f} | {r['demo_s']:.2f} | "
              f"{r['build_s']:.1f} | {r['reset_ms']:.0f} | {r['step_ms']:.1f} ({r['step_cpu_ms']:.1f}) | {cam} |")


if __name__ == "__main__":
    main()
