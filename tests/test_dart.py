"""DART demos (``data.demo_noise``, docs/protocol.md "Demonstrations with recoveries"): the env executes
a perturbed action, the demo records the demonstrator's own action at the state reached; the setting is
in the keys and the cache name, off by default, and every combination it cannot serve is one line.

How these fail: a demo that recorded the executed (noisy) action fails the first test's action check; a
noise that never reached the env fails its "the states differ" check; a key that ignored the setting, or
a default key that moved, fails the second; a missing guard fails the third with a traceback or no error.
``data.demo_noise_until = "engaged"``: a rollout that kept perturbing after the target was engaged (or stopped
before) fails the engaged test's executed-action checks; a key or cache name that ignored it fails the last."""
from __future__ import annotations

import numpy as np
import pytest

from harness.protocol import store
from harness.protocol.config import ConfigError, resolve
from harness.stages.data import demo_cache_path
from harness.stages.pipeline import ensure_demos, method_class
from suites.base import dart_action
from suites.pointmass import PointmassGoal, expert_action


def test_dart_demos_record_the_demonstrators_action_at_the_states_the_noise_reached():
    suite = PointmassGoal()
    clean = suite.generate_demos(3, seed=0, progress=False)
    noisy = suite.generate_demos(3, seed=0, progress=False, noise=0.5)
    assert [e.start for e in clean] == [e.start for e in noisy]  # the same starts
    moved = 0
    for c, e in zip(clean, noisy):
        env = suite.make_env(e.task_id)
        env.reset(seed=e.start[0], options={"init_index": e.start[1]})
        rng = np.random.default_rng(e.start[0])  # the demonstrator's own noise stream, as generate_demos seeds it
        for t in range(len(e.actions)):
            # the recorded target is what the demonstrator does at the recorded (perturbed) state
            assert np.array_equal(e.actions[t], expert_action(e.obs[t], env.goal, rng))
        n = min(len(c.obs), len(e.obs))
        moved += int(not np.allclose(c.obs[:n], e.obs[:n]))
        assert np.array_equal(c.obs[0], e.obs[0])
    assert moved == len(noisy)  # every noisy demo visits other states than its clean twin


def test_dart_action_perturbs_only_the_named_dimensions_and_stays_in_range():
    a = np.array([0.99, -0.2, 1.0, 0.5], np.float32)
    out = dart_action(a, 0.5, (0, 1), np.random.default_rng(0))
    assert out.dtype == a.dtype and np.array_equal(out[2:], a[2:]) and not np.array_equal(out[:2], a[:2])
    assert np.all(np.abs(out) <= 1.0)
    assert np.array_equal(dart_action(a, 0.5, (0, 1), np.random.default_rng(0)), out)  # seeded


def test_demo_noise_is_in_the_keys_and_the_cache_name_and_off_by_default(tmp_path):
    base = resolve("cpu", suite="pointmass-goal", method="cfm")
    dart = resolve("cpu", suite="pointmass-goal", method="cfm", overrides=["data.demo_noise=0.2"])
    assert "demo_noise" not in store.tokenizer_preimage(base)["data"]  # earlier results keep their keys
    assert store.tokenizer_preimage(dart)["data"]["demo_noise"] == 0.2
    assert (store.key_of(store.train_preimage(base, method_class(base)))
            != store.key_of(store.train_preimage(dart, method_class(dart))))
    suite = PointmassGoal()
    assert demo_cache_path(tmp_path, suite, 25, 0) != demo_cache_path(tmp_path, suite, 25, 0, 0.2)
    assert demo_cache_path(tmp_path, suite, 25, 0).name == "pointmass-goal-v1-seed0-n25.npz"  # unchanged


def test_what_demo_noise_cannot_serve_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="needs obs.mode=state"):
        resolve("cpu", suite="pointmass-goal", overrides=["data.demo_noise=0.2", "obs.mode=image"])
    with pytest.raises(ConfigError, match="data.demos reads recorded demos"):
        resolve("cpu", suite="libero-goal", overrides=["data.demo_noise=0.2", "data.demos=/nowhere"])
    cfg = resolve("cpu", suite="metaworld-goal", overrides=["data.demo_noise=0.2"])
    with pytest.raises(ConfigError, match="set data.demo_noise=0") as e:
        ensure_demos(cfg, tmp_path, progress=False)  # raised before any simulator is built
    assert "\n" not in str(e.value)
    assert not (tmp_path / "cache").exists()  # nothing written


class _Env:
    """A LIBERO-like env for ``suites.libero_demos.rollout``: the target is engaged from step 5 on; it records
    the actions it executes."""

    def __init__(self):
        self.executed, self.t = [], 0

    def reset(self, seed=None, options=None):
        self.t = 0
        return np.zeros(3, np.float32), {"achieved": (), "engaged": False, "success": False}

    def step(self, a):
        self.executed.append(np.array(a))
        self.t += 1
        return (np.full(3, self.t, np.float32), 0.0, False, False,
                {"achieved": (), "engaged": self.t >= 5, "success": False})


class _Script:
    i = 0

    def action(self):
        return np.full(7, 0.1)


@pytest.mark.parametrize("until, clean_from", [("end", None), ("engaged", 5)])
def test_demo_noise_until_engaged_stops_the_noise_after_the_first_engaged_step(monkeypatch, until, clean_from):
    from suites import libero_demos

    monkeypatch.setitem(libero_demos.SCRIPTS, "fake", lambda env, task_id: _Script())
    env = _Env()
    ep = libero_demos.rollout(env, "t", 1, 2, 12, tail=None, suite_name="fake", noise=0.3, noise_dims=(0, 1, 2),
                              noise_until=until)
    assert ep["engaged"] and len(env.executed) == 12
    assert np.array_equal(ep["actions"], np.full((12, 7), 0.1, np.float32))  # the script's own action recorded
    perturbed = [not np.array_equal(a, np.full(7, 0.1)) for a in env.executed]
    # step 5's state is the first engaged one: its action and every later one execute unperturbed
    assert perturbed == ([True] * 12 if clean_from is None else [True] * 5 + [False] * 7)


def test_demo_noise_until_is_in_the_keys_and_cache_name_and_needs_the_noise(tmp_path):
    dart = resolve("cpu", suite="libero-goal", method="mtact", overrides=["data.demo_noise=0.3"])
    until = resolve("cpu", suite="libero-goal", method="mtact",
                    overrides=["data.demo_noise=0.3", "data.demo_noise_until=engaged"])
    assert "demo_noise_until" not in store.tokenizer_preimage(dart)["data"]  # earlier keys unchanged
    assert (store.key_of(store.train_preimage(dart, method_class(dart)))
            != store.key_of(store.train_preimage(until, method_class(until))))
    suite = PointmassGoal()
    name = demo_cache_path(tmp_path, suite, 5, 0, 0.3, "engaged").name
    assert name == "pointmass-goal-v1-seed0-dart0.3-until-engaged-n5.npz"
    assert demo_cache_path(tmp_path, suite, 5, 0, 0.3, "end") == demo_cache_path(tmp_path, suite, 5, 0, 0.3)
    with pytest.raises(ConfigError, match="set data.demo_noise too"):
        resolve("cpu", suite="libero-goal", overrides=["data.demo_noise_until=engaged"])
    with pytest.raises(ConfigError, match="demo_noise_until"):
        resolve("cpu", suite="libero-goal", overrides=["data.demo_noise=0.3", "data.demo_noise_until=never"])
    cfg = resolve("cpu", suite="pointmass-goal", overrides=["data.demo_noise=0.3", "data.demo_noise_until=engaged"])
    with pytest.raises(ConfigError, match="do not report when their target is engaged") as e:
        ensure_demos(cfg, tmp_path, progress=False)
    assert "\n" not in str(e.value) and not (tmp_path / "cache").exists()
