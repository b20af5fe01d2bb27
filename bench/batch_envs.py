"""Batched policy inference (``eval.batch_envs``): B = 1 vs B = N side by side on one trained policy,
in one run. Prints how many rows are bit-identical (every column but timing), how many agree in
outcome, both success rates, and the wall time of each evaluation (numbers in docs/scale.md).

    .venv/bin/python bench/batch_envs.py                          # trains the tests' tiny pointmass policy
    .venv/bin/python bench/batch_envs.py --run results/runs/metaworld-goal/discrete_policy/<key> --episodes 5

The run directory is copied into a scratch results root, so nothing is written beside it.
"""
from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from harness.protocol import store
    from harness.protocol.config import RunConfig, from_dict
    from harness.stages.evaluator import TIMING_COLUMNS, evaluate, read_rows

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", help="a trained run directory (default: train the tests' tiny pointmass policy)")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per task")
    ap.add_argument("--batch", type=int, default=8, help="B to compare with 1")
    ap.add_argument("--cfg-weight", type=float, default=1.0)
    ap.add_argument("--work", default="/tmp/bench-batch-envs")
    args = ap.parse_args()
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    if args.run:
        src = Path(args.run)
        run = work / src.relative_to(src.parents[3])
        run.mkdir(parents=True)
        for name in ("model.pt", "config.json", "summary.json"):
            shutil.copy2(src / name, run / name)
    else:
        from harness.cli import main as cli
        from tests.conftest import TINY, tiny_args

        assert cli(["train", "--results", str(work), *tiny_args()]) == 0
        from harness.protocol.config import resolve
        from harness.stages.pipeline import method_class

        cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
        run = store.run_dir(work, cfg, method_class(cfg))
    cfg = from_dict(RunConfig, store.read_json(run / "config.json")["resolved"])
    rows, wall = {}, {}
    for B in (1, args.batch):
        ev = dataclasses.replace(cfg.eval, episodes=args.episodes, batch_envs=B, workers=1, cfg_weight=args.cfg_weight,
                                 critic_lambda=0.0)
        t0 = time.perf_counter()
        out = evaluate(run, dataclasses.replace(cfg, eval=ev), progress=True)
        wall[B] = time.perf_counter() - t0
        rows[B] = read_rows(out / "episodes.csv")
    skip = set(TIMING_COLUMNS) | {"eval_key", "fingerprint"}
    a, b = rows[1], rows[args.batch]
    same = sum(all(x[k] == y[k] for k in x if k not in skip) for x, y in zip(a, b))
    agree = sum(x["outcome"] == y["outcome"] for x, y in zip(a, b))
    sr = {B: sum(int(r["success"]) for r in rows[B]) / len(rows[B]) for B in rows}
    print(f"{cfg.method} on {cfg.data.suite}, {len(a)} episodes, 1 worker, {cfg.eval.threads} thread(s)")
    print(f"bit-identical rows (timing aside): {same}/{len(a)}; same outcome: {agree}/{len(a)}")
    print(f"success: B=1 {100 * sr[1]:.1f} %, B={args.batch} {100 * sr[args.batch]:.1f} %")
    print(f"wall: B=1 {wall[1]:.1f} s, B={args.batch} {wall[args.batch]:.1f} s ({wall[1] / wall[args.batch]:.2f}x)")


if __name__ == "__main__":
    main()
