"""LIBERO suites: cheap construction, init-state assignment, env contract per suite, determinism across
processes, wrong-task detection on constructed states (docs/suites-libero.md).

The tests that need a simulator skip cleanly when LIBERO is not installed; one env per task is built
once per test module and kept (LIBERO envs are never rebuilt after close in one process)."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from suites.base import EpisodeSummary
from suites.libero import (
    N_INIT_STATES,
    SETTLE_STEPS,
    SUITES,
    TASK_NAMES,
    LiberoGoal,
)

ROOT = Path(__file__).resolve().parents[1]
GOAL = LiberoGoal()
BOWL_STOVE, BOWL_PLATE = "put_the_bowl_on_the_stove", "put_the_bowl_on_the_plate"
EXPECTED = {"libero-goal": (10, 300, 1), "libero-90": (90, 400, 20), "libero-10": (10, 520, 9),
            "libero-spatial": (10, 280, 10), "libero-object": (10, 280, 10)}


def _h(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


# ---- no simulator needed -------------------------------------------------------------------------------
def test_construction_imports_nothing_heavy():
    code = ("import sys, suites.libero as L; s = [c() for c in L.SUITES]; [x.task_ids for x in s]; "
            "[x.protocol() for x in s]; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('libero', 'robosuite', 'mujoco', 'torch', 'bddl')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_task_tables():
    for cls in SUITES:
        s = cls()
        n, max_steps, scenes = EXPECTED[s.name]
        assert len(s.tasks) == n and len(set(s.task_ids)) == n and s.max_steps == max_steps
        assert len({t.group for t in s.tasks}) == scenes
        assert s.extra == "libero" and s.action_dim == 7 and s.obs_dim > 18
        assert s.task_ids == TASK_NAMES[s.benchmark]
        assert all(t.instruction and t.instruction == t.instruction.lower() for t in s.tasks)
    assert GOAL.task(BOWL_STOVE).instruction == "put the bowl on the stove"
    with pytest.raises(ValueError):
        GOAL.make_env("no-such-task")


def test_init_state_assignment_is_a_pure_function_of_the_episode():
    """Episode i of a task -> init state i mod 50, the same for 1 or 2 workers (any sharding and order),
    any episode count, and another process; demo starts never use an evaluation state."""
    for cls in SUITES:
        s = cls()
        for tid in s.task_ids[:2]:
            starts = [s.eval_init(tid, e) for e in range(120)]
            assert [k for _, k in starts] == [e % N_INIT_STATES for e in range(120)]
            assert starts[:20] == [s.eval_init(tid, e) for e in range(20)]  # episode count does not matter
            shards = {e: s.eval_init(tid, e) for w in (1, 0) for e in range(w, 120, 2)}  # 2 workers, reversed
            assert [shards[e] for e in range(120)] == starts
            assert len({seed for seed, _ in starts}) == 120
            assert all(s.demo_init(tid, i, 0)[1] == -1 for i in range(5))
    code = "import json, suites.libero as L; s = L.Libero90(); print(json.dumps([s.eval_init(t, e) for t in s.task_ids[:3] for e in range(60)]))"
    out = subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, capture_output=True, text=True).stdout
    s = SUITES[1]()
    assert json.loads(out) == [list(s.eval_init(t, e)) for t in s.task_ids[:3] for e in range(60)]


def test_outcomes():
    o = GOAL.outcome
    assert o(BOWL_STOVE, EpisodeSummary(success=True, achieved={BOWL_STOVE})) == "success"
    assert o(BOWL_STOVE, EpisodeSummary(achieved={BOWL_PLATE})) == "wrong_task"
    assert o(BOWL_STOVE, EpisodeSummary(achieved={BOWL_PLATE}, engaged=True)) == "missed_grasp"
    assert o(BOWL_STOVE, EpisodeSummary(engaged=True)) == "missed_grasp"
    assert o(BOWL_STOVE, EpisodeSummary()) == "timeout"
    assert o(BOWL_STOVE, EpisodeSummary(sim_error=True)) == "sim_error"


def test_missing_libero_is_a_one_line_error(monkeypatch):
    import suites.libero as L

    monkeypatch.setattr(L, "_find_dir", lambda module: None)
    with pytest.raises(ImportError) as exc:
        L.setup_libero()
    msg = str(exc.value)
    assert "\n" not in msg and "pip install" in msg and "rpent-libero" in msg


# ---- with LIBERO ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def libero():
    pytest.importorskip("libero")
    pytest.importorskip("robosuite")
    return {}  # task id -> env, kept for the module (never rebuilt)


def _env(cache, suite, task_id, cameras=("agentview", "wrist")):
    key = (suite.name, task_id)
    if key not in cache:
        cache[key] = suite.make_env(task_id, cameras=cameras)
    return cache[key]


@pytest.mark.parametrize("cls", SUITES, ids=lambda c: c.name)
def test_env_smoke(libero, cls):
    suite = cls()
    tid = suite.task_ids[0]
    env = _env(libero, suite, tid)
    seed, k = suite.eval_init(tid, 3)
    obs, info = env.reset(seed=seed, options={"init_index": k})
    assert env.init_index == 3 and set(obs) == {"state", "agentview", "wrist"}
    st = obs["state"]
    assert st.shape == (suite.obs_dim,) and st.dtype == np.float32 and np.all(np.isfinite(st))
    assert info["success"] is False and info["achieved"] == () and info["engaged"] is False
    assert len(info["ee_pos"]) == 3 and info["qpos"].shape == (7,)
    for cam in ("agentview", "wrist"):
        img = obs[cam]
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8
        assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # real content, not black
    first = obs["wrist"].copy()
    for _ in range(8):  # move the hand up: the wrist camera must see a different picture (not stale)
        obs, r, _, trunc, info = env.step(np.array([0, 0, 1.0, 0, 0, 0, -1]))
    assert obs["state"][2] > st[2] + 0.05
    assert np.abs(obs["wrist"].astype(int) - first).mean() > 2
    assert isinstance(r, float) and trunc is False and info["success"] is False
    with pytest.raises(ValueError):
        env.step(np.zeros(6))


def test_same_start_same_observation_in_one_process(libero):
    env = _env(libero, GOAL, BOWL_STOVE)
    seed, k = GOAL.eval_init(BOWL_STOVE, 0)
    a, _ = env.reset(seed=seed, options={"init_index": k})
    sim_a = env.sim_state()
    env.reset(seed=seed + 1, options={"init_index": 7})
    for _ in range(5):
        env.step(np.ones(7))
    b, _ = env.reset(seed=seed, options={"init_index": k})
    np.testing.assert_array_equal(a["state"], b["state"])
    np.testing.assert_array_equal(sim_a, env.sim_state())
    np.testing.assert_array_equal(a["agentview"], b["agentview"])
    c, _ = env.reset(seed=seed, options={"init_index": k + N_INIT_STATES})  # episode 50 -> state 0
    np.testing.assert_array_equal(a["state"], c["state"])


_CHILD = """
import json, os, sys, hashlib, numpy as np
os.environ.setdefault("MUJOCO_GL", "egl")
from suites.libero import LiberoGoal
h = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]
s = LiberoGoal(); t = sys.argv[1]; env = s.make_env(t)
seed, k = s.eval_init(t, 0)
obs, _ = env.reset(seed=seed, options={"init_index": k})
print(json.dumps({"state": h(obs), "sim": h(env.sim_state()), "agentview": h(env.render("agentview"))}))
"""


def test_same_start_same_observation_in_two_processes(libero):
    env = _env(libero, GOAL, BOWL_STOVE)
    seed, k = GOAL.eval_init(BOWL_STOVE, 0)
    obs, _ = env.reset(seed=seed, options={"init_index": k})
    here = {"state": _h(obs["state"]), "sim": _h(env.sim_state()), "agentview": _h(obs["agentview"])}
    out = subprocess.run([sys.executable, "-c", _CHILD, BOWL_STOVE], check=True, cwd=ROOT,
                         capture_output=True, text=True, env=os.environ | {"MUJOCO_GL": "egl"}).stdout
    assert json.loads(out.strip().splitlines()[-1]) == here


def test_wrong_task_on_constructed_states(libero):
    """The bowl set on the plate in 'put the bowl on the stove' -> the plate task is achieved, the
    instructed target never engaged -> wrong_task; then set on the stove -> success."""
    env = _env(libero, GOAL, BOWL_STOVE)
    seed, k = GOAL.eval_init(BOWL_STOVE, 0)
    env.reset(seed=seed, options={"init_index": k})
    raw = env.raw

    def put_bowl(xyz):
        joint = raw.objects_dict["akita_black_bowl_1"].joints[-1]
        raw.sim.data.set_joint_qpos(joint, np.concatenate([xyz, [1.0, 0, 0, 0]]))
        raw.sim.data.qvel[:] = 0
        raw.sim.forward()

    summary = EpisodeSummary()
    put_bowl(env._place("plate_1") + [0, 0, 0.03])
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
        summary.achieved.update(info["achieved"])
        summary.engaged |= info["engaged"]
        summary.success |= info["success"]
    assert info["achieved"] == (BOWL_PLATE,) and info["success"] is False
    assert env.goal_holds(BOWL_PLATE) and not env.libero.check_success()
    assert GOAL.outcome(BOWL_STOVE, summary) == "wrong_task"
    put_bowl(env._place("flat_stove_1_cook_region") + [0, 0, 0.03])
    for _ in range(20):
        _, _, term, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    assert info["success"] is True and term is True and BOWL_STOVE in info["achieved"]
    assert info["engaged"] is True


def test_settle_and_protocol(libero):
    env = _env(libero, GOAL, BOWL_STOVE)
    fp = GOAL.sim_fingerprint(env)
    assert fp["settle_steps"] == SETTLE_STEPS and fp["max_steps"] == 300
    assert fp["versions"]["mujoco"] and fp["versions"]["robosuite"] and len(fp["render_digest"]) == 16
    assert fp["render_digest"] == env.render_digest()  # stable within a process


# ---- scripted demonstrators ----------------------------------------------------------------------------
def test_uncovered_tasks_are_a_clear_error():
    from suites.libero_demos import NoDemonstrator

    with pytest.raises(NoDemonstrator, match="no scripted demonstrator"):
        GOAL.generate_demos(1, seed=0, progress=False)  # the drawer tasks have none; raised before any sim


@pytest.mark.slow
@pytest.mark.parametrize("task_id", ["put_the_bowl_on_the_stove", "put_the_bowl_on_the_plate",
                                     "put_the_bowl_on_top_of_the_cabinet",
                                     "put_the_wine_bottle_on_top_of_the_cabinet"])
def test_demonstrator_on_two_init_states(libero, task_id):
    from suites.libero_demos import COVERED, rollout

    assert task_id in COVERED["libero-goal"]
    env = _env(libero, GOAL, task_id, cameras=())
    for i in (0, 1):
        seed, k = GOAL.eval_init(task_id, i)
        ep = rollout(env, task_id, seed, k, GOAL.max_steps)
        assert ep["success_step"] is not None and ep["achieved"] == {task_id}, (task_id, i)
        assert ep["obs"].shape == (ep["steps"], GOAL.obs_dim) and ep["actions"].shape == (ep["steps"], 7)
