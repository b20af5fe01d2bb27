"""A larger demo set goes on from a smaller cached one (``harness.stages.pipeline.smaller_demo_cache``): n = 100
after n = 50 generates only the 50 new demos per task, and the file equals a fresh n = 100 run's. A smaller set
is the first n of a larger cached one (``larger_demo_cache``), with the attempts a fresh run would record.

How these fail: a resume that restarts a task's attempts at 0 (or at the number of demos instead of the
attempts) repeats or skips starts and fails the first test's equality; a resume that ignores the smaller
cache fails the call count; one that takes a cache of other demos (another seed or noise) fails the
third; a plan estimate that counts every demo fails the fourth. A prefix that records the larger run's attempts
(or the number of demos) instead of those up to the n-th demo fails the attempts equality; one that skips the
attempt cap would hand out demos a fresh run stops before (the cap test); an estimate that ignores the larger
cache counts demos to generate."""
from __future__ import annotations

import numpy as np
import pytest

from harness.protocol import store
from harness.protocol.config import resolve
from harness.stages.data import demo_cache_path, read_demo_attempts
from harness.stages.pipeline import ensure_demos, larger_demo_cache
from suites.base import Episode, max_demo_attempts, scripted_demos


class _Flaky:
    """The least a suite needs for ``scripted_demos``: every third attempt of a task fails."""

    name, task_ids = "flaky", ("a", "b")

    def make_env(self, task_id):
        return type("Env", (), {"close": lambda self: None})()

    def demo_init(self, task_id, index, seed):
        return 1000 * seed + index, index


def _attempts(calls):
    def attempt(env, tid, env_seed, k):
        calls.append((tid, k))
        if k % 3 == 1:
            return None
        return Episode(tid, np.full((2, 1), env_seed, np.float32), np.zeros((2, 1), np.float32), True, start=(env_seed, k))
    return attempt


def _spy(monkeypatch) -> list:
    """Record the ``resume`` every ``PointmassGoal.generate_demos`` call gets (its signature kept)."""
    from suites.pointmass import PointmassGoal

    made, real = [], PointmassGoal.generate_demos

    def generate_demos(self, n_per_task, seed, progress=True, noise=0.0, resume=None):
        made.append(resume)
        return real(self, n_per_task, seed, progress=progress, noise=noise, resume=resume)

    monkeypatch.setattr(PointmassGoal, "generate_demos", generate_demos)
    return made


def test_resumed_demos_equal_a_fresh_run_and_roll_out_only_the_new_starts():
    fresh_suite, calls = _Flaky(), []
    fresh = scripted_demos(fresh_suite, 5, 0, _attempts(calls), progress=False)
    small_suite = _Flaky()
    small = scripted_demos(small_suite, 3, 0, _attempts([]), progress=False)
    resume = {t: ([e for e in small if e.task_id == t], small_suite.demo_attempts[t]) for t in small_suite.task_ids}
    more_suite, more_calls = _Flaky(), []
    more = scripted_demos(more_suite, 5, 0, _attempts(more_calls), progress=False, resume=resume)
    assert [(e.task_id, e.start) for e in more] == [(e.task_id, e.start) for e in fresh]
    assert more_suite.demo_attempts == fresh_suite.demo_attempts == {"a": 7, "b": 7}
    assert more_calls == [c for c in calls if c[1] >= 4]  # only the attempts after the third success
    with pytest.raises(ValueError, match="not fewer than"):
        scripted_demos(_Flaky(), 3, 0, _attempts([]), progress=False, resume=resume)


def test_ensure_demos_extends_a_smaller_cache_to_the_bytes_of_a_fresh_run(tmp_path, monkeypatch, capsys):
    from suites.pointmass import PointmassGoal

    cfg = lambda n: resolve("cpu", suite="pointmass-goal", overrides=[f"data.n_demos={n}"])
    ensure_demos(cfg(2), tmp_path / "a", progress=False)
    made = _spy(monkeypatch)
    ensure_demos(cfg(4), tmp_path / "a")
    assert made and made[0] is not None and all(len(d) == 2 for d, _ in made[0].values())
    assert "going on from the 2 demos per task" in capsys.readouterr().err
    ensure_demos(cfg(4), tmp_path / "b", progress=False)  # fresh
    assert made[1] is None
    suite = PointmassGoal()
    a, b = (demo_cache_path(store.cache_dir(tmp_path / r), suite, 4, 0) for r in "ab")
    with np.load(a) as za, np.load(b) as zb:
        assert za.files == zb.files and all(np.array_equal(za[k], zb[k]) for k in za.files)
    assert read_demo_attempts(a) == {t: 4 for t in suite.task_ids}


def test_a_cache_of_other_demos_is_never_extended(tmp_path, monkeypatch):
    ensure_demos(resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2", "data.demo_seed=1"]), tmp_path,
                 progress=False)
    ensure_demos(resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2", "data.demo_noise=0.2"]), tmp_path,
                 progress=False)
    made = _spy(monkeypatch)
    ensure_demos(resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=4"]), tmp_path, progress=False)
    assert made == [None]


def test_the_plan_estimate_counts_only_the_demos_still_to_generate(tmp_path):
    from harness.scale.plans import PlannedCell, estimate, throughput

    ensure_demos(resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2"]), tmp_path, progress=False)
    planned = [PlannedCell("demos", None, resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=5"]))]
    extended, per_cached = estimate(planned, tmp_path, 1), throughput(tmp_path, "pointmass-goal")["demo"]
    from suites.pointmass import PointmassGoal

    small = demo_cache_path(store.cache_dir(tmp_path), PointmassGoal(), 2, 0)
    small.rename(small.with_name("kept-aside.npz"))  # its timing sidecar stays: the same seconds per demo
    fresh = estimate(planned, tmp_path, 1)
    per = throughput(tmp_path, "pointmass-goal")["demo"]  # uncalibrated now: the default
    assert extended["demo_sets"] == fresh["demo_sets"] == 1
    # everything but the demos costs the same; 3 of 5 demos per task are left to generate, not 5
    assert extended["seconds"] - 3 * 4 * per_cached == pytest.approx(fresh["seconds"] - 5 * 4 * per)


def test_the_plan_estimate_leaves_out_a_stopped_runs_finished_tasks(tmp_path):
    from harness.scale.plans import PlannedCell, estimate
    from harness.stages.data import demo_parts_dir, write_demos
    from suites.pointmass import PointmassGoal

    cfg = resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=5"])
    planned = [PlannedCell("demos", None, cfg)]
    before = estimate(planned, tmp_path, 1)["seconds"]
    suite = PointmassGoal()
    parts = demo_parts_dir(demo_cache_path(store.cache_dir(tmp_path), suite, 5, 0))
    parts.mkdir(parents=True)
    write_demos(parts / f"{suite.task_ids[0]}.npz", [Episode(suite.task_ids[0], np.zeros((2, suite.obs_dim), np.float32),
                                                              np.zeros((2, suite.action_dim), np.float32), True)])
    from harness.stages.data import demo_seconds

    assert before - estimate(planned, tmp_path, 1)["seconds"] == pytest.approx(5 * demo_seconds(tmp_path, suite.name)[0])


class _FlakySuite(_Flaky):
    """``_Flaky`` as ``larger_demo_cache`` reads it: a cache file's sizes and a resumable ``generate_demos``."""

    version, obs_dim, action_dim = "1", 1, 1

    def __init__(self, fail=lambda k: k % 3 == 1):
        self.fail = fail

    def generate_demos(self, n_per_task, seed, progress=True, resume=None):
        def attempt(env, tid, env_seed, k):
            if self.fail(k):
                return None
            return Episode(tid, np.full((2, 1), env_seed, np.float32), np.zeros((2, 1), np.float32), True,
                           start=(env_seed, k))
        return scripted_demos(self, n_per_task, seed, attempt, progress=False, resume=resume)


def _cache(tmp_path, suite, n):
    from harness.stages.data import write_demos

    path = demo_cache_path(tmp_path, suite, n, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_demos(path, suite.generate_demos(n, 0), suite.demo_attempts)
    return path


def test_the_first_n_of_a_larger_cache_are_a_fresh_runs_demos_and_attempts(tmp_path):
    _cache(tmp_path, _FlakySuite(), 5)
    fresh_suite = _FlakySuite()
    fresh = fresh_suite.generate_demos(3, 0)
    demos, attempts, source = larger_demo_cache(_FlakySuite(), demo_cache_path(tmp_path, _FlakySuite(), 3, 0), 3, 0, 0.0)
    assert source.name.endswith("-n5.npz")
    assert [(e.task_id, e.start) for e in demos] == [(e.task_id, e.start) for e in fresh]
    assert attempts == fresh_suite.demo_attempts == {"a": 4, "b": 4}  # 5 demos took 7 attempts per task


def test_no_prefix_past_the_attempt_cap_of_the_smaller_run(tmp_path):
    late = lambda k: k < 26  # the demonstrator fails on the first 26 starts
    _cache(tmp_path, _FlakySuite(late), 3)  # demos from starts 26, 27, 28
    with pytest.raises(RuntimeError, match="in 26 attempts"):  # a fresh n = 1 run stops before start 26
        _FlakySuite(late).generate_demos(1, 0)
    assert max_demo_attempts(1) == 26
    assert larger_demo_cache(_FlakySuite(late), demo_cache_path(tmp_path, _FlakySuite(late), 1, 0), 1, 0, 0.0) is None
    assert larger_demo_cache(_FlakySuite(late), demo_cache_path(tmp_path, _FlakySuite(late), 2, 0), 2, 0, 0.0)


def test_ensure_demos_takes_the_first_n_of_a_larger_cache_to_the_bytes_of_a_fresh_run(tmp_path, monkeypatch, capsys):
    from suites.pointmass import PointmassGoal

    cfg = lambda n, *o: resolve("cpu", suite="pointmass-goal", overrides=[f"data.n_demos={n}", *o])
    ensure_demos(cfg(4), tmp_path / "a", progress=False)
    ensure_demos(cfg(4, "data.demo_noise=0.2"), tmp_path / "a", progress=False)
    made = _spy(monkeypatch)
    ensure_demos(cfg(2), tmp_path / "a")
    assert made == [] and "the first 2 demos per task of pointmass-goal-v1-seed0-n4.npz" in capsys.readouterr().err
    ensure_demos(cfg(2, "data.demo_seed=1"), tmp_path / "a", progress=False)  # another seed: generated
    assert made == [None]
    ensure_demos(cfg(2), tmp_path / "b", progress=False)  # fresh
    a, b = (demo_cache_path(store.cache_dir(tmp_path / r), PointmassGoal(), 2, 0) for r in "ab")
    assert a.read_bytes() == b.read_bytes()


def test_the_plan_estimate_counts_no_demos_for_a_prefix_of_a_larger_cache(tmp_path):
    from harness.scale.plans import PlannedCell, estimate

    ensure_demos(resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=4"]), tmp_path, progress=False)
    planned = [PlannedCell("demos", None, resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2"]))]
    assert estimate(planned, tmp_path, 1)["demo_sets"] == 0
    planned = [PlannedCell("demos", None, resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=6"]))]
    assert estimate(planned, tmp_path, 1)["demo_sets"] == 1
