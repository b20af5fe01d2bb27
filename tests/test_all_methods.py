"""Every registered method behind the same interface (matched protocol), parametrised over the registry."""

import pytest
import torch

from harness.cli import main
from harness.protocol.config import resolve
from harness.protocol.registry import METHODS
from harness.stages.evaluator import read_rows
from harness.stages.pipeline import ensure_policy, load_policy, method_class
from methods.base import Guidance, GuidanceError
from tests.conftest import TINY

ALL = METHODS.names()


def gens(n, seed=0):
    return [torch.Generator().manual_seed(seed + i) for i in range(n)]


@pytest.fixture(scope="module")
def short_runs(results_root):
    """Each method trained for a handful of steps (interface checks, not quality)."""
    runs = {}
    for name in ALL:
        cfg = resolve("cpu", suite="pointmass-goal", method=name, overrides=TINY + ["train.steps=5", "tokenizer.steps=5"])
        runs[name] = (cfg, ensure_policy(cfg, results_root, progress=False))
    return runs


def test_five_methods_are_registered():
    assert set(ALL) == {"vqactflow", "discrete_policy", "cfm", "vqbet", "mtact"}


@pytest.mark.parametrize("name", ALL)
def test_shapes_and_reload_is_deterministic(name, short_runs):
    cfg, run = short_runs[name]
    a, b = load_policy(run), load_policy(run)
    obs, text = torch.randn(3, 4), a.text[[0, 1, 2]]
    g = Guidance(euler_steps=4)
    pa = a.method.predict_chunk(obs, text, g, gens(3))
    pb = b.method.predict_chunk(obs, text, g, gens(3))
    assert pa.shape == (3, cfg.data.horizon, 2)
    assert torch.equal(pa, pb)


@pytest.mark.parametrize("name", ALL)
def test_predictions_before_saving_equal_predictions_after_loading(name, results_root, tmp_path):
    """Regression: save/load used to be tested as load vs load of one file. Here the in-memory trained
    model, before it is saved, and the model loaded back from ``model.pt`` predict the same chunks from
    the same generators (at w = 1 and, where the method has CFG, at w = 2)."""
    from harness.stages.pipeline import (
        build_data,
        build_method,
        ensure_tokenizer,
        save_policy,
        train_stages,
    )
    from harness.stages.trainer import LoopConfig, train

    cfg = resolve("cpu", suite="pointmass-goal", method=name, overrides=TINY + ["train.steps=25", "tokenizer.steps=5"])
    data = build_data(cfg, results_root, progress=False)
    tok = ensure_tokenizer(cfg, results_root, data, progress=False)[0] if method_class(cfg).uses_tokenizer else None
    torch.manual_seed(0)
    model = build_method(cfg, data.spec, tok)
    train_stages(model, cfg, data, tmp_path, progress=False)  # the stages before the policy's (VQ-BeT's RVQ)
    summary = train(model, len(data.train), data.make_batch, LoopConfig(steps=25, batch_size=32, lr=1e-3, warmup=2),
                    tmp_path, progress=False)
    b = data.make_batch(torch.arange(0, 200, 40))
    weights = [1.0, 2.0] if model.guidance else [1.0]
    before = [model.predict_chunk(b["obs"], b["text"], Guidance(cfg_weight=w, euler_steps=4), gens(5, 9)) for w in weights]
    save_policy(model, cfg, data, summary, tmp_path)
    loaded = load_policy(tmp_path)
    after = [loaded.method.predict_chunk(b["obs"], b["text"], Guidance(cfg_weight=w, euler_steps=4), gens(5, 9))
             for w in weights]
    for x, y in zip(before, after):
        assert torch.equal(x, y)
    assert loaded.digests == data.digests and loaded.step == 25


@pytest.mark.parametrize("name", ALL)
def test_guidance_capabilities(name, short_runs):
    cfg, run = short_runs[name]
    policy = load_policy(run)
    cls = method_class(cfg)
    assert cls.guidance == METHODS.entry(name).guidance
    if cls.guidance is None:
        with pytest.raises(GuidanceError, match="no classifier-free guidance"):
            cls.check_guidance(Guidance(cfg_weight=2.0))
        return
    # w = 1 is the plain conditional model: the null branch must not matter at all
    with torch.no_grad():  # a 5-step model is near its zero-initialised output: give guidance something to move
        for p in policy.method.net.parameters():
            p.normal_(std=0.2)
    obs, text = torch.randn(8, 4), policy.text[[0, 1, 2, 3] * 2]
    before = policy.method.predict_chunk(obs, text, Guidance(cfg_weight=1.0, euler_steps=4), gens(8))
    with torch.no_grad():
        policy.method.conditioner.null.normal_(std=5.0)
    after = policy.method.predict_chunk(obs, text, Guidance(cfg_weight=1.0, euler_steps=4), gens(8))
    assert torch.equal(before, after)
    # w != 1 acts (tokenizer methods only show it where a code changes: w = 0 and 3 over 8 rows)
    guided = [policy.method.predict_chunk(obs, text, Guidance(cfg_weight=w, euler_steps=4), gens(8)) for w in (0.0, 3.0)]
    assert any(not torch.equal(before, g) for g in guided)


# The tiny configuration (tests/conftest.py) with small baselines; each method still learns the task.
LEARN = [s for s in TINY if not s.startswith(("train.steps=", "methods.vqbet.vq_steps="))] + [
    "eval.workers=1", "methods.vqbet.gpt_width=64", "methods.vqbet.vq_steps=166", "methods.mtact.d_model=64", "methods.mtact.dim_ff=128",
    "methods.mtact.vae_layers=1", "methods.mtact.enc_layers=1", "methods.mtact.dec_layers=1"]
LEARN_STEPS = {"vqactflow": 500, "discrete_policy": 500, "cfm": 1000, "vqbet": 500, "mtact": 400}


@pytest.fixture(scope="module")
def learn_root(tmp_path_factory, tiny_run, results_root):
    """A root of its own holding a copy of the session's (demos, text, the tokenizer VQActFlow and
    Discrete Policy share, and the tiny VQActFlow, which is LEARN's VQActFlow: trained once)."""
    import shutil

    root = tmp_path_factory.mktemp("learn") / "root"
    shutil.copytree(results_root, root)
    return root


@pytest.mark.parametrize("name", ALL)
def test_each_method_learns_pointmass_well_above_chance(name, learn_root):
    """Every method, trained through the CLI, picks the instructed corner of pointmass-goal in at least
    32 of 40 episodes (4 tasks x 10): the measured rates are 95-100 %, so a method that lost a fifth of
    its success fails here. Chance is 25 % (the negative controls in tests/test_pointmass.py and
    tests/test_evaluator.py measure it)."""
    args = ["eval", "--results", str(learn_root), "--method", name, "--suite", "pointmass-goal", "--quiet"]
    for item in LEARN + [f"train.steps={LEARN_STEPS[name]}"]:
        args += ["--set", item]
    assert main(args) == 0
    (ev,) = (learn_root / "runs" / "pointmass-goal" / name).glob("*/eval/*/episodes.csv")
    rows = read_rows(ev)
    rate = sum(int(r["success"]) for r in rows) / len(rows)
    assert len(rows) == 40 and rate >= 0.8, f"{name}: success {rate:.2f} (measured 0.95-1.0)"
