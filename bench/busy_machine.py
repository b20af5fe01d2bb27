"""How much a busy machine slows each stage: idle vs one competing CPU-bound process, side by side.

    .venv/bin/python bench/busy_machine.py [--repeats 3]

For each stage (tokenizer training steps, policy training steps, policy inference chunks, and
metaworld env steps when the extra is installed) and each thread setting (torch intra-op threads 1
or 2, with and without OMP_WAIT_POLICY=PASSIVE), the stage runs in a fresh subprocess, first on an
idle machine and then next to a synthetic competitor (a pure-Python busy loop pinned to nothing,
like another user's job). Prints the median seconds and the slowdown ratio per setting, with the goal
(<= 2.5x) beside it. The harness's default is one thread per process (docs/protocol.md).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

STAGES = {
    "tokenizer (100 steps)": """
import torch
from harness.protocol.config import resolve
from harness.stages.tokenizer import VQVAE
cfg = resolve("cpu")
torch.manual_seed(0)
tok = VQVAE(4, 16, cfg.tokenizer)
opt = torch.optim.AdamW(tok.parameters(), lr=1e-3)
a = torch.rand(256, 16, 4) * 2 - 1
for _ in range(100):
    loss, _ = tok.loss({"actions": a}); opt.zero_grad(); loss.backward(); opt.step()
""",
    "training (20 steps, VQActFlow 4x256)": """
import torch
from harness.protocol.config import resolve
from harness.stages.tokenizer import VQVAE
from methods.base import PolicySpec
from methods.vqactflow.policy import VQActFlow
cfg = resolve("cpu")
torch.manual_seed(0)
m = VQActFlow(PolicySpec(39, 4, 16, 384, ("a",)), cfg, VQVAE(4, 16, cfg.tokenizer))
opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-4)
b = {"obs": torch.randn(64, 39), "text": torch.randn(64, 384), "actions": torch.rand(64, 16, 4) * 2 - 1}
for _ in range(20):
    loss, _ = m.loss(b); opt.zero_grad(); loss.backward(); opt.step()
""",
    "inference (30 chunks, w = 2)": """
import torch
from harness.protocol.config import resolve
from harness.stages.tokenizer import VQVAE
from methods.base import Guidance, PolicySpec
from methods.vqactflow.policy import VQActFlow
cfg = resolve("cpu")
torch.manual_seed(0)
m = VQActFlow(PolicySpec(39, 4, 16, 384, ("a",)), cfg, VQVAE(4, 16, cfg.tokenizer)).eval()
g = [torch.Generator().manual_seed(0)]
for _ in range(30):
    m.predict_chunk(torch.randn(1, 39), torch.randn(1, 384), Guidance(cfg_weight=2.0), g)
""",
    "simulator (400 metaworld steps)": """
import numpy as np
from suites.metaworld import MetaworldGoal
s = MetaworldGoal(); env = s.make_env("reach")
env.reset(seed=0, options={"init_index": 0})
for _ in range(400):
    env.step(np.zeros(4, dtype=np.float32))
""",
}
SETTINGS = [("1 thread", {"threads": 1}), ("2 threads", {"threads": 2}),
            ("2 threads, OMP_WAIT_POLICY=PASSIVE", {"threads": 2, "OMP_WAIT_POLICY": "PASSIVE"})]
COMPETITOR = "while True:\n    pass\n"


def run(code: str, setting: dict) -> float:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if "OMP_WAIT_POLICY" in setting:
        env["OMP_WAIT_POLICY"] = setting["OMP_WAIT_POLICY"]
    prog = f"import torch, time\ntorch.set_num_threads({setting['threads']})\nt0 = time.perf_counter()\n{code}\n" \
           f"print(time.perf_counter() - t0)"
    out = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    try:
        import metaworld  # noqa: F401
    except ImportError:
        STAGES.pop("simulator (400 metaworld steps)")
    print("| stage | setting | idle s | busy s (1 competing process) | slowdown | goal |\n|---|---|---|---|---|---|")
    for stage, code in STAGES.items():
        for name, setting in SETTINGS:
            if stage.startswith("simulator") and setting["threads"] != 1:
                continue  # the simulator is single-threaded
            idle, busy = [], []
            for _ in range(args.repeats):
                idle.append(run(code, setting))
                comp = subprocess.Popen([sys.executable, "-c", COMPETITOR])
                time.sleep(0.5)
                try:
                    busy.append(run(code, setting))
                finally:
                    comp.kill()
                    comp.wait()
            i, b = statistics.median(idle), statistics.median(busy)
            print(f"| {stage} | {name} | {i:.2f} | {b:.2f} | {b / i:.2f}x | <= 2.5x |", flush=True)


if __name__ == "__main__":
    main()
