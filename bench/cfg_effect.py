"""How much classifier-free guidance can change a trained VQActFlow on a suite (numbers in docs/results.md).

    .venv/bin/python bench/cfg_effect.py --suite metaworld-mt10 --quiet
    .venv/bin/python bench/cfg_effect.py --suite metaworld-goal --quiet

Trains (or finds) the policy selected by the usual --preset/--config/--set/--suite options, then, on
the observations of held-out demos (every step, so the states a policy visits), measures with the same
noise per observation:

* how far the null context is from the conditional one (relative L2 of the context tokens);
* the total variation between the code probabilities at the last Euler step for w = 1 vs 0 (how much
  the instruction matters to the model at all) and for w = 1 vs 2 (what CFG changes);
* the share of chunks whose chosen codes differ, w = 0 vs 1 and w = 1 vs 2.

If the observation already identifies the task, the conditional and unconditional predictions agree,
CFG has nothing to amplify, and w != 1 changes no code: then CFG is a no-op on that suite.
"""
from __future__ import annotations

import argparse

import torch


def main() -> None:
    from harness.cliargs import _cfg, _common, _root
    from harness.stages.pipeline import build_data, ensure_policy, load_policy
    from methods.base import Guidance

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    _common(ap)
    ap.add_argument("--samples", type=int, default=512, help="held-out observations (evenly spaced)")
    ap.add_argument("--weight", type=float, default=2.0, help="the w compared with 1")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = _cfg(args)
    root = _root(args)
    policy = load_policy(ensure_policy(cfg, root, progress=not args.quiet))
    m = policy.method
    data = build_data(cfg, root, progress=False)
    ds = data.val or data.train
    idx = torch.linspace(0, len(ds) - 1, min(args.samples, len(ds))).long()
    obs, text, task = ds.obs[idx], data.text[ds.task[idx]], ds.task[idx]
    with torch.no_grad():
        c, n = m.conditioner(obs, text), m.conditioner.null_context(obs, text)
        rel = ((c - n).norm(dim=(1, 2)) / c.norm(dim=(1, 2))).median()

        def sample(w):
            gens = [torch.Generator().manual_seed(int(i)) for i in idx]
            return m.sample(obs, text, Guidance(cfg_weight=w, euler_steps=cfg.eval.euler_steps), gens)

        s0, s1, s2 = sample(0.0), sample(1.0), sample(args.weight)
    tv = lambda a, b: 0.5 * (a.probs[:, -1] - b.probs[:, -1]).abs().sum(-1).mean().item()  # noqa: E731
    diff = lambda a, b: (a.codes != b.codes).any(1).float()  # noqa: E731
    print(f"{cfg.data.suite}: VQActFlow {policy.run_dir.name} (train seed {cfg.train.seed}), {len(idx)} held-out "
          f"observations, {cfg.eval.euler_steps} Euler steps")
    print(f"| measure | w = 0 vs 1 | w = 1 vs {args.weight:g} |")
    print("|---|---:|---:|")
    print(f"| total variation of the last-step code probabilities (mean) | {tv(s0, s1):.3f} | {tv(s1, s2):.3f} |")
    print(f"| chunks whose chosen codes differ | {100 * diff(s0, s1).mean():.1f} % | {100 * diff(s1, s2).mean():.1f} % |")
    print(f"\nnull vs conditional context, median relative L2: {rel:.3f}")
    print("\nper task: chunks whose codes differ (w = 0 vs 1 | w = 1 vs 2)")
    for i, t in enumerate(policy.task_ids):
        sel = task == i
        if sel.any():
            print(f"  {t:28s} {100 * diff(s0, s1)[sel].mean():5.1f} % | {100 * diff(s1, s2)[sel].mean():5.1f} %")


if __name__ == "__main__":
    main()
