"""Channels-last or not: ms per forward + backward of the image trunks (the cpu preset's CNN at 64²,
the paper's ResNet-18 at 128², batch 64) for three memory layouts, side by side in one process.

    .venv/bin/python bench/memory_format.py [--repeats 20] [--device cuda] [--autocast bf16]

The layouts:
  * ``encoder`` -- what ``ObsEncoder`` does: camera frames arrive as uint8 HWC, and their NCHW view is
    channels-last in memory, so every convolution runs channels-last while the weights stay NCHW
    (tests/test_vision.py checks this layout);
  * ``nchw`` -- the same input copied to contiguous NCHW (what a ``.contiguous()`` would do);
  * ``cl-weights`` -- the encoder's input with the weights converted too (``module.to(memory_format=
    torch.channels_last)``), which spares cuDNN a per-call weight transpose.
Configurations are interleaved round by round, so machine load hits them alike; medians are printed
with the ratio to ``encoder``. The numbers are in docs/vision.md ("Memory layout").
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import statistics
import time

import torch


def frames(B: int, size: int, device: torch.device) -> torch.Tensor:
    """(B, 3, size, size) in [-1, 1], built as ObsEncoder builds it: uint8 HWC, permuted (channels-last)."""
    g = torch.Generator().manual_seed(0)
    img = torch.randint(0, 256, (B, size, size, 3), dtype=torch.uint8, generator=g).to(device)
    return img.permute(0, 3, 1, 2).float() / 127.5 - 1.0


def main() -> None:
    from methods.common.vision import TRUNKS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--autocast", default="none", choices=("none", "bf16"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    cases = {}
    for trunk, size in (("conv", 64), ("resnet18", 128)):
        torch.manual_seed(0)
        net = TRUNKS[trunk]().to(dev)
        x = frames(args.batch, size, dev)
        assert x.is_contiguous(memory_format=torch.channels_last)
        cases[f"{trunk} {size}² encoder"] = (net, x)
        cases[f"{trunk} {size}² nchw"] = (net, x.contiguous())
        cases[f"{trunk} {size}² cl-weights"] = (copy.deepcopy(net).to(memory_format=torch.channels_last), x)
    amp = (lambda: torch.autocast(dev.type, dtype=torch.bfloat16)) if args.autocast == "bf16" else contextlib.nullcontext
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    ms = {k: [] for k in cases}
    for r in range(args.repeats + 2):  # two warm-up rounds
        for name, (net, x) in cases.items():
            net.zero_grad(set_to_none=True)
            sync()
            t0 = time.perf_counter()
            with amp():
                y = net(x)
            y.float().square().mean().backward()
            sync()
            if r >= 2:
                ms[name].append(1e3 * (time.perf_counter() - t0))
    print(f"forward + backward, batch {args.batch}, {args.repeats} interleaved rounds, {args.threads} thread(s), "
          f"{args.device}, autocast {args.autocast}")
    print(f"{'configuration':28s} {'ms (median)':>12s} {'vs encoder':>11s}")
    for name, v in ms.items():
        base = statistics.median(ms[name.rsplit(' ', 1)[0] + " encoder"])
        print(f"{name:28s} {statistics.median(v):12.1f} {statistics.median(v) / base:10.2f}x")


if __name__ == "__main__":
    main()
