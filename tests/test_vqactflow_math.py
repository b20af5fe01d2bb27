"""Unit tests of the flow math and VQActFlow's sampling (Eqs. 3, 6-10)."""
import torch

from harness.config import resolve
from harness.tokenizer import VQVAE
from methods.base import PolicySpec
from methods.base import Guidance
from methods.common.flow import cfg_combine, euler, guided_forward, ot_path, time_grid
from methods.vqactflow.policy import VQActFlow

SPEC = PolicySpec(obs_dim=4, action_dim=2, horizon=16, text_dim=384, task_ids=("a", "b"))


def tiny_policy(seed=0):
    cfg = resolve("cpu", overrides=["model.d_model=32", "model.layers=1", "model.heads=2",
                                    "tokenizer.codebook_size=16", "tokenizer.channels=16"])
    torch.manual_seed(seed)
    tok = VQVAE(SPEC.action_dim, SPEC.horizon, cfg.tokenizer)
    policy = VQActFlow(SPEC, cfg, tok).eval()
    # give the zero-initialised output layers weights, so guidance has something to act on
    for p in policy.net.parameters():
        torch.nn.init.normal_(p, std=0.2)
    return policy


def gens(n, seed=0):
    return [torch.Generator().manual_seed(seed + i) for i in range(n)]


def test_ot_path_endpoints_and_grid():
    x0, x1 = torch.randn(3, 4, 5), torch.randn(3, 4, 5)
    assert torch.allclose(ot_path(x0, x1, torch.zeros(3)), x0)
    assert torch.allclose(ot_path(x0, x1, torch.ones(3)), x1)
    assert torch.allclose(ot_path(x0, x1, torch.full((3,), 0.25)), 0.75 * x0 + 0.25 * x1)
    assert time_grid(4) == [0.0, 0.25, 0.5, 0.75]  # 1 / (1 - t) is never evaluated at t = 1


def test_cfg_weight_one_is_exactly_conditional():
    c, n = torch.randn(2, 4, 16), torch.randn(2, 4, 16)
    assert cfg_combine(c, n, 1.0) is c
    assert torch.allclose(cfg_combine(c, n, 0.0), n)
    assert torch.allclose(cfg_combine(c, n, 3.0), n + 3 * (c - n))


def test_batched_cfg_forward_equals_two_passes():
    policy = tiny_policy()
    obs, text = torch.randn(2, 4), torch.randn(2, 384)
    x, t = torch.randn(2, 4, policy.tokenizer.embed_dim), torch.full((2,), 0.3)
    ctx, ctx_null = policy.context(obs, text), policy.conditioner.null_context(obs, text)
    batched = guided_forward(policy.net, x, t, ctx, ctx_null, 2.5)
    two = cfg_combine(policy.net(x, t, ctx), policy.net(x, t, ctx_null), 2.5)
    assert torch.allclose(batched, two, atol=1e-5)
    # at w = 1 the batched path reduces to the conditional pass
    assert torch.allclose(guided_forward(policy.net, x, t, ctx, ctx_null, 1.0), policy.net(x, t, ctx))


def test_posterior_mean_of_one_hot_is_that_code_and_velocity_formula():
    E = torch.randn(16, 8)
    p = torch.nn.functional.one_hot(torch.tensor([[3, 7]]), 16).float()  # (1, L=2, K)
    mu = p @ E
    assert torch.allclose(mu[0, 0], E[3]) and torch.allclose(mu[0, 1], E[7])
    # the OT velocity (mu - x) / (1 - t) carries x to mu exactly by t = 1 when mu is fixed
    x0 = torch.randn(1, 2, 8)
    x1 = euler(x0, lambda x, t: (mu - x) / (1 - t), n_steps=10)
    assert torch.allclose(x1, mu, atol=1e-5)


def test_sample_shapes_and_probabilities():
    policy = tiny_policy()
    B, N = 3, 5
    s = policy.sample(torch.randn(B, 4), torch.randn(B, 384), Guidance(cfg_weight=2.0, euler_steps=N), gens(B))
    L, K = policy.tokenizer.seq_len, policy.tokenizer.codebook_size
    assert s.actions.shape == (B, 16, 2) and s.codes.shape == (B, L) and s.probs.shape == (B, N, L, K)
    assert L == 16 // 4
    assert torch.allclose(s.probs.sum(-1), torch.ones(B, N, L), atol=1e-5)


def test_sampling_is_per_row_deterministic():
    """Row b depends only on generators[b]: batch composition never changes an episode's chunk."""
    policy = tiny_policy()
    obs, text = torch.randn(3, 4), torch.randn(3, 384)
    g = Guidance(cfg_weight=2.0, euler_steps=4)
    full = policy.predict_chunk(obs, text, g, gens(3))
    alone = policy.predict_chunk(obs[1:2], text[1:2], g, [torch.Generator().manual_seed(1)])
    assert torch.allclose(full[1:2], alone, atol=1e-5)


def test_w1_prediction_equals_conditional_integration():
    policy = tiny_policy()
    obs, text = torch.randn(2, 4), torch.randn(2, 384)
    out = policy.sample(obs, text, Guidance(cfg_weight=1.0, euler_steps=6), gens(2))
    # manual conditional-only integration of Eqs. 7-8
    ctx = policy.context(obs, text)
    x = torch.stack([torch.randn(4, policy.tokenizer.embed_dim, generator=g) for g in gens(2)])
    for t in time_grid(6):
        p = policy.net(x, torch.full((2,), t), ctx).softmax(-1)
        x = x + ((p @ policy.tokenizer.codebook) - x) / (1 - t) / 6
    assert torch.equal(policy.tokenizer.nearest(x), out.codes)


def test_vfm_loss_is_cross_entropy_summed_over_positions():
    """Eq. 6 recomputed by hand with the same random draws (x0, t, dropout mask)."""
    policy = tiny_policy()
    batch = {"obs": torch.randn(5, 4), "text": torch.randn(5, 384), "actions": torch.rand(5, 16, 2) * 2 - 1}
    torch.manual_seed(0)
    loss, metrics = policy.loss(batch)
    torch.manual_seed(0)
    x1, k = policy.tokenizer.codes(batch["actions"])
    x0, t = torch.randn_like(x1), torch.rand(5)
    drop = torch.rand(5) < policy.cond_drop
    h = policy.net((1 - t)[:, None, None] * x0 + t[:, None, None] * x1, t,
                   policy.context(batch["obs"], batch["text"], drop))  # (B, L, K)
    manual = -(h.gather(-1, k[..., None])[..., 0] - h.logsumexp(-1)).sum(1).mean()
    assert torch.allclose(loss, manual, atol=1e-5)
    assert 0 <= metrics["code_acc"] <= 1


def test_frozen_tokenizer_never_updates_its_codebook():
    policy = tiny_policy()
    before = policy.tokenizer.codebook.clone()
    policy.train()
    assert not policy.tokenizer.training
    batch = {"obs": torch.randn(8, 4), "text": torch.randn(8, 384), "actions": torch.rand(8, 16, 2)}
    policy.loss(batch)[0].backward()
    assert torch.equal(before, policy.tokenizer.codebook)


def test_cfg_at_w_3_equals_a_hand_integration_of_eq_9_on_the_logits():
    """At w != 1 the sampler combines the LOGITS, h~ = h_null + w (h_c - h_null) (Eq. 9), then p = softmax
    (Eq. 10), mu = p E (Eq. 7), v = (mu - x) / (1 - t) (Eq. 8): written out here with two separate
    forward passes (the sampler batches them), so a sampler that guided the probabilities, the velocity,
    or used (1 + w) would differ."""
    policy = tiny_policy()
    obs, text = torch.randn(3, 4), torch.randn(3, 384)
    w, N = 3.0, 5
    out = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N), gens(3))
    ctx, ctx_null = policy.context(obs, text), policy.conditioner.null_context(obs, text)
    E = policy.tokenizer.codebook
    x = torch.stack([torch.randn(4, policy.tokenizer.embed_dim, generator=g) for g in gens(3)])
    probs = []
    with torch.no_grad():
        for i in range(N):
            t = i / N
            h_c = policy.net(x, torch.full((3,), t), ctx)
            h_null = policy.net(x, torch.full((3,), t), ctx_null)
            p = torch.softmax(h_null + w * (h_c - h_null), dim=-1)
            probs.append(p)
            x = x + ((p @ E) - x) / (1 - t) / N
    torch.testing.assert_close(out.probs, torch.stack(probs, dim=1), rtol=1e-4, atol=1e-5)
    assert torch.equal(policy.tokenizer.nearest(x), out.codes)
    # and the guided probabilities are not the conditional ones: w acts
    cond = policy.sample(obs, text, Guidance(cfg_weight=1.0, euler_steps=N), gens(3))
    assert not torch.allclose(cond.probs, out.probs, atol=1e-3)
