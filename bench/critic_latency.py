"""Per-chunk latency of VQActFlow sampling: unguided, CFG, critic guidance, CFG + critic, side by side
in one process (the paper's Table "inference time per action chunk"), then the critic's guidance
scale and what guidance does to the sampled codes, for both step rules (numbers in docs/critic.md).

    HARNESS_RESULTS=/tmp/me-results .venv/bin/python bench/critic_latency.py --suite pointmass-goal \\
        --set train.steps=300 --trials 50

Trains (or finds) the policy and its critic with the same --preset/--config/--set options as
`harness train-critic`, then times ``predict_chunk`` on one observation (B = 1). Configurations are
interleaved trial by trial, so machine load affects them alike; prints the median ms, the inter-quartile
range and the ratio to unguided. Then: the median per-position norm of Pi_T(dC/dp) on held-out demo
codes at t = 0.3, 0.6, 0.9 (the size of Eq. 11's step at lambda = 1), and, for a grid of lambda_max with
``--step eq11`` and ``unit``, the share of held-out chunks whose codes change and the critic's score of
the chosen codes.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> None:
    from harness.cliargs import _cfg, _common, _root
    from harness.stages.pipeline import ensure_critic, load_critic, load_policy
    from methods.base import Guidance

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
    folder = ensure_critic(cfg, _root(args), progress=not args.quiet)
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
    effect(cfg, _root(args), policy, critic, N, args.effect_samples)


def effect(cfg, root, policy, critic, N: int, n: int) -> None:
    """The guidance scale, and what guidance does on held-out observations for both step rules: how
    many chunks change codes, and the critic score (at t = 1) of the chosen codes."""
    from harness.protocol.registry import METHODS
    from harness.stages.pipeline import build_data
    from methods.base import Guidance

    if n <= 0:
        return
    crit = METHODS.critic_module(policy.cfg.method)
    data = build_data(cfg, root, progress=False)
    ds = data.val or data.train
    cd = crit.ContrastiveData(ds, data.text, policy.method.tokenizer)
    scale = {t: crit.guidance_scale(critic, cd, t=t) for t in (0.3, 0.6, 0.9)}
    print("\nmedian per-position norm of Pi_T(dC/dp) on held-out demo codes: "
          + ", ".join(f"{v:.1f} at t = {t}" for t, v in scale.items()))
    idx = torch.linspace(0, len(ds) - 1, min(n, len(ds))).long()
    obs, text = ds.obs[idx], data.text[ds.task[idx]]
    grids = {"eq11": (0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 1.0), "unit": (0.03, 0.1, 0.3, 1.0)}
    print(f"\nguidance effect on {len(idx)} held-out observations (N={N}, w=1):")
    print("| step | lambda_max | chunks with other codes | critic score of chosen codes (t=1), mean |")
    print("|---|---:|---:|---:|")
    base = None
    with torch.no_grad():
        for step, grid in grids.items():
            for lam in grid:
                gens = [torch.Generator().manual_seed(int(i)) for i in idx]
                g = Guidance(critic_lambda=lam, euler_steps=N, critic=critic, critic_step=step)
                codes = policy.method.sample(obs, text, g, gens).codes
                base = codes if base is None else base
                score = critic(obs, text, critic.noised(codes, torch.ones(len(idx))), torch.ones(len(idx)))
                print(f"| {step} | {lam:g} | {100 * (codes != base).any(1).float().mean():.0f} % | {score.mean():.2f} |")


if __name__ == "__main__":
    main()
