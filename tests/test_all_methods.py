"""Every registered method behind the same interface (matched protocol), parametrised over the registry."""
import json

import pytest
import torch

from harness.cli import main
from harness.config import resolve
from harness.evaluator import read_rows
from harness.pipeline import ensure_policy, load_policy, method_class
from harness.registry import METHODS
from methods.base import GuidanceError
from methods.base import Guidance
from tests.conftest import TINY, tiny_args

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
def test_shapes_and_save_load_identical(name, short_runs):
    cfg, run = short_runs[name]
    a, b = load_policy(run), load_policy(run)
    obs, text = torch.randn(3, 4), a.text[[0, 1, 2]]
    g = Guidance(euler_steps=4)
    pa = a.method.predict_chunk(obs, text, g, gens(3))
    pb = b.method.predict_chunk(obs, text, g, gens(3))
    assert pa.shape == (3, cfg.data.horizon, 2)
    assert torch.equal(pa, pb)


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
    guided = policy.method.predict_chunk(obs, text, Guidance(cfg_weight=3.0, euler_steps=4), gens(8))
    assert torch.equal(before, after)
    assert not torch.equal(before, guided)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL)
def test_cli_train_eval_above_chance(name, tmp_path):
    """Tiny training of every method on pointmass-goal through the CLI; success clearly above 25 %."""
    assert main(["eval", "--results", str(tmp_path), "--method", name, *tiny_args("eval.workers=1")]) == 0
    (ev,) = (tmp_path / "runs" / "pointmass-goal" / name).glob("*/eval/*/episodes.csv")
    rows = read_rows(ev)
    rate = sum(int(r["success"]) for r in rows) / len(rows)
    assert rate >= 0.5, f"{name}: success {rate:.2f}"
