"""What images cost: ms per training step (forward + backward, batch 64) and per inference chunk for
VQActFlow with state vs image observations, side by side in one process, and ms per rendered frame
of metaworld-goal (numbers in docs/results.md, "Vision").

    .venv/bin/python bench/vision_cost.py [--repeats 20]

Configurations are interleaved round by round, so machine load hits them alike; medians are printed
with the ratio to the state configuration, and the projected training time of 3000 steps.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch


def build(mode: str, encoder: str, size: int):
    from harness.protocol.config import resolve
    from harness.stages.tokenizer import VQVAE
    from methods.base import PolicySpec
    from methods.vqactflow.policy import VQActFlow

    cfg = resolve("cpu", overrides=[f"obs.mode=\"{mode}\"", f"obs.encoder=\"{encoder}\"", f"obs.image_size={size}"])
    spec = PolicySpec(39, 4, 16, 384, ("a",), obs_mode=mode, cameras=("corner2",) if mode != "state" else (),
                      image_size=size if mode != "state" else 0)
    torch.manual_seed(0)
    m = VQActFlow(spec, cfg, VQVAE(4, 16, cfg.tokenizer))
    return cfg, m


def obs_of(mode: str, size: int, B: int):
    state = torch.randn(B, 39)
    if mode == "state":
        return state
    return {"state": state, "images": torch.randint(0, 256, (B, 1, size, size, 3), dtype=torch.uint8)}


def main() -> None:
    from methods.base import Guidance

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    configs = {"state": ("state", "conv", 64), "image 64² conv (cpu)": ("image", "conv", 64),
               "image+state 64² conv": ("image+state", "conv", 64), "image 128² resnet18 (paper)": ("image", "resnet18", 128)}
    built = {k: build(*v) for k, v in configs.items()}
    opts = {k: torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-4) for k, (_, m) in built.items()}
    train_ms = {k: [] for k in configs}
    infer_ms = {k: [] for k in configs}
    for r in range(args.repeats + 2):
        for name, (mode, _, size) in configs.items():
            cfg, m = built[name]
            b = {"obs": obs_of(mode, size, 64), "text": torch.randn(64, 384), "actions": torch.rand(64, 16, 4) * 2 - 1}
            m.train()
            t0 = time.perf_counter()
            loss, _ = m.loss(b)
            opts[name].zero_grad()
            loss.backward()
            opts[name].step()
            t1 = time.perf_counter()
            m.eval()
            with torch.no_grad():
                m.predict_chunk(obs_of(mode, size, 1), torch.randn(1, 384), Guidance(cfg_weight=2.0), [torch.Generator().manual_seed(r)])
            t2 = time.perf_counter()
            if r >= 2:
                train_ms[name].append(1000 * (t1 - t0))
                infer_ms[name].append(1000 * (t2 - t1))
    base_t, base_i = statistics.median(train_ms["state"]), statistics.median(infer_ms["state"])
    print(f"VQActFlow cpu preset (4 x 256 DiT), batch 64, {args.threads} thread(s), {args.repeats} interleaved rounds")
    print("| observation | train ms/step | x state | 3000 steps | inference ms/chunk (w = 2) | x state |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in configs:
        t, i = statistics.median(train_ms[name]), statistics.median(infer_ms[name])
        print(f"| {name} | {t:.0f} | {t / base_t:.2f} | {3000 * t / 60000:.1f} min | {i:.0f} | {i / base_i:.2f} |")
    try:
        import numpy as np

        from harness.protocol.registry import make_suite

        suite = make_suite("metaworld-goal")
        env = suite.make_env("reach")
        env.reset(seed=0, options={"init_index": 0})
        for size in (64, 128):
            env.render(size=size)
            ts = []
            for _ in range(50):
                env.step(np.zeros(4, dtype=np.float32))
                t0 = time.perf_counter()
                env.render(size=size)
                ts.append(1000 * (time.perf_counter() - t0))
            print(f"metaworld-goal render (corner2, {size}², no shadows / reflections / MSAA): "
                  f"{statistics.median(ts):.1f} ms per frame")
        env.close()
    except ImportError:
        print("metaworld not installed: no render timing")


if __name__ == "__main__":
    main()
