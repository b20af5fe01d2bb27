"""Unit tests of the flow math and VQActFlow's sampling (Eqs. 3, 6-10)."""
import torch

from harness.protocol.config import resolve
from harness.stages.tokenizer import VQVAE
from methods.base import Guidance, PolicySpec
from methods.common.flow import cfg_combine, euler, guided_forward, ot_path, time_grid
from methods.vqactflow.policy import VQActFlow

SPEC = PolicySpec(obs_dim=4, action_dim=2, horizon=16, text_dim=384, task_ids=("a", "b"))


def tiny_policy(seed=0):
    # the scaled flow space (s != 1), so the hand computations below check where s enters
    cfg = resolve("cpu", overrides=["model.d_model=32", "model.layers=1", "model.heads=2",
                                    "tokenizer.codebook_size=16", "tokenizer.channels=16",
                                    'methods.vqactflow.latent_scale="codebook_rms"'])
    torch.manual_seed(seed)
    tok = VQVAE(SPEC.action_dim, SPEC.horizon, cfg.tokenizer)
    set_codebook(tok, 0.16 * torch.randn(16, cfg.tokenizer.embed_dim))  # a trained codebook's scale
    policy = VQActFlow(SPEC, cfg, tok).eval()
    # give the zero-initialised output layers weights, so guidance has something to act on
    for p in policy.net.parameters():
        torch.nn.init.normal_(p, std=0.2)
    return policy


def set_codebook(tok, E):
    """Give an untrained VQ-VAE the codebook E (K, d_e), as k-means initialisation would."""
    tok.vq._codebook.embed.data.copy_(E[None])
    tok.vq._codebook.initted.fill_(True)
    assert torch.equal(tok.codebook, E)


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
    # manual conditional-only integration of Eqs. 7-8, on the codes in flow space E / s
    E = policy.tokenizer.codebook / policy.tokenizer.codebook.pow(2).mean().sqrt()
    ctx = policy.context(obs, text)
    x = torch.stack([torch.randn(4, policy.tokenizer.embed_dim, generator=g) for g in gens(2)])
    for t in time_grid(6):
        p = policy.net(x, torch.full((2,), t), ctx).softmax(-1)
        x = x + ((p @ E) - x) / (1 - t) / 6
    assert torch.equal(torch.cdist(x.reshape(-1, x.shape[-1]), E).argmin(-1).view(2, -1), out.codes)


def test_vfm_loss_is_cross_entropy_summed_over_positions():
    """Eq. 6 recomputed by hand with the same random draws (x0, t, dropout mask)."""
    policy = tiny_policy()
    batch = {"obs": torch.randn(5, 4), "text": torch.randn(5, 384), "actions": torch.rand(5, 16, 2) * 2 - 1}
    torch.manual_seed(0)
    loss, metrics = policy.loss(batch)
    torch.manual_seed(0)
    zq, k = policy.tokenizer.codes(batch["actions"])
    x1 = zq / policy.tokenizer.codebook.pow(2).mean().sqrt()  # the flow runs on z_q / s, s = the codebook's rms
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


def hand_integration(policy, obs, text, w, N, prob_of=lambda h: torch.softmax(h, dim=-1)):
    """Eqs. 7-10 written out with two separate forward passes (the sampler batches them): h~ = h_null +
    w (h_c - h_null) (Eq. 9), p = prob_of(h~) (Eq. 10: softmax), mu = p E (Eq. 7) on the codes in flow
    space E / s, v = (mu - x) / (1 - t) (Eq. 8), from the noise of gens(B). Returns (probs (B, N, L, K),
    the end codes (B, L))."""
    B = obs.shape[0]
    ctx, ctx_null = policy.context(obs, text), policy.conditioner.null_context(obs, text)
    E = policy.tokenizer.codebook
    E = E / E.pow(2).mean().sqrt()  # the codes in flow space (latent_scale = codebook_rms, tiny_policy's)
    x = torch.stack([torch.randn(4, policy.tokenizer.embed_dim, generator=g) for g in gens(B)])
    probs = []
    with torch.no_grad():
        for i in range(N):
            t = i / N
            h_c = policy.net(x, torch.full((B,), t), ctx)
            h_null = policy.net(x, torch.full((B,), t), ctx_null)
            p = prob_of(h_null + w * (h_c - h_null))
            probs.append(p)
            x = x + ((p @ E) - x) / (1 - t) / N
    return torch.stack(probs, dim=1), torch.cdist(x.reshape(-1, x.shape[-1]), E).argmin(-1).view(B, -1)


def test_cfg_at_w_3_equals_a_hand_integration_of_eq_9_on_the_logits():
    """At w != 1 the sampler combines the LOGITS (Eq. 9), then p = softmax (Eq. 10), mu = p E (Eq. 7),
    v = (mu - x) / (1 - t) (Eq. 8), as ``hand_integration`` writes them out, so a sampler that guided the
    probabilities, the velocity, or used (1 + w) would differ."""
    policy = tiny_policy()
    obs, text = torch.randn(3, 4), torch.randn(3, 384)
    w, N = 3.0, 5
    out = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N), gens(3))
    probs, codes = hand_integration(policy, obs, text, w, N)
    torch.testing.assert_close(out.probs, probs, rtol=1e-4, atol=1e-5)
    assert torch.equal(codes, out.codes)
    # and the guided probabilities are not the conditional ones: w acts
    cond = policy.sample(obs, text, Guidance(cfg_weight=1.0, euler_steps=N), gens(3))
    assert not torch.allclose(cond.probs, out.probs, atol=1e-3)


def test_latent_scale_round_trip_returns_the_exact_codes():
    """Every code's flow-space embedding maps back to that code exactly, in both modes; the default
    scale gives the flow-space codebook unit rms; a one-hot posterior mean over the sampler's codebook
    is exactly the training target of that code (one scale in training and sampling)."""
    from methods.common.latent import CodeLatent
    from methods.common.latent_options import LATENT_SCALES
    from methods.vqactflow.options import VQActFlowOptions

    tok = tiny_policy().tokenizer
    k = torch.arange(16).view(2, 8)  # every code, as a (B, L) batch
    for mode in LATENT_SCALES:
        lat = CodeLatent(tok, mode)
        assert torch.equal(lat.nearest(lat.target(tok.embed(k))), k), mode
        p = torch.nn.functional.one_hot(k, 16).float()
        torch.testing.assert_close(p @ lat.codebook(), lat.target(tok.embed(k)), rtol=0, atol=1e-7)
    rms = CodeLatent(tok, "codebook_rms")
    torch.testing.assert_close(rms.codebook().pow(2).mean(), torch.tensor(1.0))
    assert 0.12 < float(rms.scale()) < 0.2  # the codebook set by tiny_policy: 0.16 N(0, 1)
    assert float(CodeLatent(tok, "none").scale()) == 1.0
    # the policy's sampler and loss use the method's option; the default is s = 1 (docs/protocol.md)
    assert tiny_policy().latent.mode == "codebook_rms"
    assert resolve("cpu").method_options(VQActFlowOptions).latent_scale == "none"


def test_latent_scale_is_in_the_training_key_and_an_untrained_codebook_is_a_clear_error():
    import pytest

    from harness.protocol.registry import METHODS
    from harness.protocol.store import key_of, train_preimage
    from methods.common.latent import CodeLatent

    for name in ("vqactflow", "discrete_policy"):
        pre = {m: train_preimage(resolve("cpu", overrides=[f"method={name}", f'methods.{name}.latent_scale="{m}"']),
                                 METHODS.load(name)) for m in ("codebook_rms", "none")}
        assert pre["codebook_rms"]["options"]["latent_scale"] == "codebook_rms"
        assert key_of(pre["codebook_rms"]) != key_of(pre["none"])
        # s = 1 was the only behaviour before the option existed: at that value it is left out of the
        # key, so every earlier run keeps its key (and stays a cache hit)
        assert "latent_scale" not in pre["none"]["options"]
        assert pre["none"] == train_preimage(resolve("cpu", overrides=[f"method={name}"]), METHODS.load(name))
    cfg = resolve("cpu", overrides=["model.d_model=32", "model.layers=1", "model.heads=2",
                                    "tokenizer.codebook_size=16", "tokenizer.channels=16"])
    untrained = VQVAE(SPEC.action_dim, SPEC.horizon, cfg.tokenizer)  # k-means init has not run: E = 0
    with pytest.raises(ValueError, match="codebook is all zeros"):
        CodeLatent(untrained, "codebook_rms").scale()
    with pytest.raises(ValueError, match="latent_scale 'x' is not one of"):
        CodeLatent(untrained, "x")


def test_temperature_divides_the_guided_logits_and_one_is_the_papers_sampler():
    """eval.temperature tau: p = softmax(h~ / tau) with h~ the CFG-combined logits (Eq. 9), at every
    Euler step (``hand_integration``); tau = 1 gives bit-for-bit the sampler without the option, and a
    small tau ends on the codes of a greedy integration (p = one-hot of the argmax of h~)."""
    policy = tiny_policy()
    obs, text = torch.randn(3, 4), torch.randn(3, 384)
    w, N, tau = 2.0, 5, 0.3
    out = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N, temperature=tau), gens(3))
    probs, codes = hand_integration(policy, obs, text, w, N, lambda h: torch.softmax(h / tau, dim=-1))
    torch.testing.assert_close(out.probs, probs, rtol=1e-4, atol=1e-5)
    assert torch.equal(out.codes, codes)
    plain = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N), gens(3))
    assert not torch.allclose(plain.probs, out.probs, atol=1e-3)  # tau acts
    # sharper: the entropy of p at the first step (from the same x_0) is lower at tau < 1
    ent = lambda p: torch.special.entr(p).sum(-1).mean()  # noqa: E731
    assert ent(out.probs[:, 0]) < ent(plain.probs[:, 0])
    same = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N, temperature=1.0), gens(3))
    assert torch.equal(same.probs, plain.probs) and torch.equal(same.codes, plain.codes)
    _, greedy = hand_integration(policy, obs, text, w, N,
                                 lambda h: torch.nn.functional.one_hot(h.argmax(-1), h.shape[-1]).float())
    cold = policy.sample(obs, text, Guidance(cfg_weight=w, euler_steps=N, temperature=1e-4), gens(3))
    assert torch.equal(cold.codes, greedy)


def test_temperature_is_in_the_evaluation_key_only_when_not_one_and_only_for_logit_methods():
    import pytest

    from harness.protocol.registry import METHODS
    from harness.protocol.store import eval_preimage, key_of
    from harness.stages.evaluator import guidance_arguments
    from methods.base import GuidanceError

    pre = {tau: eval_preimage(resolve("cpu", overrides=[f"eval.temperature={tau}"]), "k", "v", 1) for tau in (1.0, 0.25)}
    assert "temperature" not in pre[1.0]["eval"]  # every evaluation made before the option keeps its key
    assert pre[1.0] == eval_preimage(resolve("cpu"), "k", "v", 1)
    assert pre[0.25]["eval"]["temperature"] == 0.25 and key_of(pre[0.25]) != key_of(pre[1.0])
    g = Guidance(**guidance_arguments(resolve("cpu", overrides=["eval.temperature=0.25"]).eval))
    assert g.temperature == 0.25
    METHODS.load("vqactflow").check_guidance(g)
    for name in ("cfm", "mtact", "discrete_policy", "vqbet"):
        with pytest.raises(GuidanceError, match="eval.temperature does not apply"):
            METHODS.load(name).check_guidance(g)
    from harness.protocol.config import ConfigError
    with pytest.raises(ConfigError, match="temperature"):
        resolve("cpu", overrides=["eval.temperature=0"])
