"""How long a fully cached `harness reproduce` and `harness sweep` take, against Python's import cost
(performance goal 3: at most 2 s of harness time above the imports every harness command makes).

    .venv/bin/python bench/cache_hits.py [--results ROOT] [--repeats 3]

ROOT must hold a finished `harness reproduce --preset cpu` (README command 1); the script runs it once
first when it does not (about 14 min on 2 cores), then times, alternately so load hits them alike:
  import   python -c "import torch, harness.cli"   (what every harness command imports)
  reproduce  harness reproduce --preset cpu --quiet   (every cell a cache hit)
  sweep      harness sweep cfg --suite metaworld-goal --weights 1,2,4 ... (the quick-start's CFG cells)
and prints the medians, harness time = command - import, and the goal beside it.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HARNESS = [sys.executable, "-m", "harness"]
QUICK = ["--set", "eval.episodes=3", "--set", "critic.steps=800", "--set", "eval.batch_envs=8"]
COMMANDS = {
    "import": [sys.executable, "-c", "import torch, harness.cli"],
    "reproduce": HARNESS + ["reproduce", "--preset", "cpu", "--quiet"],
    "sweep": HARNESS + ["sweep", "cfg", "--suite", "metaworld-goal", "--methods", "vqactflow,discrete_policy",
                        "--weights", "1,2,4", "--jobs", "2", "--quiet", *QUICK],
}
GOAL_S = 2.0


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default=os.environ.get("HARNESS_RESULTS", "results"))
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    env = os.environ | {"HARNESS_RESULTS": str(Path(a.results).resolve())}
    print("warming: one run of each command (computes whatever is missing)", file=sys.stderr, flush=True)
    for name in ("reproduce", "sweep"):
        subprocess.run(COMMANDS[name], env=env, check=True, stdout=subprocess.DEVNULL)
    times: dict[str, list[float]] = {n: [] for n in COMMANDS}
    for _ in range(a.repeats):
        for name, cmd in COMMANDS.items():
            times[name].append(timed(cmd, env))
    med = {n: statistics.median(v) for n, v in times.items()}
    print(f"| command | median wall s ({a.repeats} runs) | harness time s (wall - import) | goal |")
    print("|---|---|---|---|")
    print(f"| import torch, harness.cli | {med['import']:.2f} | – | – |")
    for name in ("reproduce", "sweep"):
        h = med[name] - med["import"]
        print(f"| cached {name} | {med[name]:.2f} | {h:.2f} | <= {GOAL_S:.0f} s: {'met' if h <= GOAL_S else 'NOT met'} |")


if __name__ == "__main__":
    main()
