"""How much of each action dimension a suite's tokenizer keeps: the share of the held-out chunks' variance
left unexplained by decode(nearest(encode(a))), per dimension, at tokenizer.loss_scale none and std
(docs/results.md, "Ceilings"). Trains the tokenizers it needs (the cpu preset's, plus --set overrides).

    .venv/bin/python experiments/tokenizer_variance.py robosuite-bimanual results [--set tokenizer.codebook_size=512]
"""
import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from harness.protocol.config import resolve  # noqa: E402
from harness.stages.pipeline import build_data, ensure_tokenizer  # noqa: E402

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("suite")
p.add_argument("results", type=Path)
p.add_argument("--set", action="append", default=[], dest="overrides")
args = p.parse_args()
for scale in ("none", "std"):
    cfg = resolve("cpu", suite=args.suite, overrides=[*args.overrides, f'tokenizer.loss_scale="{scale}"'])
    data = build_data(cfg, args.results, progress=False)
    tok, rep = ensure_tokenizer(cfg, args.results, data, progress=False)
    a = data.val.actions
    with torch.no_grad():
        rec = tok.decode(tok.embed(tok.nearest(tok.encode(a))))
    share = (rec - a).pow(2).mean((0, 1)) / a.var((0, 1))
    print(f"{args.suite} loss_scale={scale}: unexplained share of each dimension's held-out variance "
          f"{[round(float(x), 2) for x in share]}, mean {float(share.mean()):.3f}, "
          f"perplexity {rep['val']['perplexity']:.1f} of {cfg.tokenizer.codebook_size}", flush=True)
