"""obs.features = "relative" and obs.drop: the feature map, its place in the keys, its errors, and that
training and evaluation see one and the same featured observation (harness/stages/data.py ObsFeatures)."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from harness.protocol import store
from harness.protocol.config import ConfigError, resolve
from harness.stages.data import Normalizer, ObsFeatures
from harness.stages.pipeline import method_class
from suites.base import Episode


def test_relative_features_are_each_position_minus_the_hands_and_zero_for_a_padded_slot():
    f = ObsFeatures(hand=1, points=(4, 8))
    x = np.array([[9.0, 1.0, 2.0, 3.0, 5.0, 7.0, 11.0, -1.0, 0.0, 0.0, 0.0],
                  [9.0, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, -1.0, 0.0, 0.0, 0.0]], dtype=np.float32)
    out = f(x)
    assert out.shape == (2, 11 + 6) and f.dim(11) == 17 and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, :11], x)  # the vector itself is kept
    np.testing.assert_array_equal(out[:, 11:14], [[4.0, 5.0, 8.0], [0.5, 0.5, 0.5]])  # x[4:7] - x[1:4]
    np.testing.assert_array_equal(out[:, 14:17], 0.0)  # x[8:11] is all zero: a slot the scene does not fill
    np.testing.assert_array_equal(f(x[0]), out[0])  # one observation as a batch of them


def test_a_dropped_block_leaves_the_vector_and_relative_positions_are_taken_before_it_goes():
    f = ObsFeatures(hand=1, points=(4,), drop=((1, 3), (7, 1)))
    x = np.arange(11, dtype=np.float32)[None] + np.array([[0.0], [10.0]], dtype=np.float32)
    out = f(x)
    assert out.shape == (2, 11 - 4 + 3) and f.dim(11) == 10
    np.testing.assert_array_equal(out[:, :7], x[:, [0, 4, 5, 6, 8, 9, 10]])  # x[1:4] and x[7] gone, in order
    np.testing.assert_array_equal(out[:, 7:], x[:, 4:7] - x[:, 1:4])  # the hand's position still served
    back = ObsFeatures.from_state_dict(f.state_dict())
    assert back == f and ObsFeatures.from_state_dict({"hand": 1, "points": [4]}).drop == ()  # an older checkpoint


def _episodes(rng, n=3, T=20, D=12):
    return [Episode("t", rng.normal(size=(T, D)).astype(np.float32), rng.uniform(-1, 1, (T, 2)).astype(np.float32))
            for _ in range(n)]


def test_the_normalizer_applies_the_features_and_keeps_them_through_save_and_load():
    rng = np.random.default_rng(0)
    eps = _episodes(rng)
    f = ObsFeatures(0, (3, 6, 9))
    norm = Normalizer.fit(eps, f)
    assert norm.obs_mean.shape == (21,)
    x = eps[1].obs[:5]
    z = norm.obs(x)
    np.testing.assert_allclose(z[:, 12:15], ((x[:, 3:6] - x[:, 0:3]) - norm.obs_mean[12:15]) / norm.obs_std[12:15],
                               rtol=1e-6)
    buf = io.BytesIO()
    torch.save(norm.state_dict(), buf)  # what model.pt holds, read back as load_policy reads it
    buf.seek(0)
    back = Normalizer.from_state_dict(torch.load(buf, weights_only=True))
    assert back.features == f
    np.testing.assert_array_equal(back.obs(x), z)
    plain = Normalizer.fit(eps)  # a checkpoint written before the feature existed has no "features" entry
    assert "features" not in plain.state_dict() and Normalizer.from_state_dict(plain.state_dict()).features is None


def _key(cfg):
    return store.key_of(store.train_preimage(cfg, method_class(cfg)))


def test_obs_features_are_in_the_training_key_only_when_set():
    base = resolve("cpu", suite="metaworld-goal", method="mtact")
    rel = resolve("cpu", suite="metaworld-goal", method="mtact", overrides=["obs.features=relative"])
    assert "obs" not in store.train_preimage(base, method_class(base))  # earlier state runs keep their keys
    assert store.train_preimage(rel, method_class(rel))["obs"] == {"features": "relative"}
    assert _key(base) != _key(rel)
    img = resolve("cpu", suite="metaworld-goal", method="mtact", overrides=["obs.mode=image+state"])
    assert "features" not in store.train_preimage(img, method_class(img))["obs"]  # nor earlier image runs
    assert store.tokenizer_preimage(rel) == store.tokenizer_preimage(base)  # the tokenizer reads no observation


def test_obs_drop_is_in_the_training_key_only_when_set_and_names_the_suites_blocks():
    from harness.protocol.registry import SUITES
    from harness.stages.data import obs_features

    base = resolve("cpu", suite="libero-goal", method="mtact")
    drop = resolve("cpu", suite="libero-goal", method="mtact", overrides=["obs.drop=arm_joints"])
    both = resolve("cpu", suite="libero-goal", method="mtact", overrides=["obs.drop=arm_joints", "obs.features=relative"])
    assert "obs" not in store.train_preimage(base, method_class(base))
    assert store.train_preimage(drop, method_class(drop))["obs"] == {"drop": "arm_joints"}
    assert store.train_preimage(both, method_class(both))["obs"] == {"features": "relative", "drop": "arm_joints"}
    assert len({_key(base), _key(drop), _key(both)}) == 3
    lg = SUITES.load("libero-goal")
    assert lg.state_blocks == (("arm_joints", 11, 7),)  # eef pos 3, rotation 6, fingers 2, then the 7 joints
    assert obs_features(base, lg) is None and obs_features(drop, lg) == ObsFeatures(0, (), ((11, 7),))
    assert obs_features(both, lg) == ObsFeatures(*lg.positions, ((11, 7),))
    with pytest.raises(ConfigError, match="metaworld-goal has no state block 'arm_joints'; it declares none") as e:
        resolve("cpu", suite="metaworld-goal", overrides=["obs.drop=arm_joints"])
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="has no state block 'joints'; it declares arm_joints"):
        resolve("cpu", suite="libero-goal", overrides=["obs.drop=joints"])
    with pytest.raises(ConfigError, match="names a block twice"):
        resolve("cpu", suite="libero-goal", overrides=["obs.drop=arm_joints,arm_joints"])
    with pytest.raises(ConfigError, match="obs.mode=image does not give the policy"):
        resolve("cpu", suite="libero-goal", overrides=["obs.drop=arm_joints", "obs.mode=image"])


def test_what_obs_features_cannot_serve_is_one_line():
    with pytest.raises(ConfigError, match="pointmass-goal declares no positions") as e:
        resolve("cpu", suite="pointmass-goal", overrides=["obs.features=relative"])
    assert "\n" not in str(e.value) and "obs.features=none" in str(e.value)
    with pytest.raises(ConfigError, match="obs.mode=image does not give the policy"):
        resolve("cpu", suite="metaworld-goal", overrides=["obs.features=relative", "obs.mode=image"])
    with pytest.raises(ConfigError, match="obs.features: 'bogus' is not one of none, relative"):
        resolve("cpu", suite="metaworld-goal", overrides=["obs.features=bogus"])


def test_the_suites_positions_point_at_positions_in_their_state():
    from harness.protocol.registry import SUITES

    mw = SUITES.load("metaworld-goal")
    assert mw.positions == (0, (4, 11, 36))  # hand, object 1, object 2, goal of Metaworld's 39-d observation
    lg = SUITES.load("libero-goal")
    n_obj, n_fix, _ = lg.layout
    assert lg.positions == (0, tuple(18 + 9 * k for k in range(n_obj + n_fix)))  # eef; each pose's position
    assert lg.positions[1][-1] + 9 <= lg.obs_dim - lg.layout[2]  # the last pose ends where the joints begin


SUBSET = "metaworld-goal@reach+pick-place"  # two tasks: demos and episodes of the whole suite cost minutes


def test_training_and_evaluation_see_the_same_featured_observation(tmp_path):
    """A tiny MT-ACT trained and evaluated through the CLI on metaworld-goal with relative features: the
    saved policy's input is 39 + 9 wide, and the observation the evaluator feeds it for a demo state is the
    training sample of that state, to the bit."""
    from harness.cli import main
    from harness.stages.data import split_episodes
    from harness.stages.pipeline import build_data, ensure_demos, load_policy

    over = ["data.n_demos=2", "model.d_model=32", "model.layers=1", "model.heads=2", "train.steps=30",
            "train.batch_size=16", "eval.episodes=1", "obs.features=relative"]
    args = ["eval", "--method", "mtact", "--suite", SUBSET, "--results", str(tmp_path), "--quiet"]
    for o in over:
        args += ["--set", o]
    assert main(args) == 0
    cfg = resolve("cpu", suite=SUBSET, method="mtact", overrides=over)
    run = store.run_dir(tmp_path, cfg, method_class(cfg))
    policy = load_policy(run)
    assert policy.method.spec.obs_dim == 48 and policy.norm.features == ObsFeatures(0, (4, 11, 36))
    assert list(run.glob("eval/*/episodes.csv"))
    data = build_data(cfg, tmp_path, progress=False)  # the cached demos, split and normalised as in training
    _, episodes, _ = ensure_demos(cfg, tmp_path, progress=False)
    raw = split_episodes(episodes, cfg.data.val_every)[0][0].obs[:1]  # the first training sample's state
    torch.testing.assert_close(policy.obs_batch(raw), data.train.obs[:1], rtol=0, atol=0)
