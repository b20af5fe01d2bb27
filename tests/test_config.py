import json

import pytest

from harness.protocol.config import (
    ConfigError,
    RunConfig,
    from_dict,
    parse_override,
    preset_names,
    resolve,
    to_dict,
)


def test_presets_resolve():
    assert {"cpu", "paper"} <= set(preset_names())
    paper = resolve("paper")
    assert (paper.tokenizer.codebook_size, paper.tokenizer.stages) == (512, 2)
    assert (paper.model.layers, paper.model.d_model, paper.model.heads) == (12, 1024, 8)
    assert resolve("cpu").model.d_model < paper.model.d_model


def test_override_and_roundtrip():
    cfg = resolve("cpu", overrides=["train.steps=7", 'data.suite="pointmass-goal"', "eval.cfg_weight=2"])
    assert cfg.train.steps == 7 and cfg.data.suite == "pointmass-goal" and cfg.eval.cfg_weight == 2.0
    assert from_dict(RunConfig, json.loads(json.dumps(to_dict(cfg)))) == cfg


@pytest.mark.parametrize("override, needle", [
    ("train.stepz=5", "train.stepz: unknown key (did you mean 'steps'?)"),
    ("train.steps=abc", "train.steps: expected int"),
    ("text.encoder=\"clip\"", "not one of minilm, clip-b32"),
    ("data.horizon=10", "not divisible by 2^tokenizer.stages"),
    ("eval.n_exec=99", "eval.n_exec=99 must be in 1..data.horizon"),
    ("bogus=1", "bogus: unknown key"),
])
def test_bad_values_are_one_line_errors(override, needle):
    with pytest.raises(ConfigError) as err:
        resolve("cpu", overrides=[override])
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_bad_preset_and_override_syntax():
    with pytest.raises(ConfigError, match="unknown preset"):
        resolve("gpu")
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_override("train.steps")


def test_method_options_rejected_when_method_has_none():
    with pytest.raises(ConfigError, match="takes no options"):
        resolve("cpu", overrides=["method=cfm", "methods.cfm.foo=1"])
    with pytest.raises(ConfigError, match="methods.vqactflow.foo: unknown key"):
        resolve("cpu", overrides=["methods.vqactflow.foo=1"])
    with pytest.raises(ConfigError, match="methods.mtact.bogus: unknown key"):
        resolve("cpu", overrides=["methods.mtact.bogus=1"])  # a table of another method is validated too
    with pytest.raises(ConfigError, match="unknown method 'vqbett'"):
        resolve("cpu", overrides=["methods.vqbett.gpt_layers=1"])


def test_paper_preset_gives_the_baselines_their_reference_sizes():
    """Regression: at the paper preset VQ-BeT and MT-ACT stayed at CPU sizes beside a 12 x 1024 DiT."""
    from harness.protocol.registry import METHODS

    vq = resolve("paper", method="vqbet").method_options(METHODS.options("vqbet"))
    assert (vq.gpt_layers, vq.gpt_heads, vq.gpt_width, vq.latent_dim, vq.head_hidden, vq.vq_steps) == (8, 8, 512, 256, 1024, 20000)
    act = resolve("paper", method="mtact").method_options(METHODS.options("mtact"))
    assert (act.d_model, act.heads, act.dim_ff, act.vae_layers, act.enc_layers, act.dec_layers) == (512, 8, 3200, 4, 4, 7)
    cpu = resolve("cpu", method="mtact").method_options(METHODS.options("mtact"))
    assert cpu.d_model < act.d_model


def test_chunk_timing_comes_from_the_suite_and_is_in_the_keys(monkeypatch):
    """data.horizon / eval.n_exec at 0 (the presets leave them out) resolve to the suite's ``chunk``; the
    resolved numbers are in the training and evaluation keys, so a suite whose timing changes gets new
    keys, and naming the suite's own numbers explicitly gives the same key."""
    from harness.protocol import store
    from harness.protocol.registry import METHODS
    from suites.pointmass import PointmassGoal

    cls = METHODS.load("vqactflow")
    mw = resolve("cpu", suite="metaworld-goal")
    assert (mw.data.horizon, mw.eval.n_exec) == (16, 8)  # protocol 2's numbers: earlier keys stand
    base = resolve("cpu", suite="pointmass-goal")
    assert (base.data.horizon, base.eval.n_exec) == PointmassGoal.chunk
    monkeypatch.setattr(PointmassGoal, "chunk", (8, 4))
    fast = resolve("cpu", suite="pointmass-goal")
    assert (fast.data.horizon, fast.eval.n_exec) == (8, 4)
    explicit = resolve("cpu", suite="pointmass-goal", overrides=["data.horizon=8", "eval.n_exec=4"])
    assert store.key_of(store.train_preimage(fast, cls)) == store.key_of(store.train_preimage(explicit, cls))
    assert store.key_of(store.train_preimage(fast, cls)) != store.key_of(store.train_preimage(base, cls))
    assert store.key_of(store.tokenizer_preimage(fast)) != store.key_of(store.tokenizer_preimage(base))
    assert store.eval_preimage(fast, "k", "1", 0) != store.eval_preimage(
        resolve("cpu", suite="pointmass-goal", overrides=["data.horizon=8", "eval.n_exec=2"]), "k", "1", 0)
    # an explicit horizon shorter than the suite's n_exec caps n_exec (no error about a value not set)
    short = resolve("cpu", suite="pointmass-goal", overrides=["data.horizon=4"])
    assert (short.data.horizon, short.eval.n_exec) == (4, 4)
    with pytest.raises(ConfigError, match="unknown suite"):
        resolve("cpu", suite="pointmass-gaol")


def test_a_new_suite_version_gets_new_tokenizer_and_policy_keys(monkeypatch):
    """Regression: the tokenizer and policy keys did not hold the suite's version, so a results root that
    held a policy trained on robosuite-pick4 version 1's demos served it for version 2 (same key
    d144f2bb2afb2a4c for both, 2026-12-17). At the versions protocol 2's keys were made under the keys
    are unchanged; any other version joins them."""
    from harness.protocol import store
    from harness.protocol.registry import METHODS
    from suites.pointmass import PointmassGoal

    cls = METHODS.load("vqactflow")
    cfg = resolve("cpu", suite="pointmass-goal")
    tok, pol = store.key_of(store.tokenizer_preimage(cfg)), store.key_of(store.train_preimage(cfg, cls))
    assert "suite_version" not in store.train_preimage(cfg, cls)["data"]
    monkeypatch.setattr(PointmassGoal, "version", "2")
    assert store.key_of(store.tokenizer_preimage(cfg)) != tok and store.key_of(store.train_preimage(cfg, cls)) != pol
    assert store.train_preimage(cfg, cls)["data"]["suite_version"] == "2"
    pick4 = resolve("cpu", suite="robosuite-pick4", method="mtact")
    assert store.train_preimage(pick4, METHODS.load("mtact"))["data"]["suite_version"] == "7"
