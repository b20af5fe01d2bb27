"""What one critic-guided Euler step costs, and whether skipping critic passes where lambda(t) is small
could help (performance goal 1: critic guidance <= 1.15x unguided).

    .venv/bin/python bench/critic_cost.py [--preset cpu] [--run results/runs/metaworld-goal/vqactflow/<key>
                                           --critic <run>/critics/<key>] [--repeats 300]

Part 0: ``harness bench latency`` (per chunk, the four guidance settings of paper Table V) with the
goals beside the ratios (critic <= 1.15x, CFG + critic <= 1.3x unguided).
Part 1, at the preset's sizes with fresh weights, batch 1, one thread: milliseconds of one DiT forward
(what an unguided Euler step costs), of the critic's forward alone, and of ``Critic.guide`` (forward,
backward to p, the entropy weight, the simplex projection), interleaved so load hits them alike.
Part 2, with a trained policy and its critic: lambda(t) / lambda_max (Eq. 12) per Euler step, over
the first chunks of one episode per task (max over the L positions; mean and min over chunks). A pass
can only be skipped without changing p where lambda is about 0 at every position.
Part 3 (``--tried``): two ways to make the exact pass cheaper, timed against the module's forward +
backward: a hand-written functional copy of ``nn.TransformerEncoderLayer`` (checked bit-identical)
and ``torch.compile`` of the critic (compile time printed; not bit-identical).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


GOALS = {"critic": 1.15, "cfg+critic": 1.3}


def part0(preset: str, rounds: int) -> None:
    from harness.scale.bench import latency

    rows = latency(preset, rounds, threads=1, progress=False)
    print(f"per chunk, preset {preset}, batch 1, 1 thread, medians of {rounds} interleaved rounds")
    print("| setting | ms | ratio to unguided | goal |\n|---|---|---|---|")
    for r in rows:
        goal = GOALS.get(r["config"])
        verdict = "" if goal is None else f"<= {goal}x: {'met' if float(r['ratio']) <= goal else 'NOT met'}"
        print(f"| {r['config']} | {r['median_ms']} | {r['ratio']} | {verdict} |")
    print()


def part1(preset: str, repeats: int) -> None:
    from harness.scale.bench import build

    cfg, policy, critic = build(preset)
    critic.requires_grad_(False)
    obs, text = torch.randn(1, 39), torch.randn(1, 384)
    L, K = policy.tokenizer.seq_len, policy.tokenizer.codebook_size
    p = torch.softmax(torch.randn(1, L, K), -1)
    x = torch.randn(1, L, policy.tokenizer.embed_dim)
    t = torch.full((1,), 0.5)
    ctx = policy.context(obs, text)
    jobs = {
        "DiT forward (one unguided Euler step)": lambda: policy.net(x, t, ctx),
        "critic context token (frozen obs encoder + fusion MLP)":
            lambda: critic.fuse(torch.cat([critic.obs_encoder(obs).flatten(1), text], -1)),
        "critic forward": lambda: critic(obs, text, p, t),
        "critic guide (forward + backward + projection)": lambda: critic.guide(p, 0.5, obs, text, 1.0),
    }
    times: dict[str, list[float]] = {k: [] for k in jobs}
    with torch.no_grad():
        for f in jobs.values():
            for _ in range(10):
                f()
        for _ in range(repeats):
            for k, f in jobs.items():
                t0 = time.perf_counter()
                f()
                times[k].append(1000 * (time.perf_counter() - t0))
    base = statistics.median(times["DiT forward (one unguided Euler step)"])
    print(f"preset {preset}, batch 1, {torch.get_num_threads()} thread(s), medians of {repeats}")
    print("| pass | ms | / DiT forward |\n|---|---|---|")
    for k, v in times.items():
        print(f"| {k} | {statistics.median(v):.2f} | {statistics.median(v) / base:.2f} |")
    guide = statistics.median(times["critic guide (forward + backward + projection)"])
    print(f"critic guidance at every Euler step: about {1 + guide / base:.2f}x unguided (goal <= 1.15x needs a "
          f"guided step under {0.15 * base:.2f} ms)")


def part2(run: Path, critic_dir: Path, chunks: int) -> None:
    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import load_critic, load_policy
    from methods.base import Guidance

    policy = load_policy(run)
    critic = load_critic(critic_dir, policy)
    suite = make_suite(policy.cfg.data.suite)
    lam = []
    for task in suite.task_ids:
        env = suite.make_env(task)
        obs, _ = env.reset(seed=suite.eval_init(task, 0)[0], options={"init_index": suite.eval_init(task, 0)[1]})
        for k in range(chunks):
            o = policy.obs_batch(np.asarray(obs)[None])
            txt = policy.text[[policy.task_ids.index(task)]]
            s = policy.method.sample(o, txt, Guidance(1.0, 1.0, policy.cfg.eval.euler_steps, critic),
                                     [torch.Generator().manual_seed(k)], trace=True)
            lam.append(s.trace["lambda"][0].numpy())  # (N, L), lambda_max = 1
            a = policy.norm.unact(s.actions.numpy())[0]
            for j in range(policy.cfg.eval.n_exec):
                obs, *_ = env.step(a[j])
        env.close()
    r = np.stack(lam).max(-1)  # (chunks, N): max over positions
    print(f"\n{run.name} on {suite.name}: lambda(t) / lambda_max per Euler step, {len(r)} chunks "
          f"({chunks} per task), max over the {lam[0].shape[1]} positions")
    print("| Euler step | " + " | ".join(str(i) for i in range(r.shape[1])) + " |")
    print("|---|" + "---|" * r.shape[1])
    print("| mean over chunks | " + " | ".join(f"{v:.2f}" for v in r.mean(0)) + " |")
    print("| min over chunks | " + " | ".join(f"{v:.2f}" for v in r.min(0)) + " |")


def _mha(x, m):
    """``nn.MultiheadAttention(x, x, x)`` (batch_first, no mask) as ``F.multi_head_attention_forward``
    computes it, op for op."""
    import torch.nn.functional as F

    B, L, E = x.shape
    H = m.num_heads
    hd = E // H
    proj = F.linear(x.transpose(1, 0), m.in_proj_weight, m.in_proj_bias)
    proj = proj.unflatten(-1, (3, E)).unsqueeze(0).transpose(0, -2).squeeze(-2).contiguous()
    q, k, v = (proj[i].view(L, B * H, hd).transpose(0, 1).view(B, H, L, hd) for i in range(3))
    o = F.scaled_dot_product_attention(q, k, v, None, 0.0, False)
    o = F.linear(o.permute(2, 0, 1, 3).contiguous().view(B * L, E), m.out_proj.weight, m.out_proj.bias)
    return o.view(L, B, E).transpose(1, 0)


def _encoder(x, enc):
    """``nn.TransformerEncoder`` of pre-norm GELU layers, functionally."""
    import torch.nn.functional as F

    def ln(x, n):
        return F.layer_norm(x, n.normalized_shape, n.weight, n.bias, n.eps)

    for lay in enc.layers:
        x = x + _mha(ln(x, lay.norm1), lay.self_attn)
        x = x + F.linear(F.gelu(F.linear(ln(x, lay.norm2), lay.linear1.weight, lay.linear1.bias)),
                         lay.linear2.weight, lay.linear2.bias)
    return ln(x, enc.norm)


def part3(preset: str, repeats: int) -> None:
    from harness.scale.bench import build

    cfg, policy, critic = build(preset)
    critic.requires_grad_(False)
    obs, text = torch.randn(1, 39), torch.randn(1, 384)
    p = torch.softmax(torch.randn(1, policy.tokenizer.seq_len, policy.tokenizer.codebook_size), -1)
    t = torch.full((1,), 0.5)
    x = torch.randn(1, policy.tokenizer.seq_len + 1, cfg.critic.d_model)

    def grad(f, inp):
        inp = inp.detach().requires_grad_(True)
        with torch.enable_grad():
            return torch.autograd.grad(f(inp).sum(), inp)[0]

    def med(f):
        for _ in range(10):
            f()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            ts.append(1000 * (time.perf_counter() - t0))
        return statistics.median(ts)

    same = torch.equal(grad(critic.encoder, x), grad(lambda v: _encoder(v, critic.encoder), x))
    a, b = med(lambda: grad(critic.encoder, x)), med(lambda: grad(lambda v: _encoder(v, critic.encoder), x))
    print(f"\ncritic encoder forward + backward: nn.TransformerEncoder {a:.2f} ms, functional copy {b:.2f} ms "
          f"({'bit-identical' if same else 'NOT bit-identical'} gradients)")
    full = lambda v: critic(obs, text, v, t)  # noqa: E731
    t0 = time.perf_counter()
    compiled = torch.compile(critic, dynamic=False)
    g_c = grad(lambda v: compiled(obs, text, v, t), p)
    t_compile = time.perf_counter() - t0
    e, c = med(lambda: grad(full, p)), med(lambda: grad(lambda v: compiled(obs, text, v, t), p))
    gap = float((g_c - grad(full, p)).abs().max())
    print(f"whole critic forward + backward to p: eager {e:.2f} ms, torch.compile {c:.2f} ms after {t_compile:.0f} s "
          f"of compilation (gradients differ by up to {gap:.1e})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--repeats", type=int, default=300, help="timed passes in parts 1 and 3")
    ap.add_argument("--rounds", type=int, default=20, help="rounds of the per-chunk latency (part 0)")
    ap.add_argument("--run", help="a trained VQActFlow run directory (part 2)")
    ap.add_argument("--critic", help="its critic folder, <run>/critics/<key> (part 2)")
    ap.add_argument("--chunks", type=int, default=3, help="chunks per task in part 2")
    ap.add_argument("--tried", action="store_true", help="part 3: the functional layer and torch.compile")
    a = ap.parse_args()
    torch.set_num_threads(1)
    part0(a.preset, a.rounds)
    part1(a.preset, a.repeats)
    if a.run and a.critic:
        part2(Path(a.run), Path(a.critic), a.chunks)
    if a.tried:
        part3(a.preset, a.repeats)


if __name__ == "__main__":
    main()
