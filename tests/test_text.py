import numpy as np
import pytest

from harness.stages.text import TextEncoderError, embed


def test_minilm_offline_normalised_and_cached(tmp_path, monkeypatch):
    texts = ["move to the top left corner", "open the faucet", "move to the top left corner"]
    v = embed(texts, "minilm", cache_dir=tmp_path)
    assert v.shape == (3, 384) and v.dtype == np.float32
    assert np.allclose(np.linalg.norm(v, axis=1), 1, atol=1e-5)
    assert np.array_equal(v[0], v[2]) and not np.allclose(v[0], v[1])
    # second call comes from the cache: the encoder is never loaded
    import harness.stages.text as text

    monkeypatch.setattr(text, "_encode_minilm", lambda _: (_ for _ in ()).throw(AssertionError("loaded")))
    assert np.array_equal(embed(texts, "minilm", cache_dir=tmp_path), v)


def test_clip_without_local_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(TextEncoderError, match="needs a local CLIP ViT-B/32 folder"):
        embed(["x"], "clip-b32", "", cache_dir=tmp_path)
    with pytest.raises(TextEncoderError, match="no such folder"):
        embed(["x"], "clip-b32", str(tmp_path / "nope"), cache_dir=tmp_path)


def test_standard_text_scale_centres_the_suites_instructions_at_unit_rms():
    """text.scale = "standard" (issue 21: pick4's four MiniLM vectors differ from their mean by 0.027 rms per
    entry, and MT-ACT's first chunk moved with the instruction by 0.28 of what the demos do). Fails if the
    mean is not removed, if the scale is not the remainder's rms, if one instruction gives anything but
    zeros (or a division by zero), or if "none" changes a bit."""
    from harness.stages.text import scale_text

    rng = np.random.default_rng(0)
    v = (0.9 * rng.normal(size=(1, 384)) + 0.03 * rng.normal(size=(4, 384))).astype(np.float32)
    s = scale_text(v, "standard")
    assert s.dtype == np.float32 and s.shape == v.shape
    np.testing.assert_allclose(s.mean(0), 0, atol=1e-5)
    assert abs(float(np.sqrt((s ** 2).mean())) - 1) < 1e-5
    d = v - v.mean(0)
    np.testing.assert_allclose(s, d / np.sqrt((d ** 2).mean()), rtol=1e-5)  # a single scalar for the whole table
    assert np.array_equal(scale_text(v[:1], "standard"), np.zeros_like(v[:1]))
    assert scale_text(v, "none") is v


def test_the_text_scale_is_in_the_training_key_only_when_set_and_reaches_the_saved_policy(tmp_path):
    """The default keeps every earlier run's key; "standard" is its own run, and its checkpoint's
    instruction table is the scaled one, so evaluation conditions the policy on the vectors it was trained
    on. Fails if the scale is dropped from the key, moves default keys, or is applied in training only."""
    import torch

    from harness.cli import main
    from harness.protocol import store
    from harness.protocol.config import resolve
    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import load_policy, method_class
    from harness.stages.text import scale_text

    base = resolve("cpu", suite="pointmass-goal", method="mtact")
    assert "scale" not in store.train_preimage(base, method_class(base))["text"]
    over = ["data.n_demos=2", "model.d_model=32", "model.layers=1", "model.heads=2", "train.steps=20",
            "train.batch_size=16", "eval.episodes=1", "text.scale=standard"]
    cfg = resolve("cpu", suite="pointmass-goal", method="mtact", overrides=over)
    plain = resolve("cpu", suite="pointmass-goal", method="mtact", overrides=over[:-1])
    key = lambda c: store.key_of(store.train_preimage(c, method_class(c)))  # noqa: E731
    assert key(cfg) != key(plain)
    args = ["eval", "--method", "mtact", "--suite", "pointmass-goal", "--results", str(tmp_path), "--quiet"]
    for o in over:
        args += ["--set", o]
    assert main(args) == 0
    run = store.run_dir(tmp_path, cfg, method_class(cfg))
    assert list(run.glob("eval/*/episodes.csv"))
    suite_texts = [t.instruction for t in make_suite("pointmass-goal").tasks]
    want = scale_text(embed(suite_texts, "minilm", cache_dir=store.cache_dir(tmp_path)), "standard")
    torch.testing.assert_close(load_policy(run).text, torch.as_tensor(want), rtol=0, atol=0)


def test_an_unset_text_scale_takes_the_suites_choice_and_names_the_same_key_as_the_explicit_one():
    """text.scale = "" resolves to Suite.text_scale: "standard" on robosuite-pick4 (issue 21: +20 points for
    MT-ACT on version 7's demos), "none" elsewhere, whose keys do not move. Fails if the suite's choice is
    not applied, if naming it explicitly gives another key, or if another suite's key gains the field."""
    from harness.protocol import store
    from harness.protocol.config import resolve
    from harness.stages.pipeline import method_class

    key = lambda c: store.key_of(store.train_preimage(c, method_class(c)))  # noqa: E731
    pick4 = resolve("cpu", suite="robosuite-pick4", method="mtact")
    assert pick4.text.scale == "standard"
    assert key(pick4) == key(resolve("cpu", suite="robosuite-pick4", method="mtact", overrides=["text.scale=standard"]))
    assert key(pick4) != key(resolve("cpu", suite="robosuite-pick4", method="mtact", overrides=["text.scale=none"]))
    for suite in ("pointmass-goal", "metaworld-goal", "libero-goal", "robosuite-bimanual"):
        cfg = resolve("cpu", suite=suite, method="mtact")
        assert cfg.text.scale == "none" and "scale" not in store.train_preimage(cfg, method_class(cfg))["text"]
    from harness.stages.text import scale_text

    with pytest.raises(ValueError, match="text.scale=''"):  # an unresolved value is refused, not read as standard
        scale_text(np.ones((2, 3), np.float32), "")


def test_a_checkpoint_saved_before_text_scale_existed_loads_with_the_vectors_as_encoded(tmp_path):
    """A policy whose saved config has no text.scale was trained on the encoder's vectors: it loads as
    "none" (so its eval keys and tables do not move), not as the suite's choice. Fails if the missing field
    resolves to "" or to the suite's scale."""
    from harness.cli import main
    from harness.protocol import store
    from harness.protocol.config import resolve
    import torch

    from harness.stages.pipeline import load_policy, method_class

    over = ["data.n_demos=2", "model.d_model=32", "model.layers=1", "model.heads=2", "train.steps=2",
            "train.batch_size=8"]
    args = ["train", "--method", "mtact", "--suite", "pointmass-goal", "--results", str(tmp_path), "--quiet"]
    for o in over:
        args += ["--set", o]
    assert main(args) == 0
    cfg = resolve("cpu", suite="pointmass-goal", method="mtact", overrides=over)
    run = store.run_dir(tmp_path, cfg, method_class(cfg))
    state = store.load_torch(run / "model.pt")
    del state["config"]["text"]["scale"]
    torch.save(state, run / "model.pt")
    assert load_policy(run).cfg.text.scale == "none"
