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

from types import SimpleNamespace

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


# ---- a version that changed only some tasks' demonstrators (Suite.demos_kept_from) ---------------------
# How these fail: a lookup that ignores the declaration regenerates every task (the spy sees them all); one
# that also takes the changed task from the earlier version copies its tampered demos (the bytes differ
# from a fresh run's); one that takes the earlier version's demos of another seed or noise fails the seed
# case; an estimate that ignores the earlier version counts every task's demos.
def _kept_spy(monkeypatch, version="2") -> list:
    """PointmassGoal at ``version``, its first task's demonstrator declared changed since version 1; returns
    the tasks every ``generate_demos`` call is asked for."""
    from suites.pointmass import PointmassGoal

    made, real = [], PointmassGoal.generate_demos

    def generate_demos(self, n_per_task, seed, progress=True, noise=0.0, resume=None, tasks=None):
        made.append(tuple(tasks or self.task_ids))
        return real(self, n_per_task, seed, progress=progress, noise=noise, resume=resume, tasks=tasks)

    monkeypatch.setattr(PointmassGoal, "generate_demos", generate_demos)
    _same_starts(monkeypatch)
    monkeypatch.setattr(PointmassGoal, "version", version)
    monkeypatch.setattr(PointmassGoal, "demos_kept_from", ("1", (PointmassGoal().task_ids[0],)))
    return made


def _same_starts(monkeypatch):
    """PointmassGoal's demo starts independent of its version (as LIBERO's ``starts_version`` keeps them)."""
    from suites.base import stable_seed
    from suites.pointmass import PointmassGoal

    monkeypatch.setattr(PointmassGoal, "demo_init", lambda self, t, i, seed: (stable_seed("pm", "demo", seed, t, i), i))


def _tamper(path, task):
    """Shift the observations of ``task``'s demos in a cache file (what a changed demonstrator would make)."""
    from harness.stages.data import read_demos, write_demos
    from suites.pointmass import PointmassGoal

    demos, attempts = read_demos(path, PointmassGoal(), 2), read_demo_attempts(path)
    moved = [Episode(e.task_id, e.obs + (1.0 if e.task_id == task else 0.0), e.actions, e.success, start=e.start)
             for e in demos]
    path.unlink()
    write_demos(path, moved, attempts)


def test_a_version_takes_its_unchanged_tasks_demos_from_the_earlier_one(tmp_path, monkeypatch, capsys):
    from suites.pointmass import PointmassGoal

    cfg = lambda *o: resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2", *o])
    _same_starts(monkeypatch)
    ensure_demos(cfg(), tmp_path / "a", progress=False)  # version 1
    first = PointmassGoal().task_ids[0]
    _tamper(demo_cache_path(store.cache_dir(tmp_path / "a"), PointmassGoal(), 2, 0), first)
    made = _kept_spy(monkeypatch)
    ensure_demos(cfg(), tmp_path / "a")
    assert made == [(first,)]
    assert f"{len(PointmassGoal().task_ids) - 1} of {len(PointmassGoal().task_ids)} tasks' demos from " \
           "pointmass-goal-v1-seed0-n2.npz" in capsys.readouterr().err
    ensure_demos(cfg(), tmp_path / "b", progress=False)  # version 2, fresh: every task
    assert made[1:] == [tuple(PointmassGoal().task_ids)]
    a, b = (demo_cache_path(store.cache_dir(tmp_path / r), PointmassGoal(), 2, 0) for r in "ab")
    assert a.name == "pointmass-goal-v2-seed0-n2.npz" and a.read_bytes() == b.read_bytes()
    made.clear()
    ensure_demos(cfg("data.demo_seed=1"), tmp_path / "a", progress=False)  # no version 1 cache of that seed
    assert made == [tuple(PointmassGoal().task_ids)]


def test_the_unchanged_tasks_come_from_a_larger_cache_of_the_earlier_version(tmp_path, monkeypatch):
    from suites.pointmass import PointmassGoal

    cfg = lambda n: resolve("cpu", suite="pointmass-goal", overrides=[f"data.n_demos={n}"])
    _same_starts(monkeypatch)
    ensure_demos(cfg(4), tmp_path / "a", progress=False)  # version 1, 4 per task
    made = _kept_spy(monkeypatch)
    ensure_demos(cfg(2), tmp_path / "a", progress=False)
    assert made == [(PointmassGoal().task_ids[0],)]
    ensure_demos(cfg(2), tmp_path / "b", progress=False)
    a, b = (demo_cache_path(store.cache_dir(tmp_path / r), PointmassGoal(), 2, 0) for r in "ab")
    assert a.read_bytes() == b.read_bytes()


def test_the_plan_estimate_counts_only_the_changed_tasks_demos(tmp_path, monkeypatch):
    from harness.scale.plans import PlannedCell, estimate, throughput
    from suites.pointmass import PointmassGoal

    cfg = lambda: resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=3"])
    _same_starts(monkeypatch)
    ensure_demos(cfg(), tmp_path, progress=False)  # version 1
    _kept_spy(monkeypatch)
    planned = [PlannedCell("demos", None, cfg())]
    kept, per = estimate(planned, tmp_path, 1), throughput(tmp_path, "pointmass-goal")["demo"]
    old = demo_cache_path(store.cache_dir(tmp_path), SimpleNamespace(name="pointmass-goal", version="1"), 3, 0)
    old.rename(old.with_name("kept-aside.npz"))  # its timing sidecar stays: the same seconds per demo
    every, per_every = estimate(planned, tmp_path, 1), throughput(tmp_path, "pointmass-goal")["demo"]
    n_tasks = len(PointmassGoal().task_ids)
    assert kept["demo_sets"] == every["demo_sets"] == 1
    # everything but the demos costs the same; one task's 3 demos are left to generate, not every task's
    assert kept["seconds"] - 3 * per == pytest.approx(every["seconds"] - 3 * n_tasks * per_every)


def test_a_declared_version_whose_demo_starts_moved_is_an_error(tmp_path, monkeypatch):
    """Base suites seed their demo starts with the version: declaring demos_kept_from there would hand out
    demos from other starts."""
    from suites.pointmass import PointmassGoal

    cfg = resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2"])
    ensure_demos(cfg, tmp_path, progress=False)  # version 1, its own starts
    monkeypatch.setattr(PointmassGoal, "version", "2")
    monkeypatch.setattr(PointmassGoal, "demos_kept_from", ("1", (PointmassGoal().task_ids[0],)))
    with pytest.raises(RuntimeError, match="did not start where this version's would"):
        ensure_demos(cfg, tmp_path, progress=False)
