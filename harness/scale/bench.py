"""``harness bench latency``: milliseconds per action chunk for the four guidance configurations
(paper Table V), measured side by side in one process.

The networks are built at the preset's sizes with fresh weights (latency depends on the
architecture, not on the weights): the VQActFlow DiT + tokenizer, and a critic of the preset's
[critic] size. Each round times one chunk of every configuration in a shuffled order, so drift of
a noisy machine hits all configurations alike; the report gives the median, the 10th and 90th
percentiles and the ratio of medians to unguided. Output: ``<results>/bench/latency-<preset>.csv``
with columns ``config, median_ms, p10_ms, p90_ms, ratio, repeats, threads, preset``.
"""
from __future__ import annotations

import csv
import random
import time
from pathlib import Path

import numpy as np
import torch

CONFIGS = {  # name → (cfg_weight, critic_lambda)
    "unguided": (1.0, 0.0),
    "cfg": (2.0, 0.0),
    "critic": (1.0, 1.0),
    "cfg+critic": (2.0, 1.0),
}


def build(preset: str, obs_dim: int = 39, action_dim: int = 4, text_dim: int = 384, method: str = "vqactflow"):
    """The preset's ``method`` (from the registry; it must have a codebook critic) and its critic, fresh weights."""
    from harness.protocol.config import resolve
    from harness.protocol.registry import METHODS
    from harness.stages.tokenizer import VQVAE
    from methods.base import PolicySpec

    cfg = resolve(preset, method=method)
    cls, crit = METHODS.load(method), METHODS.critic_module(method)
    spec = PolicySpec(obs_dim, action_dim, cfg.data.horizon, text_dim, ("a",))
    torch.manual_seed(0)
    tok = VQVAE(action_dim, cfg.data.horizon, cfg.tokenizer) if cls.uses_tokenizer else None
    policy = cls(spec, cfg, tok).eval()
    critic = crit.Critic.for_method(policy, text_dim, cfg.critic).eval()
    return cfg, policy, critic


def latency(preset: str = "cpu", repeats: int = 20, threads: int = 1, root: Path | None = None,
            progress: bool = True, device: str = "cpu", autocast: str = "none", batch: int = 1) -> list[dict]:
    """Per-chunk latency of the four guidance settings at ``preset``'s sizes on ``device`` (CUDA timings
    synchronise before the clock is read), for a batch of ``batch`` observations (1: the paper's)."""
    import contextlib

    from tqdm import tqdm

    from methods.base import Guidance

    torch.set_num_threads(threads)
    dev = torch.device(device)
    cfg, policy, critic = build(preset)
    policy, critic = policy.to(dev), critic.to(dev)
    obs, text = torch.randn(batch, 39, device=dev), torch.randn(batch, 384, device=dev)
    guid = {name: Guidance(w, lam, cfg.eval.euler_steps, critic) for name, (w, lam) in CONFIGS.items()}
    gens = [torch.Generator().manual_seed(i) for i in range(batch)]
    amp = torch.autocast(dev.type, dtype=torch.bfloat16) if autocast == "bf16" else contextlib.nullcontext()
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)

    def chunk(g):
        with amp:
            policy.predict_chunk(obs, text, g, gens)
        sync()

    for g in guid.values():  # warm-up
        chunk(g)
    times: dict[str, list[float]] = {n: [] for n in CONFIGS}
    order = list(CONFIGS)
    rng = random.Random(0)
    for _ in tqdm(range(repeats), desc=f"latency {preset}", disable=not progress, leave=False):
        rng.shuffle(order)
        for name in order:
            t0 = time.perf_counter()
            chunk(guid[name])
            times[name].append(1000 * (time.perf_counter() - t0))
    base = float(np.median(times["unguided"]))
    rows = [{"config": n, "median_ms": f"{np.median(v):.2f}", "p10_ms": f"{np.percentile(v, 10):.2f}",
             "p90_ms": f"{np.percentile(v, 90):.2f}", "ratio": f"{np.median(v) / base:.3f}",
             "repeats": repeats, "threads": threads, "preset": preset, "device": device, "autocast": autocast,
             "batch": batch} for n, v in times.items()]
    if root is not None:
        tag = "" if (device, autocast, batch) == ("cpu", "none", 1) else f"-{device.replace(':', '')}-{autocast}-b{batch}"
        out = Path(root) / "bench" / f"latency-{preset}{tag}.csv"
        out.parent.mkdir(parents=True, exist_ok=True)
        with out.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return rows
