"""Evaluation throughput with 1 vs 2 env workers, and where each evaluation's time goes (performance
goal 4: 2 workers give >= 1.7x the episodes/min of 1 on 2 cores; policy + simulator >= 90 % of the
time the evaluation holds its processes).

    .venv/bin/python bench/eval_workers.py --run results/runs/metaworld-goal/vqactflow/<key> [--episodes 5]

The run directory is copied into a scratch root (nothing is written beside it); every evaluation
starts from no rows. Rounds alternate 1 and 2 workers (then B = 8 envs per worker with 1 and 2
workers), so machine load hits them alike. Each evaluation prints the evaluator's own breakdown
(policy, sim and harness ms per episode); the table gives the medians and the ratios with the goals.
Run it on an otherwise idle machine: a 2-worker evaluation needs both cores.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from harness.protocol import store
    from harness.protocol.config import RunConfig, from_dict
    from harness.stages.evaluator import evaluate

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", required=True, help="a trained run directory")
    ap.add_argument("--episodes", type=int, default=5, help="episodes per task")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cfg-weight", type=float, default=2.0)
    ap.add_argument("--batch", type=int, default=8, help="the batched setting's envs per worker")
    ap.add_argument("--work", default="/tmp/bench-eval-workers")
    args = ap.parse_args()
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    src = Path(args.run)
    run = work / src.relative_to(src.parents[3])
    run.mkdir(parents=True)
    for name in ("model.pt", "config.json", "summary.json"):
        shutil.copy2(src / name, run / name)
    cfg = from_dict(RunConfig, store.read_json(run / "config.json")["resolved"])
    settings = [(1, 1), (2, 1), (1, args.batch), (2, args.batch)]  # (workers, envs per worker)
    timing: dict = {s: [] for s in settings}
    for _ in range(args.rounds):
        for workers, B in settings:
            ev = dataclasses.replace(cfg.eval, episodes=args.episodes, workers=workers, batch_envs=B,
                                     cfg_weight=args.cfg_weight, critic_lambda=0.0)
            out = evaluate(run, dataclasses.replace(cfg, eval=ev), progress=False, force=True)
            timing[(workers, B)].append(json.loads((out / "DONE").read_text())["timing"])
    med = {s: {k: statistics.median(t[k] for t in ts) for k in ts[0] if isinstance(ts[0][k], (int, float))}
           for s, ts in timing.items()}
    print(f"\n{cfg.method} on {cfg.data.suite}, w = {args.cfg_weight:g}, {args.episodes} episodes per task, "
          f"medians of {args.rounds} rounds")
    print("| workers | envs per worker | wall s | episodes/min | policy ms/ep | sim ms/ep | harness ms/ep | "
          "policy + sim share |")
    print("|---|---|---|---|---|---|---|---|")
    for (w, B), m in med.items():
        print(f"| {w} | {B} | {m['wall_s']:.1f} | {m['episodes_per_min']:.0f} | {m['policy_ms_per_episode']:.0f} | "
              f"{m['sim_ms_per_episode']:.0f} | {m['harness_ms_per_episode']:.0f} | {100 * m['policy_sim_share']:.0f} % |")
    for B in (1, args.batch):
        r = med[(2, B)]["episodes_per_min"] / med[(1, B)]["episodes_per_min"]
        print(f"2 vs 1 workers, B = {B}: {r:.2f}x episodes/min (goal >= 1.7x: {'met' if r >= 1.7 else 'NOT met'})")
    for s, m in med.items():
        share = m["policy_sim_share"]
        print(f"workers {s[0]}, B = {s[1]}: policy + sim {100 * share:.0f} % (goal >= 90 %: "
              f"{'met' if share >= 0.9 else 'NOT met'})")


if __name__ == "__main__":
    main()
