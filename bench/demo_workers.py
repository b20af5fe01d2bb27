"""Scripted demos in one process against ``--workers`` processes, a task each
(``harness.stages.pipeline.generate_demos``), side by side in one run: checks the two are the same demos bit
for bit and prints both wall times and their ratio (numbers in docs/suites-libero.md).

    MUJOCO_GL=egl .venv/bin/python bench/demo_workers.py --suite libero-goal --n 1
    .venv/bin/python bench/demo_workers.py --suite metaworld-goal --n 2 --workers 2

Nothing is cached: both runs generate from scratch (the parallel one pays its processes' start-up).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="libero-goal")
    p.add_argument("--n", type=int, default=1, help="demos per task")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--noise", type=float, default=0.0, help="data.demo_noise (DART), 0 = clean")
    args = p.parse_args()
    import numpy as np

    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import generate_demos

    kw = {"noise": args.noise} if args.noise else {}
    t0 = time.perf_counter()
    one, att_one, _, _ = generate_demos(make_suite(args.suite), args.n, 0, kw, workers=1, progress=False)
    t1 = time.perf_counter()
    many, att_many, used, _ = generate_demos(make_suite(args.suite), args.n, 0, kw, workers=args.workers,
                                          progress=False)
    t2 = time.perf_counter()
    same = ([(e.task_id, e.start) for e in one] == [(e.task_id, e.start) for e in many] and att_one == att_many
            and all(np.array_equal(a.obs, b.obs) and np.array_equal(a.actions, b.actions) for a, b in zip(one, many)))
    print(f"{args.suite}: {len(one)} demos ({args.n} per task), attempts {sum((att_one or {}).values()) or '?'}; "
          f"1 process {t1 - t0:.1f} s, {used} processes {t2 - t1:.1f} s: ratio {(t1 - t0) / (t2 - t1):.2f}x; "
          f"the same demos bit for bit: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
