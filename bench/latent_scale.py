"""The latent scale on and off (docs/protocol.md, "The latent scale of the codebook flows"): for each
setting of ``latent_scale``, train the method through the harness (cached), evaluate it, and measure
its code accuracy on the held-out demos by flow-time bin (the network's prediction of the target code
from x_t = (1 - t) x_0 + t x_1 at that t; x_0 from a fixed generator, no condition dropout).

    .venv/bin/python bench/latent_scale.py --suite pointmass-goal --method vqactflow \\
        --set data.n_demos=20 --set train.steps=500 ...

VQActFlow's prediction is the argmax of its logits; Discrete Policy's (endpoint target) the code
nearest to its regressed end point. Prints one markdown table: success %, and accuracy per t bin.
"""
from __future__ import annotations

import argparse
import sys

import torch


@torch.no_grad()
def accuracy_by_t(policy, data, bins: int = 5, seed: int = 0) -> list[float]:
    """Code accuracy on the validation chunks at t = the centres of ``bins`` equal bins of [0, 1)."""
    m = policy.method
    ds = data.val or data.train
    obs = ds.obs_at(torch.arange(len(ds)))
    text = data.text[ds.task]
    zq, k = m.tokenizer.codes(ds.actions)
    x1 = m.latent.target(zq)
    g = torch.Generator().manual_seed(seed)
    x0 = torch.randn(x1.shape, generator=g)
    ctx = m.context(obs, text)
    out = []
    for i in range(bins):
        t = (i + 0.5) / bins
        tb = torch.full((len(x1),), t)
        xt = (1 - t) * x0 + t * x1
        pred = m.net(xt, tb, ctx)
        codes = pred.argmax(-1) if m.name == "vqactflow" else m.latent.nearest(pred)
        out.append(float((codes == k).float().mean()))
    return out


def main(argv=None) -> None:
    from harness.protocol.config import resolve
    from harness.protocol.store import results_root
    from harness.stages.evaluator import evaluate, read_rows
    from harness.stages.pipeline import build_data, ensure_policy, load_policy

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default="pointmass-goal")
    ap.add_argument("--method", default="vqactflow", choices=["vqactflow", "discrete_policy"])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--results")
    ap.add_argument("--bins", type=int, default=5)
    a = ap.parse_args(argv)
    root = results_root(a.results)
    head = [f"t ≈ {(i + 0.5) / a.bins:.1f}" for i in range(a.bins)]
    print("| latent_scale | success % | episodes | " + " | ".join(head) + " |")
    print("|---|---|---|" + "---|" * a.bins)
    for mode in ("none", "codebook_rms"):
        cfg = resolve(a.preset, suite=a.suite, overrides=[f"method={a.method}", *a.overrides,
                                                          f'methods.{a.method}.latent_scale="{mode}"'])
        run = ensure_policy(cfg, root, progress=False)
        rows = read_rows(evaluate(run, cfg, progress=False) / "episodes.csv")
        acc = accuracy_by_t(load_policy(run), build_data(cfg, root, progress=False), a.bins)
        rate = 100 * sum(int(r["success"]) for r in rows) / len(rows)
        print(f"| {mode} | {rate:.1f} | {len(rows)} | " + " | ".join(f"{100 * x:.0f} %" for x in acc) + " |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
