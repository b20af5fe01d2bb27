"""Discrete Policy and CFM: the two L2 flow-matching baselines (methods/common/velocity.py).

Fast tests use a tiny DiT and tokenizer on pointmass-goal; learning well above chance through the CLI
is checked for every method in tests/test_all_methods.py.
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from harness.protocol.config import resolve
from harness.protocol.registry import METHODS
from harness.stages.pipeline import (
    build_data,
    ensure_policy,
    ensure_tokenizer,
    load_policy,
)
from methods.base import Guidance, GuidanceError
from methods.common.flow import euler, randn_rows

METHOD_NAMES = ["discrete_policy", "cfm"]
TINY = [
    "model.layers=1", "model.d_model=32", "model.heads=2", "model.obs_tokens=1",
    "tokenizer.codebook_size=16", "tokenizer.embed_dim=8", "tokenizer.channels=16",
    "tokenizer.steps=40", "tokenizer.batch_size=128",
    "train.batch_size=64", "train.warmup=10", "train.lr=1e-3", "train.threads=1",
    "data.n_demos=10",
]


def tiny_cfg(method: str, *extra: str):
    # Discrete Policy in the scaled flow space (s != 1), so the hand integrations check where s enters
    scaled = ['methods.discrete_policy.latent_scale="codebook_rms"'] if method == "discrete_policy" else []
    return resolve("cpu", overrides=[*TINY, *scaled, *extra], method=method, suite="pointmass-goal")


def gens(n: int, seed: int = 0) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(seed + i) for i in range(n)]


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("baselines-results")


@pytest.fixture(scope="module")
def data(root):
    torch.set_num_threads(1)
    return build_data(tiny_cfg("cfm"), root, progress=False)


@pytest.fixture(scope="module")
def tokenizer(root, data):
    tok, _ = ensure_tokenizer(tiny_cfg("discrete_policy"), root, data, progress=False)
    return tok


def build(name: str, data, tokenizer, seed: int = 0):
    cls = METHODS.load(name)
    torch.manual_seed(seed)
    return cls(data.spec, tiny_cfg(name), tokenizer if cls.uses_tokenizer else None)


def fixed_loss(model, batch, seed: int = 123) -> float:
    torch.manual_seed(seed)  # same x0, t and dropout mask before and after training
    with torch.no_grad():
        return model.loss(batch)[0].item()


@pytest.fixture(scope="module")
def trained(data, tokenizer):
    """Each method after 100 tiny AdamW steps, with its fixed-batch loss before and after."""
    out = {}
    eval_batch = data.make_batch(torch.arange(0, len(data.train), max(1, len(data.train) // 256)))
    for name in METHOD_NAMES:
        model = build(name, data, tokenizer)
        before = fixed_loss(model, eval_batch)
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
        order = torch.Generator().manual_seed(0)
        model.train()
        for _ in range(100):
            loss, _ = model.loss(data.make_batch(torch.randint(len(data.train), (64,), generator=order)))
            opt.zero_grad()
            loss.backward()
            opt.step()
        model.eval()
        out[name] = (model, before, fixed_loss(model, eval_batch))
    return out


def obs_text(data, n: int = 4):
    b = data.make_batch(torch.arange(n) * (len(data.train) // n))
    return b["obs"], b["text"]


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_registry_attributes(name):
    cls = METHODS.load(name)
    assert cls.name == name and cls.guidance == "velocity" == METHODS.entry(name).guidance
    assert cls.uses_tokenizer == (name == "discrete_policy")
    assert not cls.supports_critic


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_loss_decreases(trained, name):
    _, before, after = trained[name]
    assert after < 0.7 * before, (before, after)


@pytest.mark.parametrize("name", METHOD_NAMES)
@pytest.mark.parametrize("w", [1.0, 3.0])
def test_predict_chunk_shape_and_batch_independence(trained, data, name, w):
    model = trained[name][0]
    obs, text = obs_text(data, 3)
    g = Guidance(cfg_weight=w, euler_steps=4)
    a = model.predict_chunk(obs, text, g, gens(3))
    H, A = data.spec.horizon, data.spec.action_dim
    assert a.shape == (3, H, A) and torch.isfinite(a).all()
    # row b depends on generators[b] only, never on the rest of the batch
    one = model.predict_chunk(obs[1:2], text[1:2], g, gens(1, seed=1))
    torch.testing.assert_close(one, a[1:2], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_w1_is_plain_conditional_integration(trained, data, name):
    """predict_chunk at w = 1 equals Euler on the conditional output alone (no null pass): the velocity
    itself for CFM, v = (x^_1 - x) / (1 - t) for Discrete Policy's endpoint parameterisation."""
    model = trained[name][0]
    obs, text = obs_text(data)
    B, N = obs.shape[0], 5
    got = model.predict_chunk(obs, text, Guidance(cfg_weight=1.0, euler_steps=N), gens(B))
    with torch.no_grad():
        ctx = model.conditioner(obs, text)
        if name == "cfm":
            x0 = randn_rows(gens(B), (data.spec.horizon, data.spec.action_dim))
            x1 = euler(x0, lambda x, t: model.net(x, torch.full((B,), t), ctx), N)
        else:
            assert model.target == "endpoint"  # the default
            x0 = randn_rows(gens(B), (model.tokenizer.seq_len, model.tokenizer.embed_dim))
            x1 = euler(x0, lambda x, t: (model.net(x, torch.full((B,), t), ctx) - x) / (1 - t), N)
        want = x1 if name == "cfm" else model.tokenizer.decode(model.tokenizer.embed(flow_nearest(model.tokenizer, x1)))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_cfg_is_supported_and_acts(trained, data, name):
    model = trained[name][0]
    model.check_guidance(Guidance(cfg_weight=3.0))  # CFG on the velocity: accepted
    with pytest.raises(GuidanceError):
        model.check_guidance(Guidance(critic_lambda=1.0))  # no critic
    obs, text = obs_text(data)
    a1 = model.predict_chunk(obs, text, Guidance(cfg_weight=1.0, euler_steps=4), gens(4))
    a3 = model.predict_chunk(obs, text, Guidance(cfg_weight=3.0, euler_steps=4), gens(4))
    a0 = model.predict_chunk(obs, text, Guidance(cfg_weight=0.0, euler_steps=4), gens(4))
    assert not torch.allclose(a0, a1)  # the null branch is a different policy
    assert torch.isfinite(a3).all()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_save_load_same_predictions(root, data, tokenizer, monkeypatch, name):
    monkeypatch.setenv("HARNESS_RESULTS", str(root))
    cfg = tiny_cfg(name, "train.steps=20", "train.log_every=10")
    run = ensure_policy(cfg, root, progress=False)
    assert ensure_policy(cfg, root, progress=False) == run  # cached
    loaded = load_policy(run)
    assert loaded.method.name == name and loaded.step == 20
    # the same model, rebuilt by hand from model.pt around the shared frozen tokenizer
    state = torch.load(run / "model.pt", weights_only=True)
    cls = METHODS.load(name)
    ref = cls(data.spec, cfg, tokenizer if cls.uses_tokenizer else None)
    ref.load_state_dict(state["model"])
    ref.eval()
    if cls.uses_tokenizer:  # the checkpoint carries exactly the shared VQ-VAE
        torch.testing.assert_close(loaded.method.tokenizer.codebook, tokenizer.codebook, rtol=0, atol=0)
    obs, text = obs_text(data)
    for w in (1.0, 2.5):
        g = Guidance(cfg_weight=w, euler_steps=4)
        a = loaded.method.predict_chunk(obs, text, g, gens(4, seed=7))
        b = ref.predict_chunk(obs, text, g, gens(4, seed=7))
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def flow_nearest(tok, x):
    """The nearest code of flow-space points x, written out: Discrete Policy is trained here with
    latent_scale = codebook_rms (tiny_cfg), so its flow runs on E / s with s the codebook's rms
    (methods/common/latent.py) and x is compared with E / s."""
    E = tok.codebook
    Es = E / E.pow(2).mean().sqrt()
    return ((x[..., None, :] - Es) ** 2).sum(-1).argmin(-1)


# ---- end to end through the CLI ------------------------------------------------------------------
def harness(*args: str, results: Path) -> None:
    env = os.environ | {"HARNESS_RESULTS": str(results)}
    cli = Path(sys.executable).with_name("harness")
    proc = subprocess.run([str(cli), *args], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"harness {' '.join(args)} failed:\n{proc.stderr[-3000:]}"


def success_rate(results: Path, method: str, w: float) -> float:
    rows = [r for path in results.rglob("episodes.csv") for r in csv.DictReader(path.open())
            if r["method"] == method and float(r["cfg_weight"]) == w]
    assert rows, f"no evaluated episodes of {method} at w = {w} under {results}"
    return sum(int(r["success"]) for r in rows) / len(rows)


# Learning above chance through the CLI is tests/test_all_methods.py's default-run check, for every method.


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_cfg_at_w_2_5_equals_a_hand_integration_of_eq_4(trained, data, name):
    """At w != 1: Euler on v~ = v_null + w (v_c - v_null) (Eq. 4) for CFM, and on
    v = (x~_1 - x) / (1 - t) with x~_1 = x_null + w (x_c - x_null) for Discrete Policy's endpoint
    network, written out with two separate forward passes."""
    model = trained[name][0]
    obs, text = obs_text(data)
    B, N, w = obs.shape[0], 5, 2.5
    got = model.predict_chunk(obs, text, Guidance(cfg_weight=w, euler_steps=N), gens(B))
    with torch.no_grad():
        ctx, ctx_null = model.conditioner(obs, text), model.conditioner.null_context(obs, text)
        shape = ((data.spec.horizon, data.spec.action_dim) if name == "cfm"
                 else (model.tokenizer.seq_len, model.tokenizer.embed_dim))
        x = randn_rows(gens(B), shape)
        for i in range(N):
            t = i / N
            tb = torch.full((B,), t)
            out_c, out_null = model.net(x, tb, ctx), model.net(x, tb, ctx_null)
            guided = out_null + w * (out_c - out_null)
            x = x + (guided if name == "cfm" else (guided - x) / (1 - t)) / N
        want = x if name == "cfm" else model.tokenizer.decode(model.tokenizer.embed(flow_nearest(model.tokenizer, x)))
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    plain = model.predict_chunk(obs, text, Guidance(cfg_weight=1.0, euler_steps=N), gens(B))
    assert not torch.allclose(plain, got, atol=1e-4)
