"""Training throughput per method at a preset (performance goal 5): samples/s of one training step
(loss, backward, gradient clipping, AdamW), and what the usual speed-ups change, side by side in one
process.

    .venv/bin/python bench/train_throughput.py [--preset cpu] [--steps 20] [--rounds 3] [--threads 1]
    .venv/bin/python bench/train_throughput.py --methods cfm --variants default,foreach,fused,compile

Every method comes from the registry at the preset's sizes with fresh weights (throughput depends on
the architecture, not on the weights) and trains on a fixed synthetic metaworld-shaped batch (obs 39,
4-d actions, horizon 16, 384-d text, batch ``train.batch_size``). Variants of the optimiser step and
the model are timed in interleaved rounds (machine load hits them alike) and checked for whether they
leave the weights after ``--steps`` steps bit-identical to the default (the harness's rows depend on
those weights):
  default  torch.optim.AdamW as the trainer builds it (for-loop implementation on CPU)
  foreach  AdamW(foreach=True): the multi-tensor implementation
  fused    AdamW(fused=True): one fused kernel per parameter group
  compile  torch.compile of the method's loss (inductor; the first call compiles, not timed)
VQ-BeT trains in two stages (its residual VQ for methods.vqbet.vq_steps steps, then its GPT for
train.steps with the RVQ frozen): ``vqbet`` is the first, ``vqbet:stage2`` the second.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

VARIANTS = ("default", "foreach", "fused", "compile")


def build(method: str, preset: str):
    from harness.protocol.config import resolve
    from harness.protocol.registry import METHODS
    from harness.stages.tokenizer import VQVAE
    from methods.base import PolicySpec

    cfg = resolve(preset, method=method)
    cls = METHODS.load(method)
    spec = PolicySpec(39, 4, cfg.data.horizon, 384, ("a",))
    torch.manual_seed(0)
    tok = VQVAE(4, cfg.data.horizon, cfg.tokenizer) if cls.uses_tokenizer else None
    return cfg, cls(spec, cfg, tok)


def batch_of(cfg) -> dict:
    g = torch.Generator().manual_seed(0)
    B, H = cfg.train.batch_size, cfg.data.horizon
    return {"obs": torch.randn(B, 39, generator=g), "text": torch.randn(B, 384, generator=g),
            "actions": torch.rand(B, H, 4, generator=g) * 2 - 1}


class Trainer:
    """One method under one variant, stepping exactly as ``harness.stages.trainer.train`` does."""

    def __init__(self, method: str, preset: str, variant: str):
        method, _, stage = method.partition(":")
        self.cfg, self.model = build(method, preset)
        earlier = self.model.stages()  # stages trained before the policy stage (VQ-BeT's residual VQ)
        if stage == "stage2":  # VQ-BeT's policy stage (its GPT): the earlier stages frozen
            for st in earlier:
                st.module.freeze()
        elif earlier:  # ``vqbet``: its first stage, the residual VQ
            self.model = earlier[0].module
        self.model.train()
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        kw = {"foreach": {"foreach": True}, "fused": {"fused": True}}.get(variant, {})
        self.opt = torch.optim.AdamW(self.params, lr=self.cfg.train.lr, weight_decay=self.cfg.train.weight_decay, **kw)
        self.loss = torch.compile(self.model.loss) if variant == "compile" else self.model.loss
        self.batch = batch_of(self.cfg)
        self.seed = 0

    def step(self) -> None:
        torch.manual_seed(self.seed)  # the same noise for every variant at the same step
        self.seed += 1
        loss, _ = self.loss(self.batch)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, self.cfg.train.grad_clip)
        self.opt.step()

    def weights(self) -> list[torch.Tensor]:
        return [p.detach().clone() for p in self.params]


def main() -> None:
    from harness.protocol.registry import METHODS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--methods", default=",".join(METHODS.names()[:5]).replace("vqbet", "vqbet,vqbet:stage2"),
                    help="registry names; vqbet:stage2 is VQ-BeT's second training phase (vqbet: its first)")
    ap.add_argument("--variants", default="default,foreach,fused")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    variants = [v for v in a.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        raise SystemExit(f"unknown variant {bad[0]!r}: choose from {', '.join(VARIANTS)}")
    print(f"| method | variant | samples/s (median of {a.rounds} x {a.steps} steps) | ms/step | vs default | "
          f"weights after {a.steps} steps |\n|---|---|---|---|---|---|", flush=True)
    for method in a.methods.split(","):
        runs = {v: Trainer(method, a.preset, v) for v in variants}
        for t in runs.values():  # warm-up (and compilation), untimed
            t.step()
        times: dict[str, list[float]] = {v: [] for v in variants}
        for _ in range(a.rounds):
            for v, t in runs.items():
                t0 = time.perf_counter()
                for _ in range(a.steps):
                    t.step()
                times[v].append((time.perf_counter() - t0) / a.steps)
        base = statistics.median(times[variants[0]])
        ref = runs[variants[0]].weights()
        B = runs[variants[0]].cfg.train.batch_size
        for v in variants:
            s = statistics.median(times[v])
            same = all(torch.equal(x, y) for x, y in zip(ref, runs[v].weights()))
            gap = max(float((x - y).abs().max()) for x, y in zip(ref, runs[v].weights()))
            print(f"| {method} | {v} | {B / s:.0f} | {1000 * s:.1f} | {base / s:.2f}x | "
                  f"{'bit-identical' if same else f'differ (max |dw| {gap:.1e})'} |", flush=True)


if __name__ == "__main__":
    main()
