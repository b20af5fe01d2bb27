"""How often a trained token policy's sampler ends on the right codes (issue 21, VQActFlow on libero-goal).

The training log's code accuracy is the argmax of the logits at flow times t ~ U(0, 1) given the
interpolant x_t of the TRUE codes; near t = 1 the input nearly is the answer. What the evaluator executes
is different: the codes the Euler sampler ends on from noise. This script measures, on held-out (val)
and training chunks, for each CFG weight given:

- the share of positions whose sampled code equals the tokenizer's code of the demo chunk, and the share
  of chunks right at every position;
- per Euler step, the accuracy of the argmax of p (the policy's running preference) and its entropy;
- the L1 of the decoded chunk against the demo chunk (all H steps and the first 8, the cpu preset's
  n_exec), beside the tokenizer's own reconstruction L1 (normalised action units);
- the same for "teacher forcing" at fixed t (x_t from the true codes), to compare with training's number.

Usage: experiments/sampled_codes.py RUN_DIR [N_SAMPLES] [W ...] [--tau T1,T2,...]
  RUN_DIR: a finished VQActFlow training (results/runs/<suite>/vqactflow/<key>: it reads the logits); the demos
  are read from that root's cache. Default 512 samples, w = 1 and 4. --tau: the sampler also at these
  temperatures (eval.temperature, p = softmax(h~ / tau)), held-out chunks only.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from harness.stages.data import ChunkDataset, split_episodes  # noqa: E402
from harness.stages.pipeline import ensure_demos, load_policy  # noqa: E402
from methods.base import Guidance  # noqa: E402
from methods.common.flow import ot_path  # noqa: E402


def measure(policy, ds: ChunkDataset, idx: torch.Tensor, w: float, euler: int, tau: float = 1.0) -> dict:
    m = policy.method
    obs, task, target = ds.obs[idx], ds.task[idx], ds.actions[idx]
    text = policy.text[task]
    with torch.no_grad():
        zq, k_star = m.tokenizer.codes(target)
        recon = m.tokenizer.decode(zq)
        gens = [torch.Generator().manual_seed(int(i)) for i in range(len(idx))]
        s = m.sample(obs, text, Guidance(cfg_weight=w, euler_steps=euler, temperature=tau), gens,
                     trace=True)
    right = (s.codes == k_star)
    p = s.trace["probs"]  # (B, N, L, K)
    step_acc = (p.argmax(-1) == k_star[:, None]).float().mean((0, 2)).numpy()
    step_ent = torch.special.entr(p.clamp(min=0)).sum(-1).mean((0, 2)).numpy()
    return {"pos_acc": right.float().mean().item(), "chunk_acc": right.all(1).float().mean().item(),
            "step_acc": step_acc, "step_entropy": step_ent,
            "l1": (s.actions - target).abs().mean().item(), "recon_l1": (recon - target).abs().mean().item(),
            "first_step_l1": (s.actions[:, :8] - target[:, :8]).abs().mean().item()}


def teacher_forced(policy, ds: ChunkDataset, idx: torch.Tensor, ts=(0.0, 0.1, 0.3, 0.5, 0.7, 0.9)) -> dict:
    m = policy.method
    obs, text, target = ds.obs[idx], policy.text[ds.task[idx]], ds.actions[idx]
    out = {}
    with torch.no_grad():
        zq, k_star = m.tokenizer.codes(target)
        x1 = m.latent.target(zq)
        g = torch.Generator().manual_seed(0)
        x0 = torch.randn(x1.shape, generator=g)
        ctx = m.context(obs, text)
        for t in ts:
            tb = torch.full((len(idx),), t)
            logits = m.net(ot_path(x0, x1, tb), tb, ctx)
            out[t] = (logits.argmax(-1) == k_star).float().mean().item()
    return out


def main(run_dir: str, n: int = 512, weights=(1.0, 4.0), taus=()) -> None:
    run = Path(run_dir)
    policy = load_policy(run)
    cfg = policy.cfg
    suite, episodes, _ = ensure_demos(cfg, run.parents[3], progress=False)
    train_eps, val_eps = split_episodes(episodes, cfg.data.val_every)
    np.set_printoptions(precision=2, suppress=True, linewidth=160)
    print(f"{run.name}: {cfg.method}, {cfg.train.steps} steps, K {cfg.tokenizer.codebook_size}, "
          f"L {policy.method.tokenizer.seq_len}, {len(train_eps)} train / {len(val_eps)} val demos")
    for name, eps in (("val", val_eps), ("train", train_eps)):
        ds = ChunkDataset(eps, suite.task_ids, cfg.data.horizon, policy.norm)
        idx = torch.randperm(len(ds), generator=torch.Generator().manual_seed(0))[:n]
        tf = teacher_forced(policy, ds, idx)
        print(f"[{name}] teacher-forced argmax accuracy at t: " + ", ".join(f"{t:.1f}: {a:.3f}" for t, a in tf.items()))
        for w in weights:
            r = measure(policy, ds, idx, w, 10)
            print(f"[{name}] w = {w:g}: sampled codes right {r['pos_acc']:.3f} per position, {r['chunk_acc']:.3f} "
                  f"per chunk; decoded L1 {r['l1']:.4f} (first 8 steps {r['first_step_l1']:.4f}; tokenizer's "
                  f"reconstruction {r['recon_l1']:.4f})")
            print(f"    per Euler step, argmax accuracy {r['step_acc']}  entropy {r['step_entropy']}")
            for tau in taus if name == "val" else ():
                r = measure(policy, ds, idx, w, 10, tau)
                print(f"[{name}] w = {w:g}, tau = {tau:g}: sampled codes right {r['pos_acc']:.3f} per position, "
                      f"{r['chunk_acc']:.3f} per chunk; decoded L1 {r['l1']:.4f}")


if __name__ == "__main__":
    args, taus = sys.argv[1:], ()
    if "--tau" in args:
        i = args.index("--tau")
        taus, args = tuple(float(t) for t in args[i + 1].split(",")), args[:i] + args[i + 2:]
    main(args[0], int(args[1]) if len(args) > 1 else 512, tuple(float(w) for w in args[2:]) or (1.0, 4.0), taus)
