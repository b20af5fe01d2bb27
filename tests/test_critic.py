"""The codebook critic (paper Sec. IV-D): simplex pieces of Eqs. 11-12, the InfoNCE critic on
pointmass-goal, and critic guidance inside VQActFlow's sampler.

The trained-critic tests share one tiny run (tokenizer 200 steps, a 1-layer policy 50 steps, a
2 × 64 × 4 critic 500 steps): about 40 s on a quiet 2-core machine."""
from __future__ import annotations

import itertools
import math

import pytest
import torch

from methods.common.simplex import entropy_weight, project_simplex, tangent
from tests.conftest import TINY


# ---- simplex pieces ---------------------------------------------------------------------------------
def brute_force_projection(v: torch.Tensor) -> torch.Tensor:
    """argmin_{w in simplex} ||w - v|| by enumerating every support set S (the KKT solution on S is
    w_S = v_S - (sum v_S - 1) / |S|, zero elsewhere); exact for small K."""
    K = len(v)
    best, best_d = None, math.inf
    for r in range(1, K + 1):
        for S in itertools.combinations(range(K), r):
            S = list(S)
            w = torch.zeros(K, dtype=v.dtype)
            w[S] = v[S] - (v[S].sum() - 1) / r
            if (w >= -1e-12).all():
                d = float(((w - v) ** 2).sum())
                if d < best_d:
                    best, best_d = w, d
    return best


def test_projection_is_on_the_simplex_and_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    for K in (1, 2, 3, 4, 5):
        v = torch.randn(60, K, generator=g, dtype=torch.float64) * 2
        w = project_simplex(v)
        assert (w >= 0).all()
        torch.testing.assert_close(w.sum(-1), torch.ones(60, dtype=torch.float64))
        for i in range(len(v)):
            torch.testing.assert_close(w[i], brute_force_projection(v[i]), atol=1e-10, rtol=0)


def test_projection_is_vectorised_and_idempotent_on_simplex_points():
    g = torch.Generator().manual_seed(1)
    v = torch.randn(3, 4, 7, generator=g)
    w = project_simplex(v)
    torch.testing.assert_close(w[1, 2], project_simplex(v[1, 2]))
    p = torch.randn(5, 4, 9, generator=g).softmax(-1)
    torch.testing.assert_close(project_simplex(p), p, atol=1e-6, rtol=0)
    onehot = torch.eye(6)
    assert torch.equal(project_simplex(onehot), onehot)
    torch.testing.assert_close(project_simplex(w), w, atol=1e-6, rtol=0)


def test_tangent_sums_to_zero_per_position():
    g = torch.randn(4, 3, 16, generator=torch.Generator().manual_seed(2))
    torch.testing.assert_close(tangent(g).sum(-1), torch.zeros(4, 3), atol=1e-5, rtol=0)


def test_entropy_weight():
    K = 32
    uniform = torch.full((2, 3, K), 1.0 / K)
    onehot = torch.nn.functional.one_hot(torch.tensor([[0, 5, 31]]), K).float()
    torch.testing.assert_close(entropy_weight(uniform, 2.0), torch.zeros(2, 3, 1), atol=1e-5, rtol=0)
    assert torch.equal(entropy_weight(onehot, 2.0), torch.full((1, 3, 1), 2.0))
    mid = torch.randn(10, K).softmax(-1)
    lam = entropy_weight(mid, 1.0)
    assert lam.shape == (10, 1) and ((lam > 0) & (lam < 1)).all()


# ---- a trained tiny critic ----------------------------------------------------------------------------
# the tiny policy (tests/conftest.py: trained once per test run) and a small critic on top of it
SETS = TINY + ["critic.layers=2", "critic.d_model=64", "critic.steps=500", "critic.batch_size=32"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_run, results_root):
    import shutil

    from harness.protocol.config import resolve
    from harness.stages.pipeline import ensure_critic, load_critic, load_policy

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("critic-results") / "root"
    shutil.copytree(results_root, root)  # the tiny policy is a cache hit: only the critic trains
    cfg = resolve("cpu", None, SETS, method="vqactflow", suite="pointmass-goal")
    folder = ensure_critic(cfg, root, progress=False)
    assert folder.parent.parent.name == tiny_run.name
    policy = load_policy(folder.parent.parent)
    return cfg, root, folder, policy, load_critic(folder, policy)


def test_critic_stage_outputs_and_cache(trained):
    from harness.protocol.config import resolve
    from harness.stages.pipeline import critic_dir, ensure_critic

    cfg, root, folder, _, _ = trained
    state = torch.load(folder / "critic.pt", weights_only=True)
    assert state["critic"]["steps"] == 500 and (folder / "config.json").exists()
    assert (folder / "critic_accuracy.md").exists() and (folder / "critic_accuracy.csv").exists()
    mtime = (folder / "critic.pt").stat().st_mtime_ns
    assert ensure_critic(cfg, root, progress=False) == folder  # cache hit
    assert (folder / "critic.pt").stat().st_mtime_ns == mtime
    other = resolve("cpu", None, SETS + ["critic.lr=1e-3"], method="vqactflow", suite="pointmass-goal")
    assert critic_dir(other, folder.parent.parent) != folder  # other settings: a critic of their own


def test_load_critic_without_a_critic_is_a_clear_error(trained, tmp_path):
    from harness.stages.pipeline import load_critic

    with pytest.raises(FileNotFoundError, match="harness train-critic"):
        load_critic(tmp_path / "critic", trained[3])


def test_critic_ranks_positives_above_every_negative_kind(trained):
    """Chance is 50 % per pair (12.5 % for beating all seven). The held-out set is 8 demos (123
    chunks, 4 draws of negatives each), so 75 % is many standard errors above chance; wrong language
    must be clearly learnt because on pointmass the instruction alone decides the corner."""
    import csv

    with (trained[2] / "critic_accuracy.csv").open() as f:
        acc = {r["negative"]: float(r["acc_noised"]) for r in csv.DictReader(f)}
    assert set(acc) == {"all", "temporal_shuffle", "code_replacement", "wrong_observation", "cross_demo_swap",
                        "temporal_shift", "wrong_language", "wrong_vision"}
    low = {k: v for k, v in acc.items() if k != "all" and v < 0.75}
    assert not low, f"critic accuracy below 75 % for {low}"
    assert acc["wrong_language"] >= 0.85, acc
    assert acc["all"] >= 0.4, acc


def test_negatives_differ_from_their_positives(trained):
    from harness.stages.pipeline import build_data
    from methods.vqactflow.critic import ContrastiveData, candidates

    cfg, root, _, policy, _ = trained
    data = build_data(cfg, root, progress=False)
    cd = ContrastiveData(data.train, data.text, policy.method.tokenizer)
    torch.manual_seed(0)
    batch = cd.batch(torch.randint(len(cd), (256,)))
    obs, text, codes, valid = candidates(batch, policy.method.tokenizer.codebook_size, 0.5)
    changed = ((obs != obs[:, :1]).flatten(2).any(2) | (text != text[:, :1]).flatten(2).any(2)
               | (codes != codes[:, :1]).flatten(2).any(2))  # (B, 8)
    assert not changed[:, 0].any() and changed[:, 1:][valid[:, 1:]].all()
    assert valid[:, 1:].float().mean() > 0.9
    ep, t = batch["episode"], batch["t"]
    shift_idx = cd.ep_start[batch["index"]] + (t + 1) % cd.ep_len[batch["index"]]
    assert (cd.ds.episode[shift_idx] == ep).all()
    same_task = data.train.task[torch.cdist(batch["obs_vision"], data.train.obs).argmin(1)]
    assert (same_task == batch["task"]).all()


def test_lambda_zero_gives_exactly_the_unguided_trajectory(trained):
    from methods.base import Guidance

    _, _, _, policy, critic = trained
    B = 3
    obs = torch.randn(B, policy.method.spec.obs_dim, generator=torch.Generator().manual_seed(0))
    text = policy.text[torch.tensor([0, 1, 2])]
    p = torch.rand(B, 4, 128).softmax(-1)
    assert critic.guide(p, 0.5, obs, text, 0.0) is p

    def run(g):
        gens = [torch.Generator().manual_seed(10 + b) for b in range(B)]
        return policy.method.sample(obs, text, g, gens)

    plain = run(Guidance(euler_steps=6))
    zero = run(Guidance(euler_steps=6, critic_lambda=0.0, critic=critic))
    assert torch.equal(plain.actions, zero.actions) and torch.equal(plain.probs, zero.probs)
    guided = run(Guidance(euler_steps=6, critic_lambda=5.0, critic=critic))
    assert not torch.equal(guided.probs, plain.probs)
    assert (guided.probs >= 0).all()
    torch.testing.assert_close(guided.probs.sum(-1), torch.ones(B, 6, 4), atol=1e-5, rtol=0)
    # row 1 alone gives the same guided chunk as inside the batch (rows never interact)
    alone = policy.method.sample(obs[1:2], text[1:2], Guidance(euler_steps=6, critic_lambda=5.0, critic=critic),
                                 [torch.Generator().manual_seed(11)])
    # (float32 kernels of batch 1 and batch 3 differ in the last bits, which the critic's step amplifies;
    # a row mixed with another would differ by far more)
    torch.testing.assert_close(alone.probs[0], guided.probs[1], atol=5e-5, rtol=0)


def test_guidance_step_follows_eqs_11_12(trained):
    _, _, _, policy, critic = trained
    K, L = critic.K, critic.L
    obs = torch.randn(2, policy.method.spec.obs_dim)
    text = policy.text[:2]
    p = (torch.randn(2, L, K) * 3).softmax(-1)
    x = p.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(critic(obs, text, x, torch.full((2,), 0.7)).sum(), x)
    H = -(p * p.log()).sum(-1, keepdim=True)
    lam = 0.3 * (1 - H / math.log(K))
    want = project_simplex(p + lam * (g - g.mean(-1, keepdim=True)))
    torch.testing.assert_close(critic.guide(p, 0.7, obs, text, 0.3), want, atol=1e-6, rtol=0)


def test_unit_step_normalises_the_tangent_gradient_per_position(trained):
    """The scale-free variant: p~ = Proj[p + lambda(p) d / ||d||], d = Pi_T(dC/dp), per position."""
    _, _, _, policy, critic = trained
    K, L = critic.K, critic.L
    obs, text = torch.randn(2, policy.method.spec.obs_dim), policy.text[:2]
    p = (torch.randn(2, L, K) * 3).softmax(-1)
    x = p.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(critic(obs, text, x, torch.full((2,), 0.7)).sum(), x)
    d = g - g.mean(-1, keepdim=True)
    d = d / d.norm(dim=-1, keepdim=True)
    lam = 0.3 * (1 - (-(p * p.log()).sum(-1, keepdim=True)) / math.log(K))
    want = project_simplex(p + lam * d)
    got = critic.guide(p, 0.7, obs, text, 0.3, "unit")
    torch.testing.assert_close(got, want, atol=1e-6, rtol=0)
    # the step is at most lambda_max in L2 per position, whatever the critic's scale (before projection,
    # and the projection onto a convex set never lengthens it)
    assert ((got - p).norm(dim=-1) <= 0.3 + 1e-5).all()
    scaled = critic.guide(p, 0.7, obs, text, 0.3, "eq11")
    assert not torch.allclose(scaled, got)


def test_cfg_weight_and_critic_lambda_reach_the_workers_sampler(trained, capsys):
    """Through the CLI with a pool of two worker processes: the episode rows record the w and lambda
    asked for, and the actions the workers executed change with each (jerk and return are functions of
    the executed actions), so neither setting is dropped on its way to the sampler in the worker."""
    from harness.cli import main
    from harness.stages.evaluator import read_rows

    cfg, root, folder, _, _ = trained
    run_dir = folder.parent.parent

    def rows(*flags):
        before = set((run_dir / "eval").iterdir()) if (run_dir / "eval").exists() else set()
        args = ["eval", "--results", str(root), "--suite", "pointmass-goal", "--method", "vqactflow", "--quiet"]
        for s in SETS + ["eval.episodes=2", "eval.workers=2", "eval.seed=11"]:  # evaluations no other test made
            args += ["--set", s]
        assert main(args + list(flags)) == 0
        (new,) = set((run_dir / "eval").iterdir()) - before
        return read_rows(new / "episodes.csv")

    def executed(rs):
        return [(r["task"], r["episode"], r["steps"], r["return"], r["peak_jerk"], r["rms_jerk"]) for r in rs]

    plain = rows()
    cfg3 = rows("--cfg-weight", "3")
    critic = rows("--critic-lambda", "5")
    assert {(r["cfg_weight"], r["critic_lambda"]) for r in plain} == {("1.0", "0.0")}
    assert {(r["cfg_weight"], r["critic_lambda"]) for r in cfg3} == {("3.0", "0.0")}
    assert {(r["cfg_weight"], r["critic_lambda"]) for r in critic} == {("1.0", "5.0")}
    assert len(plain) == len(cfg3) == len(critic) == 8
    assert executed(cfg3) != executed(plain) and executed(critic) != executed(plain)
