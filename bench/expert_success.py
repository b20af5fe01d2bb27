"""Measure the Metaworld suites' scripted experts (numbers quoted in docs/suites-metaworld.md).

    MUJOCO_GL=egl .venv/bin/python bench/expert_success.py --episodes 10 --demos 25

Prints, per suite and task: expert success on evaluation starts (success at any step within
suite.max_steps), first-success step mean/max and rollout speed; for metaworld-goal the outcomes of
running each task's *sibling* expert (the wrong instruction); and the wall time of generating
``--demos`` demos per task.
"""
from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

from suites.metaworld import MetaworldGoal, MetaworldMT10, cross_expert_outcomes, expert_success  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--demos", type=int, default=25, help="demos per task to time (0: skip)")
    ap.add_argument("--suites", default="metaworld-mt10,metaworld-goal")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
    for suite in (MetaworldMT10(), MetaworldGoal()):
        if suite.name not in args.suites.split(","):
            continue
        print(f"## {suite.name} v{suite.version}: {suite.describe()}, {args.episodes} eval episodes per task")
        t0 = time.perf_counter()
        res = expert_success(suite, args.episodes, details=True)
        print("| task | expert success | first success mean / max | steps/s |")
        print("|---|---|---|---|")
        for tid, r in res.items():
            fs = "-" if r["first_success_mean"] is None else f"{r['first_success_mean']:.0f} / {r['first_success_max']}"
            print(f"| {tid} | {r['success']:.2f} | {fs} | {r['steps_per_s']:.0f} |")
        mean = sum(r["success"] for r in res.values()) / len(res)
        print(f"mean {mean:.3f}; {time.perf_counter() - t0:.1f} s")
        if isinstance(suite, MetaworldGoal):
            print("\n| episode task | expert run (sibling) | outcomes |")
            print("|---|---|---|")
            for (tid, sib), counts in cross_expert_outcomes(suite, args.episodes).items():
                print(f"| {tid} | {sib} | {', '.join(f'{k} {v}' for k, v in sorted(counts.items()))} |")
        if args.demos:
            t0 = time.perf_counter()
            eps = suite.generate_demos(args.demos, seed=0, progress=False)
            dt = time.perf_counter() - t0
            steps = sum(len(e.actions) for e in eps)
            print(f"\ndemos: {len(eps)} ({args.demos}/task, seed 0) in {dt:.1f} s, {steps} steps, "
                  f"mean length {steps / len(eps):.0f}")
        print()


if __name__ == "__main__":
    main()
