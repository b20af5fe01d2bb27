"""Scripted demos generated in worker processes, one task each (``harness.stages.pipeline.generate_demos``): the
demos, their order, their attempt counts and the cache file's bytes are those of one process, with DART
noise and when going on from a smaller cache.

How these fail: a pool that returns tasks in the order they finish (not the suite's) fails the order
check; a worker that drops ``noise`` or ``resume`` rolls out other demos (the equality); attempt counts
not gathered from the workers fail the attempts check and leave the cache without them; ``ensure_demos``
that ignores ``workers`` or never records it fails the timing check; a throughput that does not count
the processes fails the seconds-per-demo check; a ``harness demos --workers`` that is not passed on fails
the CLI test."""
from __future__ import annotations

import json

import numpy as np
import pytest

from harness.protocol import store
from harness.protocol.config import resolve
from harness.protocol.registry import make_suite
from harness.stages.data import (
    demo_cache_path,
    demo_timing_path,
    read_demo_attempts,
    read_demo_seconds,
)
from harness.stages.pipeline import ensure_demos, generate_demos


def _same(a, b) -> None:
    assert [(e.task_id, e.start) for e in a] == [(e.task_id, e.start) for e in b]
    assert all(np.array_equal(x.obs, y.obs) and np.array_equal(x.actions, y.actions) for x, y in zip(a, b))


def test_workers_give_the_demos_of_one_process_with_noise_and_resume():
    suite = make_suite("pointmass-goal")
    one, att_one, used_one, _ = generate_demos(suite, 3, 0, {"noise": 0.2}, workers=1, progress=False)
    two, att_two, used_two, _ = generate_demos(make_suite("pointmass-goal"), 3, 0, {"noise": 0.2}, workers=2,
                                            progress=False)
    assert (used_one, used_two) == (1, 2)
    _same(one, two)
    assert att_one == att_two and list(att_two) == list(suite.task_ids)
    clean, _, _, _ = generate_demos(make_suite("pointmass-goal"), 3, 0, {}, workers=1, progress=False)
    assert not np.array_equal(clean[0].obs, two[0].obs)  # the noise reached the workers
    small = make_suite("pointmass-goal")
    first, att_small, _, _ = generate_demos(small, 1, 0, {"noise": 0.2}, workers=1, progress=False)
    resume = {t: ([e for e in first if e.task_id == t], att_small[t]) for t in small.task_ids}
    more, att_more, _, _ = generate_demos(make_suite("pointmass-goal"), 3, 0, {"noise": 0.2, "resume": resume},
                                       workers=2, progress=False)
    _same(one, more)
    assert att_more == att_one


def test_a_subset_suite_in_workers():
    """metaworld-goal restricted to two tasks: its name, with the selector, is what a worker rebuilds; the
    attempt counts come back from the workers."""
    name = "metaworld-goal@reach+pick-place"
    pytest.importorskip("metaworld")
    one, att_one, _, _ = generate_demos(make_suite(name), 2, 0, {}, workers=1, progress=False)
    two, att_two, used, _ = generate_demos(make_suite(name), 2, 0, {}, workers=2, progress=False)
    assert used == 2 and att_one == att_two and set(att_two) == {"reach", "pick-place"}
    _same(one, two)


def test_ensure_demos_in_workers_writes_the_bytes_of_one_process(tmp_path, monkeypatch):
    import harness.stages.pipeline as P

    cfg = resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=3"])
    assert cfg.eval.workers == 2
    ensure_demos(cfg, tmp_path / "serial", progress=False)  # under PARALLEL_DEMOS_S: one process
    monkeypatch.setattr(P, "PARALLEL_DEMOS_S", 0.0)
    ensure_demos(cfg, tmp_path / "pool", progress=False)  # eval.workers processes
    suite = make_suite("pointmass-goal")
    a, b = (demo_cache_path(store.cache_dir(tmp_path / r), suite, 3, 0) for r in ("serial", "pool"))
    with np.load(a) as za, np.load(b) as zb:
        assert za.files == zb.files and all(np.array_equal(za[k], zb[k]) for k in za.files)
    assert read_demo_attempts(b) == {t: 3 for t in suite.task_ids}
    assert [json.loads(demo_timing_path(p).read_text())["workers"] for p in (a, b)] == [1, 2]
    t = json.loads(demo_timing_path(b).read_text())
    assert read_demo_seconds(b) == pytest.approx(t["seconds"] * 2 / t["demos"])  # process-seconds per demo


def test_harness_demos_workers_flag(tmp_path, monkeypatch, capsys):
    import harness.stages.pipeline as P
    from harness.cli import main

    monkeypatch.setattr(P, "PARALLEL_DEMOS_S", 0.0)
    main(["demos", "--suite", "pointmass-goal", "--n", "2", "--workers", "3", "--results", str(tmp_path), "--quiet"])
    assert "8 demos (2 per task)" in capsys.readouterr().out
    cache = demo_cache_path(store.cache_dir(tmp_path), make_suite("pointmass-goal"), 2, 0)
    assert json.loads(demo_timing_path(cache).read_text())["workers"] == 3


def test_an_error_in_a_worker_is_raised_in_the_parent():
    """A worker's exception (here: the suite it rebuilds by name has no such task) reaches the caller as
    itself, with its message, and the pool is gone (``with Pool`` terminates it)."""

    class Named:  # a suite whose name a worker cannot rebuild
        name, task_ids = "pointmass-goal@nope", ("a", "b")

        def generate_demos(self, n_per_task, seed, progress=True, tasks=None):
            raise AssertionError("the parent never generates: the workers do")

    with pytest.raises(ValueError, match="no task 'nope'"):
        generate_demos(Named(), 1, 0, {}, workers=2, progress=False)


def test_a_stopped_generation_goes_on_from_its_finished_tasks(tmp_path, monkeypatch):
    """With ``parts`` (a long generation), each finished task's demos are kept in ``demo_parts_dir``: a run
    stopped in its third task goes on from the two finished ones, generating only the rest, to the demos of
    one uninterrupted process; ``ensure_demos`` removes the parts once the cache is whole. Fails if parts
    are not written, not read back (every task generated again), read back wrong (the equality), or left."""
    import harness.stages.pipeline as P
    from harness.stages.data import demo_parts_dir

    fresh, att_fresh, *_ = generate_demos(make_suite("pointmass-goal"), 2, 0, {}, workers=1, progress=False)
    parts, calls, real = tmp_path / "parts", [], P._task_demos

    def stops_at_the_third(job):
        calls.append(job[4])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(job)

    monkeypatch.setattr(P, "_task_demos", stops_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        generate_demos(make_suite("pointmass-goal"), 2, 0, {}, workers=1, progress=False, parts=parts)
    tasks = make_suite("pointmass-goal").task_ids
    assert sorted(f.stem for f in parts.glob("*.npz")) == sorted(tasks[:2])
    calls.clear()
    monkeypatch.setattr(P, "_task_demos", lambda job: calls.append(job[4]) or real(job))
    again, att_again, _, made = generate_demos(make_suite("pointmass-goal"), 2, 0, {}, workers=1, progress=False,
                                               parts=parts)
    assert calls == list(tasks[2:]) and made == 2 * len(tasks[2:])
    _same(fresh, again)
    assert att_again == att_fresh
    monkeypatch.setattr(P, "_task_demos", real)  # the pool's workers pickle it by name
    monkeypatch.setattr(P, "PARALLEL_DEMOS_S", 0.0)
    cfg = resolve("cpu", suite="pointmass-goal", overrides=["data.n_demos=2"])
    ensure_demos(cfg, tmp_path / "root", progress=False)
    cache = demo_cache_path(store.cache_dir(tmp_path / "root"), make_suite("pointmass-goal"), 2, 0)
    assert cache.exists() and not demo_parts_dir(cache).exists()


def test_a_sweep_makes_every_demo_set_once_before_its_parallel_stages(tmp_path, monkeypatch):
    """``sweeps.prepare`` generates the demos of every cell still to train (methods without a tokenizer
    too), one call per (suite, n, seed, noise) with the sweep's processes, before any parallel stage.
    Regression: only the tokenizer cells' demos were made first, keyed without the noise, so two MT-ACT
    jobs generated the same demos side by side and a DART cell's were never made up front."""
    import harness.stages.pipeline as P
    from harness.scale.sweeps import prepare

    made = []
    monkeypatch.setattr(P, "ensure_demos", lambda cfg, root, progress=True, workers=None:
                        made.append((cfg.data.demo_noise, cfg.method, workers)))

    class Stop(Exception):
        pass

    class Backend:  # stops at the first stage: only the demos step runs
        name, jobs = "local", 2

        def map(self, *args, **kwargs):
            raise Stop

    cfgs = [resolve("cpu", suite="pointmass-goal", method=m, overrides=[f"data.demo_noise={z}"])
            for m in ("mtact", "cfm") for z in (0.0, 0.1)]
    with pytest.raises(Stop):
        prepare(cfgs, tmp_path, jobs=2, progress=False, backend=Backend())
    assert sorted((z, w) for z, _, w in made) == [(0.0, 2), (0.1, 2)]
