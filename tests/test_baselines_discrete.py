"""VQ-BeT and MT-ACT: the two Table I baselines without a shared tokenizer or CFG (methods/vqbet, methods/mtact).

Fast tests use tiny models on pointmass-goal; learning well above chance through the CLI is checked
for every method in tests/test_all_methods.py.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from harness.config import ConfigError, resolve
from harness.pipeline import build_data, ensure_policy, load_policy
from harness.registry import METHODS
from methods.base import GuidanceError
from methods.base import Guidance

METHOD_NAMES = ["vqbet", "mtact"]
TINY = [
    "train.batch_size=64", "train.warmup=10", "train.lr=1e-3", "train.threads=1", "data.n_demos=10",
    "methods.vqbet.gpt_layers=1",
    "methods.vqbet.gpt_width=32", "methods.vqbet.gpt_heads=2", "methods.vqbet.head_hidden=64",
    "methods.mtact.d_model=32", "methods.mtact.heads=2", "methods.mtact.dim_ff=64",
    "methods.mtact.vae_layers=1", "methods.mtact.enc_layers=1", "methods.mtact.dec_layers=1",
]
ROOT = Path(__file__).resolve().parents[1]


def tiny_cfg(method: str, *extra: str, steps: int = 120, vq_steps: int = 40):
    # only the selected method's [methods.<name>] table may be present
    keep = [s for s in TINY if not s.startswith("methods.") or s.startswith(f"methods.{method}.")]
    if method == "vqbet":
        keep.append(f"methods.vqbet.vq_steps={vq_steps}")
    return resolve("cpu", overrides=[*keep, f"train.steps={steps}", *extra], method=method, suite="pointmass-goal")


def gens(n: int, seed: int = 0) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(seed + i) for i in range(n)]


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("discrete-baselines-results")


@pytest.fixture(scope="module")
def data(root):
    torch.set_num_threads(1)
    return build_data(tiny_cfg("vqbet"), root, progress=False)


def build(name: str, data, seed: int = 0, **kw):
    cls = METHODS.load(name)
    torch.manual_seed(seed)
    return cls(data.spec, tiny_cfg(name, **kw), None)


def fixed_loss(model, batch, seed: int = 123) -> float:
    """The loss on a fixed batch, in eval mode (no dropout, no phase advance), with fixed noise."""
    was = model.training
    model.eval()
    torch.manual_seed(seed)
    with torch.no_grad():
        out = model.loss(batch)[0].item()
    model.train(was)
    return out


def sgd_steps(model, data, n: int, seed: int = 0) -> None:
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    order = torch.Generator().manual_seed(seed)
    model.train()
    for _ in range(n):
        loss, _ = model.loss(data.make_batch(torch.randint(len(data.train), (64,), generator=order)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    model.eval()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_interface(name, data):
    cls = METHODS.load(name)
    assert cls.name == name and cls.guidance is None and not cls.uses_tokenizer and not cls.supports_critic
    model = build(name, data).eval()
    b = data.make_batch(torch.arange(3))
    out = model.predict_chunk(b["obs"], b["text"], Guidance(), gens(3))
    assert out.shape == (3, data.spec.horizon, data.spec.action_dim) and torch.isfinite(out).all()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_cfg_weight_rejected(name, data):
    model = build(name, data)
    model.check_guidance(Guidance())  # w = 1 is fine
    with pytest.raises(GuidanceError, match="no classifier-free guidance"):
        model.check_guidance(Guidance(cfg_weight=2.0))
    with pytest.raises(GuidanceError, match="no critic guidance"):
        model.check_guidance(Guidance(critic_lambda=1.0))


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_rows_do_not_depend_on_the_batch(name, data):
    model = build(name, data).eval()
    b = data.make_batch(torch.arange(0, 40, 10))
    together = model.predict_chunk(b["obs"], b["text"], Guidance(), gens(4))
    alone = torch.cat([model.predict_chunk(b["obs"][i:i + 1], b["text"][i:i + 1], Guidance(), gens(1, i))
                       for i in range(4)])
    torch.testing.assert_close(together, alone)


def test_options_are_validated(data):
    default = resolve("cpu", overrides=["train.steps=90"], method="vqbet", suite="pointmass-goal")
    assert METHODS.load("vqbet")(data.spec, default, None).vq_steps == 30  # vq_steps = 0: a third of the steps
    with pytest.raises(ConfigError, match="vq_steps"):
        METHODS.load("vqbet")(None, tiny_cfg("vqbet", steps=50, vq_steps=50), None)
    with pytest.raises(ConfigError, match="unknown key"):
        tiny_cfg("mtact", "methods.mtact.latnt_dim=8").method_options(METHODS.load("mtact").Options)


def test_vqbet_two_stages_each_reduce_their_loss(data):
    """Stage 1 (first vq_steps calls) fits the RVQ autoencoder; stage 2 the GPT heads on frozen codes."""
    model = build("vqbet", data, vq_steps=60)
    batch = data.make_batch(torch.arange(0, len(data.train), max(1, len(data.train) // 256)))
    assert model.in_stage1
    vq_before = fixed_loss(model, batch)
    sgd_steps(model, data, 60)
    assert int(model.vq_calls) == 60 and not model.in_stage1
    codebooks = model.rvq.codebooks.clone()
    enc = [p.detach().clone() for p in model.encoder.parameters()]
    model.vq_calls.fill_(59)  # one stage-1 call short: its loss on the batch, then back to stage 2
    vq_after = fixed_loss(model, batch)
    model.vq_calls.fill_(60)
    gpt_before = fixed_loss(model, batch)
    sgd_steps(model, data, 60, seed=1)
    gpt_after = fixed_loss(model, batch)
    assert int(model.vq_calls) == 60  # stage-2 calls do not advance the counter
    assert vq_after < 0.8 * vq_before, (vq_before, vq_after)
    assert gpt_after < 0.5 * gpt_before, (gpt_before, gpt_after)
    torch.testing.assert_close(model.rvq.codebooks, codebooks, rtol=0, atol=0)  # frozen in stage 2
    for p, q in zip(model.encoder.parameters(), enc):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_mtact_loss_decreases(data):
    model = build("mtact", data)
    batch = data.make_batch(torch.arange(0, len(data.train), max(1, len(data.train) // 256)))
    before = fixed_loss(model, batch)
    sgd_steps(model, data, 100)
    after = fixed_loss(model, batch)
    assert after < 0.3 * before, (before, after)
    # z = 0 at inference: deterministic whatever the generators
    b = data.make_batch(torch.arange(2))
    torch.testing.assert_close(model.predict_chunk(b["obs"], b["text"], Guidance(), gens(2, 0)),
                               model.predict_chunk(b["obs"], b["text"], Guidance(), gens(2, 7)))


def _predict(run: Path, data) -> torch.Tensor:
    policy = load_policy(run)
    b = data.make_batch(torch.arange(0, 60, 15))
    return policy.method.predict_chunk(b["obs"], b["text"], Guidance(), gens(4, 5))


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_save_load_gives_identical_predictions(name, data, tmp_path):
    cfg = tiny_cfg(name, "train.log_every=10", steps=30, vq_steps=15)
    run = ensure_policy(cfg, tmp_path, progress=False)
    assert ensure_policy(cfg, tmp_path, progress=False) == run  # a cache hit
    torch.testing.assert_close(_predict(run, data), _predict(run, data), rtol=0, atol=0)
    state = torch.load(run / "model.pt", weights_only=True)
    if name == "vqbet":
        assert int(state["model"]["vq_calls"]) == 15


def test_vqbet_phase_counter_survives_resume(data, tmp_path):
    """Interrupted mid-stage-1 and resumed from ckpt/last.pt, training ends exactly where it would have."""
    cfg = tiny_cfg("vqbet", "train.ckpt_every=10", "train.keep_ckpt=true", steps=40, vq_steps=35)
    run = ensure_policy(cfg, tmp_path, progress=False)
    uninterrupted = _predict(run, data)
    ckpt = torch.load(run / "ckpt" / "last.pt", weights_only=True)
    assert ckpt["step"] == 30 and int(ckpt["model"]["vq_calls"]) == 30  # saved inside stage 1
    (run / "model.pt").unlink()  # as if the run had died after step 30
    assert ensure_policy(cfg, tmp_path, progress=False) == run
    assert int(torch.load(run / "model.pt", weights_only=True)["model"]["vq_calls"]) == 35
    torch.testing.assert_close(_predict(run, data), uninterrupted, rtol=0, atol=0)


# Learning above chance through the CLI is tests/test_all_methods.py's default-run check, for every method.
