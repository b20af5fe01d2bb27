"""What a LIBERO episode costs on this machine: import, env build, reset, and ms per step state-only,
with one camera and with two cameras (128x128, the suite's render flags), plus one render alone.

    MUJOCO_GL=egl python bench/libero_costs.py [--suite libero-goal] [--task ID] [--steps 30] [--json out.json]

One env is built per suite (with both cameras) and kept, as the evaluator does (its memory, the
process's resident-set growth over the build, is printed too), then one more state-only env (no offscreen
renderer: what a state-policy evaluation worker builds per task) and one more with a camera; the three observation
settings are timed on that env by switching ``env.cameras`` (state-only is exactly the default env's
step: LIBERO step + info + state vector, no rendering). Steps are random actions in [-0.3, 0.3] with
the gripper open, from eval init state 0, and the env is reset before each setting. Times are wall
clock medians (and means) over ``--steps`` steps; on a loaded machine they are upper bounds.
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

import numpy as np

SETTINGS = (("state only", ()), ("1 camera (agentview)", ("agentview",)), ("2 cameras (agentview + wrist)",
                                                                            ("agentview", "wrist")))


def _rss_gb() -> float:
    """Resident memory of this process (Linux), GB."""
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e9
    except (OSError, ValueError, IndexError):
        return float("nan")


def _ms(xs):
    return 1e3 * statistics.median(xs), 1e3 * statistics.fmean(xs)


def measure(suite_name: str, task: str | None, steps: int, resets: int) -> dict:
    from suites.libero import SUITES

    suite = next(c for c in SUITES if c.name == suite_name)()
    tid = task or suite.task_ids[0]
    out: dict = {"suite": suite_name, "task": tid}
    t = time.perf_counter()
    from suites.libero import _import_libero

    _import_libero()
    out["import_s"] = time.perf_counter() - t
    rss0 = _rss_gb()
    t = time.perf_counter()
    env = suite.make_env(tid, cameras=("agentview", "wrist"))
    out["build_s"] = time.perf_counter() - t
    out["env_rss_gb"] = _rss_gb() - rss0
    # what one more env adds once the first is built (an evaluation worker keeps one per task): state-only
    # envs have no offscreen renderer, envs with cameras do
    for label, cams in (("state", ()), ("camera", ("agentview",))):
        rss1, t = _rss_gb(), time.perf_counter()
        extra = suite.make_env(tid, cameras=cams)
        out[f"next_{label}_env"] = {"build_s": time.perf_counter() - t, "rss_gb": _rss_gb() - rss1}
        out.setdefault("_keep", []).append(extra)  # kept alive, as a worker keeps its envs
    seed, k = suite.eval_init(tid, 0)
    rs = []
    for i in range(resets):
        t = time.perf_counter()
        env.reset(seed=seed, options={"init_index": (k + i) % 50})
        rs.append(time.perf_counter() - t)
    out["reset_ms"] = _ms(rs)
    t = time.perf_counter()
    env.libero.set_init_state(env.init_states[0])
    out["set_init_state_ms"] = 1e3 * (time.perf_counter() - t)
    rng = np.random.default_rng(0)
    out["step_ms"] = {}
    for label, cams in SETTINGS:
        env.cameras = cams
        env.reset(seed=seed, options={"init_index": k})
        ts = []
        for _ in range(steps):
            a = np.concatenate([rng.uniform(-0.3, 0.3, 6), [-1.0]])
            t = time.perf_counter()
            env.step(a)
            ts.append(time.perf_counter() - t)
        out["step_ms"][label] = _ms(ts)
    env.cameras = ()
    for cam in ("agentview", "wrist"):
        ts = []
        for _ in range(max(5, steps // 3)):
            t = time.perf_counter()
            env.render(cam)
            ts.append(time.perf_counter() - t)
        out[f"render_{cam}_ms"] = _ms(ts)
    ts = []
    for _ in range(steps):
        t = time.perf_counter()
        env._info()
        ts.append(time.perf_counter() - t)
    out["info_ms"] = _ms(ts)
    ts = []
    for _ in range(steps):
        t = time.perf_counter()
        env.state()
        ts.append(time.perf_counter() - t)
    out["state_vector_ms"] = _ms(ts)
    out.pop("_keep")
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", default="libero-goal")
    p.add_argument("--task", default=None, help="task id (default: the suite's first)")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--resets", type=int, default=3)
    p.add_argument("--json", default="")
    a = p.parse_args(argv)
    r = measure(a.suite, a.task, a.steps, a.resets)
    print(f"\n{r['suite']} / {r['task']}   (MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f})")
    print(f"{'what':40s} {'median':>10s} {'mean':>10s}")
    print(f"{'import LIBERO (first)':40s} {r['import_s']:9.1f}s")
    print(f"{'build env (2 cameras)':40s} {r['build_s']:9.1f}s")
    print(f"{'memory of one env (RSS growth)':40s} {r['env_rss_gb']:8.2f}GB")
    for label in ("state", "camera"):
        e = r[f"next_{label}_env"]
        print(f"{'one more env, ' + label + ' (build, RSS)':40s} {e['build_s']:9.1f}s {e['rss_gb']:8.2f}GB")
    print(f"{'harness reset (soft + init + 10 settle)':40s} {r['reset_ms'][0]:8.0f}ms {r['reset_ms'][1]:8.0f}ms")
    print(f"{'set_init_state alone':40s} {r['set_init_state_ms']:8.1f}ms")
    for label, (med, mean) in r["step_ms"].items():
        print(f"{'step, ' + label:40s} {med:8.1f}ms {mean:8.1f}ms")
    for cam in ("agentview", "wrist"):
        med, mean = r[f"render_{cam}_ms"]
        print(f"{'render ' + cam + ' 128x128 alone':40s} {med:8.1f}ms {mean:8.1f}ms")
    print(f"{'info (success + siblings + engaged)':40s} {r['info_ms'][0]:8.2f}ms {r['info_ms'][1]:8.2f}ms")
    print(f"{'state vector':40s} {r['state_vector_ms'][0]:8.3f}ms {r['state_vector_ms'][1]:8.3f}ms")
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
