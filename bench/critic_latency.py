"""Per-chunk latency of VQActFlow sampling: unguided, CFG, critic guidance, CFG + critic, side by side
in one process (the paper's Table "inference time per action chunk"; numbers in docs/critic.md).

    HARNESS_RESULTS=/tmp/me-results .venv/bin/python bench/critic_latency.py --suite pointmass-goal \\
        --set train.steps=300 --trials 50

Trains (or finds) the policy and its critic with the same --preset/--config/--set options as
`harness train-critic`, then times ``predict_chunk`` on one observation (B = 1). Configurations are
interleaved trial by trial, so machine load affects them alike; prints the median ms, the inter-quartile
range and the ratio to unguided.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> None:
    from harness.cli import _cfg, _common, _root
    from harness.pipeline import load_policy
    from methods.base import Guidance
    from methods.vqactflow.critic import load_critic, train_critic

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    _common(ap)
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--cfg-weight", type=float, default=2.0, help="w of the CFG columns")
    ap.add_argument("--critic-lambda", type=float, default=1.0, help="lambda_max of the critic columns")
    ap.add_argument("--euler-steps", type=int, help="N (default: eval.euler_steps)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--effect-samples", type=int, default=64, help="held-out observations for the effect table (0: skip)")
    args = ap.parse_args()
    if args.method is None:
        args.method = "vqactflow"

    torch.set_num_threads(args.threads)
    cfg = _cfg(args)
    folder = train_critic(cfg, _root(args), progress=not args.quiet)
    policy = load_policy(folder.parent.parent)
    critic = load_critic(folder, policy)
    N = args.euler_steps or cfg.eval.euler_steps
    w, lam = args.cfg_weight, args.critic_lambda
    configs = {
        "unguided": Guidance(euler_steps=N),
        f"CFG w={w:g}": Guidance(cfg_weight=w, euler_steps=N),
        f"critic lambda={lam:g}": Guidance(critic_lambda=lam, euler_steps=N, critic=critic),
        "CFG + critic": Guidance(cfg_weight=w, critic_lambda=lam, euler_steps=N, critic=critic),
    }
    obs = torch.zeros(1, policy.method.spec.obs_dim)
    text = policy.text[:1]
    times: dict[str, list[float]] = {k: [] for k in configs}
    for trial in range(-3, args.trials):  # 3 warm-up rounds
        for name, g in configs.items():
            gens = [torch.Generator().manual_seed(trial)]
            t0 = time.perf_counter()
            policy.method.predict_chunk(obs, text, g, gens)
            if trial >= 0:
                times[name].append(1e3 * (time.perf_counter() - t0))
    m = policy.cfg.model
    c = critic.cfg
    print(f"policy DiT {m.layers}×{m.d_model}×{m.heads}, critic {c.layers}×{c.d_model}×{c.heads}, "
          f"K={critic.K}, L={critic.L}, N={N} Euler steps, B=1, {args.threads} torch thread(s), {args.trials} trials")
    base = statistics.median(times["unguided"])
    print("| configuration | median ms | IQR ms | × unguided |")
    print("|---|---:|---:|---:|")
    for name, ts in times.items():
        q = statistics.quantiles(ts, n=4)
        print(f"| {name} | {statistics.median(ts):.1f} | {q[0]:.1f}–{q[2]:.1f} | {statistics.median(ts) / base:.2f} |")
    effect(cfg, _root(args), policy, critic, N, lam, args.effect_samples)


@torch.no_grad()
def effect(cfg, root, policy, critic, N: int, lam: float, n: int) -> None:
    """What guidance does on held-out observations: how many chunks change codes, and the critic
    score (at t = 1) of the chosen codes, unguided vs guided."""
    from harness.pipeline import build_data
    from methods.base import Guidance

    if n <= 0:
        return
    data = build_data(cfg, root, progress=False)
    ds = data.val or data.train
    idx = torch.linspace(0, len(ds) - 1, min(n, len(ds))).long()
    obs, text = ds.obs[idx], data.text[ds.task[idx]]
    print(f"\nguidance effect on {len(idx)} held-out observations (N={N}, w=1):")
    print("| lambda_max | chunks with other codes | critic score of chosen codes (t=1), mean |")
    print("|---:|---:|---:|")
    base = None
    for l in (0.0, lam / 1000, lam / 300, lam / 100, lam / 10, lam):
        gens = [torch.Generator().manual_seed(int(i)) for i in idx]
        codes = policy.method.sample(obs, text, Guidance(critic_lambda=l, euler_steps=N, critic=critic), gens).codes
        base = codes if base is None else base
        score = critic(obs, text, critic.noised(codes, torch.ones(len(idx))), torch.ones(len(idx)))
        print(f"| {l:g} | {100 * (codes != base).any(1).float().mean():.0f} % | {score.mean():.2f} |")


if __name__ == "__main__":
    main()
