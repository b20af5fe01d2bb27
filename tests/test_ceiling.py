"""Ceilings (harness/stages/ceiling.py): the demonstrator's chunks, read from a fork of (env, demonstrator)
rolled ahead, reproduce the closed loop exactly on every scripted suite; the fork never touches the real
env; the tokenizer row runs the chunks through the tokenizer; the CLI caches and resumes its rows."""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.protocol.registry import make_suite
from harness.stages.ceiling import Fork, demonstrator_chunk, run_episode

os.environ.setdefault("MUJOCO_GL", "egl")


def _state(env):
    """What an episode's future depends on, as bytes: the MuJoCo state where there is one, and the
    wrapper's own step counter and observation."""
    parts = []
    raw = getattr(env, "mw", None) or getattr(getattr(env, "raw", None), "sim", None)
    data = getattr(raw, "data", None)
    if data is not None:
        d = getattr(data, "_data", data)  # robosuite wraps MjData
        for f in ("qpos", "qvel", "act", "mocap_pos", "mocap_quat", "qacc_warmstart"):
            parts.append(np.asarray(getattr(d, f)).tobytes())
        parts.append(np.float64(d.time).tobytes())
    parts.append(repr(getattr(env, "_steps", None)).encode())
    if hasattr(env, "pos"):
        parts += [env.pos.tobytes(), env.vel.tobytes()]
    return b"".join(parts)


def _check_fork_is_exact(suite_name: str, tasks, episodes=(0,), steps_before=5):
    """On each task: the fork leaves the env byte-identical, and the chunks row equals the closed loop
    (same steps and outcome; every executed action the demonstrator's own, fork_gap 0)."""
    suite = make_suite(suite_name)
    for task in tasks:
        env = suite.make_env(task)
        s, k = suite.eval_init(task, 0)
        env.reset(seed=s, options={"init_index": k})
        dem = suite.demonstrator(env, task, s)
        for _ in range(steps_before):
            env.step(dem.act())
        before = _state(env)
        chunk = demonstrator_chunk(env, dem, 16)
        assert chunk.shape == (16, suite.action_dim) and np.isfinite(chunk).all()
        assert _state(env) == before, f"{suite_name}/{task}: rolling the fork ahead changed the real env"
        assert np.array_equal(chunk[0], dem.act()), f"{suite_name}/{task}: the fork's first action is not the demonstrator's"
        for ep in episodes:
            closed = run_episode(suite, env, task, ep, "demonstrator", 16, 8)
            chunks = run_episode(suite, env, task, ep, "chunks", 16, 8)
            assert chunks["fork_gap"] == "0", (suite_name, task, chunks)
            assert (chunks["steps"], chunks["outcome"]) == (closed["steps"], closed["outcome"]), (closed, chunks)
            assert chunks["plans"] >= closed["steps"] // 8
        env.close()


def test_the_fork_is_exact_on_pointmass_and_metaworld():
    _check_fork_is_exact("pointmass-goal", ["top-left", "bottom-right"], episodes=(0, 1))
    # metaworld's envs pickle by constructor (EzPickle): a plain deepcopy would rebuild them, so this
    # fails unless the fork copies them field by field
    _check_fork_is_exact("metaworld-goal", ["reach", "button-press-topdown"])


def test_the_fork_is_exact_on_robosuite():
    pytest.importorskip("robosuite")
    _check_fork_is_exact("robosuite-pick4", ["bread"], steps_before=20)
    # the two-arm envs hold a module object (a fork shares modules; deepcopy refused them before)
    _check_fork_is_exact("robosuite-bimanual", ["lift", "peg-in-hole"], steps_before=20)


def test_an_env_that_cannot_be_copied_is_a_one_line_error():
    """Whatever the copy meets that it cannot copy (here a lock), the chunks row fails with one line
    that names the env and the way out, never a traceback."""
    import threading

    from harness.base_errors import USER_ERRORS
    from harness.stages.ceiling import ForkError

    suite = make_suite("pointmass-goal")
    env = suite.make_env("top-left")
    env.reset(seed=3, options={"init_index": 0})
    env.lock = threading.Lock()
    with pytest.raises(ForkError, match=r"cannot fork the PointmassEnv env \(TypeError: .*lock.*run --modes demonstrator") as e:
        demonstrator_chunk(env, suite.demonstrator(env, "top-left", 3), 16)
    assert "\n" not in str(e.value) and issubclass(ForkError, USER_ERRORS)


def test_the_fork_is_exact_on_libero():
    pytest.importorskip("libero")
    # the bowl's script tracks the bowl through lambdas over the env: a fork that shared those closures
    # read the original env and was off by up to 0.11 per action (the drawer's script has none)
    _check_fork_is_exact("libero-goal", ["put_the_bowl_on_the_stove"], steps_before=20)


def test_a_fork_deep_copies_what_is_not_mujoco():
    """The copy has its own python state: stepping it moves its counters, not the original's."""
    suite = make_suite("pointmass-goal")
    env = suite.make_env("top-left")
    env.reset(seed=3, options={"init_index": 0})
    dem = suite.demonstrator(env, "top-left", 3)
    rng_before = dem.rng.bit_generator.state
    with Fork(env, dem) as (e2, d2):
        assert e2 is not env and d2.env is e2 and d2.rng is not dem.rng
        e2.step(d2.act())
        assert not np.array_equal(e2.pos, env.pos)
    assert dem.rng.bit_generator.state == rng_before


def _cli(*args, results: Path) -> subprocess.CompletedProcess:
    cli = Path(sys.executable).with_name("harness")
    return subprocess.run([str(cli), "ceiling", "--results", str(results), "--quiet", *args],
                          capture_output=True, text=True, env=os.environ | {"MUJOCO_GL": "egl"}, timeout=900)


def test_the_ceiling_cli_on_pointmass_with_the_tokenizer_row(tmp_path, tiny_run, results_root):
    """Through the CLI, with the tiny policy's tokenizer (K = 32; found in a copy of its results root,
    so nothing trains)."""
    import shutil

    from tests.conftest import TINY

    root = tmp_path / "root"
    shutil.copytree(results_root, root, ignore=shutil.ignore_patterns("runs"))
    tmp_path = root
    sets = [x for s in TINY for x in ("--set", s)]
    p = _cli("--suite", "pointmass-goal", "--episodes", "2", "--workers", "1", *sets, results=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "demonstrator, closed loop | 100.0" in p.stdout
    assert "demonstrator chunks (H = 16, n_exec = 8) | 100.0" in p.stdout
    assert "through the tokenizer (K = 32)" in p.stdout and "fork is not exact" not in p.stdout
    (path,) = tmp_path.glob("ceilings/pointmass-goal/*/episodes.csv")
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 3 * 4 * 2 and {r["mode"] for r in rows} == {"demonstrator", "chunks", "tokens"}
    by = {(r["mode"], r["task"], r["episode"]): r for r in rows}
    for (mode, task, ep), r in by.items():
        if mode == "chunks":
            assert r["steps"] == by["demonstrator", task, ep]["steps"]
    # the tokenizer changes the chunks (its reconstruction is not exact), so the tokens row's episodes
    # differ from the closed loop's somewhere, while a K = 32 tokenizer still reaches the corners
    assert any(by["tokens", t, e]["steps"] != by["demonstrator", t, e]["steps"] for _, t, e in by if _ == "tokens")
    assert sum(int(r["success"]) for r in rows if r["mode"] == "tokens") >= 6  # of 8
    # a rerun runs nothing (every row is stored) and prints the same table
    again = _cli("--suite", "pointmass-goal", "--episodes", "2", *sets, results=tmp_path)
    assert again.returncode == 0 and again.stdout.splitlines()[:5] == p.stdout.splitlines()[:5]
    assert len(list(csv.DictReader(path.open()))) == len(rows)
    bad = _cli("--suite", "pointmass-goal", "--modes", "chunks,oracle", results=tmp_path)
    assert bad.returncode != 0 and "unknown mode 'oracle'" in bad.stderr and "Traceback" not in bad.stderr


class _StopsAfter:
    """pointmass's demonstrator, finished (None) after ``n`` actions."""

    def __init__(self, inner, n):
        self.inner, self.n = inner, n

    def act(self):
        self.n -= 1
        return None if self.n < 0 else self.inner.act()


def test_an_episode_ends_where_the_demonstrator_finishes_in_every_mode():
    """A demonstrator that finishes in the middle of a chunk ends the episode there, in the chunks row
    as in the closed loop (the padded rest of the chunk does not run)."""
    suite = make_suite("pointmass-goal")

    class Stopping(type(suite)):
        def demonstrator(self, env, task_id, env_seed):
            return _StopsAfter(super().demonstrator(env, task_id, env_seed), 5)

    s = Stopping()
    env = s.make_env("top-left")
    for mode in ("demonstrator", "chunks"):
        row = run_episode(s, env, "top-left", 0, mode, 16, 8)
        assert row["steps"] == 5 and row["outcome"] == "timeout", (mode, row)
