"""Metaworld suites: env contract, forced identical starts, demos, 1-NN ambiguity (docs/suites-metaworld.md)."""
from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("metaworld")

from suites.base import EpisodeSummary  # noqa: E402
from suites.metaworld import (  # noqa: E402
    DEMO_TAIL_STEPS,
    GOAL_GROUPS,
    MetaworldGoal,
    MetaworldMT10,
    _expert_rollout,
    cross_expert_outcomes,
    expert_success,
)

pytestmark = pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high")

MT10 = MetaworldMT10()
GOAL = MetaworldGoal()
ROOT = Path(__file__).resolve().parents[1]


def _reset(env, suite, task_id, i):
    seed, k = suite.eval_init(task_id, i)
    return env.reset(seed=seed, options={"init_index": k})


def test_construction_does_not_import_metaworld():
    code = (
        "import sys; import suites.metaworld as m; s = [m.MetaworldMT10(), m.MetaworldGoal()]; "
        "[x.task_ids for x in s]; assert 'metaworld' not in sys.modules and 'mujoco' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_task_tables():
    assert len(MT10.tasks) == 10 and MT10.obs_dim == 39 and MT10.action_dim == 4
    assert MT10.max_steps <= 500 and GOAL.max_steps <= 500
    for suite in (MT10, GOAL):
        assert suite.extra == "metaworld"
        assert len(set(suite.task_ids)) == len(suite.tasks)
        assert len({t.instruction for t in suite.tasks}) == len(suite.tasks)
    assert {t.group for t in GOAL.tasks} == {g.name for g in GOAL_GROUPS}
    with pytest.raises((KeyError, ValueError)):  # whatever Suite.task raises for an unknown id
        MT10.make_env("no-such-task")


@pytest.mark.parametrize("suite", [MT10, GOAL], ids=lambda s: s.name)
def test_env_contract(suite):
    for tid in suite.task_ids:
        env = suite.make_env(tid)
        try:
            assert env.mw.dt == pytest.approx(suite.control_dt)
            obs, info = _reset(env, suite, tid, 0)
            assert obs.shape == (suite.obs_dim,) and obs.dtype == np.float32
            assert info["success"] is False and info["achieved"] == () and info["engaged"] is False
            again, _ = _reset(env, suite, tid, 0)
            np.testing.assert_array_equal(obs, again)  # same (seed, index) -> same start
            np.testing.assert_array_equal(obs[0:18], obs[18:36])  # previous-frame copy at reset
            other, _ = _reset(env, suite, tid, 1)
            if suite.task(tid).group != "plate-slide":  # plate starts are one fixed state (docs)
                assert np.abs(other - obs).max() > 1e-3
            for t in range(15):  # zero actions: nothing touched, nothing achieved
                obs, r, term, trunc, info = env.step(np.zeros(4, np.float32))
                assert obs.shape == (suite.obs_dim,) and obs.dtype == np.float32
                assert isinstance(r, float) and term is False and trunc is False
                assert info["success"] is False and info["achieved"] == ()
                assert info["engaged"] is False, (tid, t)
                assert len(info["ee_pos"]) == 3
            np.testing.assert_allclose(info["ee_pos"], env.full_obs[0:3])
            assert info["qpos"].shape == (7,)  # arm joints: the evaluator's jerk metric prefers them
            with pytest.raises(ValueError):
                env.step(np.zeros(3))
        finally:
            env.close()


def test_goal_groups_share_identical_policy_observations():
    for g in GOAL_GROUPS:
        tids = [t for t, _ in g.tasks]
        envs = [GOAL.make_env(t) for t in tids]
        try:
            for i in range(3):
                starts = {GOAL.eval_init(t, i) for t in tids}
                assert len(starts) == 1  # paired starts across the group
                obs = [_reset(e, GOAL, t, i)[0] for e, t in zip(envs, tids)]
                for o in obs[1:]:
                    np.testing.assert_array_equal(obs[0], o)
                if g.mask_goal:
                    assert np.all(obs[0][36:39] == 0)
                    assert np.abs(envs[0].full_obs[36:39] - envs[1].full_obs[36:39]).max() > 0.1
                else:
                    assert np.abs(obs[0][36:39]).max() > 0  # goal visible
            # masking/feature replacement holds in the previous-frame copy during the rollout too
            for e, t in zip(envs, tids):
                _reset(e, GOAL, t, 0)
                prev = None
                for _ in range(60):
                    o, *_ = e.step(e.expert_action())
                    if g.mask_goal:
                        assert np.all(o[36:39] == 0)
                    if prev is not None:
                        np.testing.assert_array_equal(o[18:36], prev[0:18])
                    prev = o
        finally:
            for e in envs:
                e.close()


def test_eval_and_demo_starts_are_disjoint():
    for suite in (MT10, GOAL):
        for tid in suite.task_ids:
            ev = {suite.eval_init(tid, i)[0] for i in range(20)}
            de = {suite.demo_init(tid, i, 0)[0] for i in range(20)}
            assert not ev & de


def _loo_1nn_accuracy(x: np.ndarray, y: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(np.mean(y[np.argmin(d, axis=1)] == y))


def test_goal_groups_are_ambiguous_by_1nn():
    """Leave-one-out 1-NN task classification on initial policy observations (10 eval starts per
    task) within each group is at or below chance (0.5). Starts are paired and observations exactly
    identical, so every point's nearest neighbour at distance 0 is its twin from the other task (or,
    for the single-state plate group, a tie broken toward the lower index): a classifier can do no
    better than chance. The bound 0.6 leaves room for tie-breaking; the same test on the full,
    unmasked state recovers the task where masking matters (plate, faucet), so it has power."""
    n = 10
    for g in GOAL_GROUPS:
        tids = [t for t, _ in g.tasks]
        xs, full, ys = [], [], []
        for label, t in enumerate(tids):
            env = GOAL.make_env(t)
            try:
                for i in range(n):
                    xs.append(_reset(env, GOAL, t, i)[0])
                    full.append(env.full_obs.copy())
                    ys.append(label)
            finally:
                env.close()
        x, f, y = np.array(xs), np.array(full), np.array(ys)
        acc = _loo_1nn_accuracy(x, y)
        assert acc <= 0.6, (g.name, acc)
        if g.mask_goal:
            assert _loo_1nn_accuracy(f, y) == 1.0, g.name


@pytest.mark.parametrize("suite", [MT10, GOAL], ids=lambda s: s.name)
def test_generate_demos_small(suite):
    eps = suite.generate_demos(2, seed=0, progress=False)
    assert [e.task_id for e in eps] == [t for t in suite.task_ids for _ in range(2)]
    by_task: dict[str, int] = {}
    for ep in eps:
        assert ep.obs.dtype == np.float32 and ep.actions.dtype == np.float32
        assert ep.obs.shape[1] == suite.obs_dim and ep.actions.shape[1] == suite.action_dim
        assert len(ep.obs) == len(ep.actions) <= suite.max_steps
        assert np.all(np.abs(ep.actions) <= 1.0)
        # replay the actions from the demo's start: same observations, success DEMO_TAIL_STEPS before the end
        env = suite.make_env(ep.task_id)
        try:
            idx = by_task.get(ep.task_id, 0)
            while True:  # failed attempts are skipped, so find the start whose observation matches
                seed, k = suite.demo_init(ep.task_id, idx, 0)
                obs, _ = env.reset(seed=seed, options={"init_index": k})
                idx += 1
                if np.array_equal(obs, ep.obs[0]):
                    break
                assert idx < 50
            by_task[ep.task_id] = idx
            first = None
            for t, a in enumerate(ep.actions):
                np.testing.assert_array_equal(obs, ep.obs[t])
                obs, _, _, _, info = env.step(a)
                if info["success"] and first is None:
                    first = t + 1
            assert first is not None and first == len(ep.actions) - DEMO_TAIL_STEPS, ep.task_id
        finally:
            env.close()


def test_demos_are_deterministic():
    a = GOAL.generate_demos(1, seed=3, progress=False)
    b = GOAL.generate_demos(1, seed=3, progress=False)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.actions, y.actions)


def test_expert_success_and_wrong_task():
    res = expert_success(GOAL, 2)
    assert set(res) == set(GOAL.task_ids) and all(v == 1.0 for v in res.values()), res
    cross = cross_expert_outcomes(GOAL, 1)
    # the wrong instruction's behaviour completes the sibling task (different criteria) ...
    for pair in [("pick-place", "reach"), ("plate-slide", "plate-slide-side"),
                 ("plate-slide-side", "plate-slide"), ("faucet-open", "faucet-close"),
                 ("faucet-close", "faucet-open")]:
        assert cross[pair] == {"wrong_task": 1}, (pair, cross[pair])
    # ... except where one criterion implies the other (docs: reach <= pick-place, button == button)
    assert cross[("reach", "pick-place")] == {"success": 1}


def test_outcome_classes():
    assert GOAL.outcome("pick-place", EpisodeSummary(achieved={"reach"})) == "wrong_task"
    # regression: the instructed target was engaged (puck moved), then the sibling's check held:
    # a failed pick-place, not a wrong task
    assert GOAL.outcome("pick-place", EpisodeSummary(achieved={"reach"}, engaged=True)) == "failed"
    assert GOAL.outcome("faucet-open", EpisodeSummary(engaged=True)) == "failed"
    assert GOAL.outcome("faucet-open", EpisodeSummary()) == "timeout"
    assert GOAL.outcome("faucet-open", EpisodeSummary(success=True, achieved={"faucet-open"})) == "success"


def _drive_hand(env, target, steps=60):
    """Move the gripper to ``target`` with a proportional controller (gripper open); returns the infos."""
    infos = []
    for _ in range(steps):
        a = np.zeros(4, dtype=np.float32)
        a[:3] = np.clip(10 * (np.asarray(target) - env.mw.tcp_center), -1, 1)
        a[3] = -1.0
        infos.append(env.step(a)[4])
    return infos


def _summary(infos) -> EpisodeSummary:
    s = EpisodeSummary()
    for info in infos:
        s.achieved.update(info["achieved"])
        s.engaged |= bool(info["engaged"])
        s.success |= bool(info["success"])
    return s


def test_dropped_puck_then_hand_at_the_goal_is_failed_not_wrong_task():
    """Constructed states in pick-place: the hand reaching the shared goal is the reach task's success.
    With the puck never touched that is a wrong task; after the puck was moved (grasped and dropped
    here: set 5 cm away) it is a failed pick-place."""
    env = GOAL.make_env("pick-place")
    try:
        for moved, want in ((False, "wrong_task"), (True, "failed")):
            _reset(env, GOAL, "pick-place", 0)
            goal = env._goals["reach"]
            infos = []
            if moved:
                env.mw._set_obj_xyz(env.mw.get_body_com("obj") + np.array([0.05, 0.0, 0.0]))
                infos.append(env.step(np.zeros(4, dtype=np.float32))[4])
            infos += _drive_hand(env, goal)
            s = _summary(infos)
            assert "reach" in s.achieved and not s.success
            assert GOAL.outcome("pick-place", s) == want, (moved, s)
    finally:
        env.close()


def test_plate_pushed_to_the_siblings_goal_is_wrong_task():
    """Constructed states in plate-slide: the plate set into plate-slide-side's goal region (moved, but
    away from the instructed goal) is a wrong task; set into its own goal region it is a success."""
    env = GOAL.make_env("plate-slide")
    try:
        for where, want in (("plate-slide-side", "wrong_task"), ("plate-slide", "success")):
            _reset(env, GOAL, "plate-slide", 0)
            start = env.mw.data.geom("puck").xpos.copy()
            offset = env._goals[where][:2] - start[:2] + env.mw.data.qpos[9:11]
            env.mw._set_obj_xyz(offset)
            s = _summary([env.step(np.zeros(4, dtype=np.float32))[4]])
            assert where in s.achieved
            assert GOAL.outcome("plate-slide", s) == want, (where, s)
    finally:
        env.close()


def test_demo_and_evaluation_starts_are_disjoint_as_states():
    """Regression: the plate tasks used one fixed start for every episode, so evaluation starts equalled
    demo starts. Every task's first evaluation starts now differ, as simulator states (the policy's
    observation and metaworld's qpos), from every demo start of the cpu preset's demo set."""
    n_demo, n_eval = 6, 3
    for task in GOAL.tasks:
        env = GOAL.make_env(task.id)
        try:
            def start(seed, k):
                obs, _ = env.reset(seed=seed, options={"init_index": k})
                return np.concatenate([obs, env.mw.data.qpos.copy()])

            demos = [start(*GOAL.demo_init(task.id, i, 0)) for i in range(n_demo)]
            evals = [start(*GOAL.eval_init(task.id, i)) for i in range(n_eval)]
        finally:
            env.close()
        for e in evals:
            assert min(np.abs(e - d).max() for d in demos) > 1e-6, task.id
        assert min(np.abs(a - b).max() for i, a in enumerate(evals) for b in evals[i + 1:]) > 1e-6, task.id


def test_mt10_expert_rollout_achieves_only_itself():
    env = MT10.make_env("drawer-open")
    try:
        seed, k = MT10.eval_init("drawer-open", 0)
        ep = _expert_rollout(env, seed, k, MT10.max_steps, tail=2)
        assert ep["success_step"] is not None and ep["achieved"] == {"drawer-open"} and ep["engaged"]
    finally:
        env.close()


@pytest.mark.slow
def test_mt10_expert_success_rates():
    warnings.filterwarnings("ignore")
    res = expert_success(MT10, 10)
    assert all(v >= 0.6 for v in res.values()), res


def test_harness_demos_prints_the_demonstrator_success_rate(tmp_path, capsys):
    """The attempts each task's expert needed are stored with the demo cache and printed by `harness
    demos`, on generation and again from the cache."""
    from harness.cli import main
    from harness.protocol.store import cache_dir
    from harness.stages.data import demo_cache_path, read_demo_attempts, read_demos

    args = ["demos", "--suite", "metaworld-goal", "--n", "1", "--results", str(tmp_path), "--quiet"]
    assert main(args) == 0
    first = capsys.readouterr().out
    suite = MetaworldGoal()
    path = demo_cache_path(cache_dir(tmp_path), suite, 1, 0)
    attempts = read_demo_attempts(path)
    assert set(attempts) == set(suite.task_ids) and all(n >= 1 for n in attempts.values())
    assert len(read_demos(path, suite, 1)) == len(suite.task_ids)  # the extra arrays do not disturb reading
    for tid, n in attempts.items():
        assert f"demonstrator 1/{n} = {100 / n:.0f} %" in next(l for l in first.splitlines() if tid + " " in l)
    assert main(args) == 0  # from the cache: the same lines
    assert capsys.readouterr().out.splitlines()[1:] == first.splitlines()[1:]
