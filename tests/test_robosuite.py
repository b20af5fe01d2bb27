"""robosuite suites (docs/suites-robosuite.md): cheap construction, the env contract, the demonstrators,
the outcome classifier on constructed states, and episodes that are bit-identical across processes.

The tests that need a simulator skip cleanly when robosuite is not installed; one env per task is built
once per test module (building one costs seconds)."""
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

from harness.protocol.registry import make_suite
from suites.base import EpisodeSummary
from suites.robosuite_suites import (
    PICK4_OBJECTS,
    RobosuiteBimanual,
    RobosuitePick4,
    expert_rollout,
)

ROOT = Path(__file__).resolve().parents[1]
PICK4, BIMANUAL = RobosuitePick4(), RobosuiteBimanual()
# the demonstrators' fixed starts (evaluation episode indices) checked below
DEMO_EPISODES = (0, 1)


def _h(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


# ---- no simulator needed -------------------------------------------------------------------------------
def test_construction_imports_nothing_heavy():
    code = ("import sys; from harness.protocol.registry import make_suite; s = [make_suite(n) for n in "
            "('robosuite-pick4', 'robosuite-bimanual')]; [x.task_ids for x in s]; [x.describe() for x in s]; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('robosuite', 'mujoco', 'torch')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_task_tables():
    assert make_suite("robosuite-pick4").task_ids == ("can", "milk", "bread", "cereal")
    assert PICK4.obs_dim == 18 + 5 + 4 * 12 and PICK4.action_dim == 7 and PICK4.control_dt == 0.05  # + velocities, relative
    assert {t.group for t in PICK4.tasks} == {"bin1"}  # one workspace, one start distribution
    assert PICK4.task("can").instruction == "pick up the can and place it in its bin"
    assert make_suite("robosuite-bimanual").task_ids == ("lift", "handover", "peg-in-hole")
    assert BIMANUAL.obs_dim == 2 * 18 + 2 * 9 and BIMANUAL.action_dim == 14
    assert PICK4.extra == BIMANUAL.extra == "robosuite"
    with pytest.raises(ValueError):
        PICK4.make_env("banana")


def test_pick4_starts_are_shared_by_the_tasks_and_disjoint_from_the_demos():
    starts = {t: [PICK4.eval_init(t, i) for i in range(5)] for t in PICK4.task_ids}
    assert all(v == starts["can"] for v in starts.values())  # paired: episode i starts alike for every task
    demos = {PICK4.demo_init(t, i, 0)[0] for t in PICK4.task_ids for i in range(50)}
    assert len(demos) == 50 and not demos & {s for s, _ in starts["can"]}


def test_pick4_names_the_task_of_each_object_slot_in_the_observation_order():
    """The state's object slots follow robosuite's object order (PICK4_OBJECTS: milk, bread, cereal, can), not
    the task order (can, milk, bread, cereal); ``slot_tasks`` says which task's object is in each slot. A
    probe that assumed the task order read the can's slot as the milk's (experiments/first_turn_probe.py's
    ``selected`` model, fixed). Fails if the slots and their names part."""
    assert PICK4.slot_tasks == tuple(n.lower() for n in PICK4_OBJECTS) == ("milk", "bread", "cereal", "can")
    assert sorted(PICK4.slot_tasks) == sorted(PICK4.task_ids) and PICK4.slot_tasks != tuple(PICK4.task_ids)


def test_outcome_rules():
    o = PICK4.outcome
    assert o("can", EpisodeSummary(success=True, achieved={"can"})) == "success"
    assert o("can", EpisodeSummary(achieved={"milk"})) == "wrong_task"
    assert o("can", EpisodeSummary(grasped={"milk"})) == "wrong_task"
    assert o("can", EpisodeSummary(grasped={"milk", "can"}, engaged=True)) == "missed_grasp"
    assert o("can", EpisodeSummary(engaged=True)) == "missed_grasp"
    assert o("can", EpisodeSummary()) == "timeout"
    assert o("can", EpisodeSummary(sim_error=True, success=True)) == "sim_error"


def test_the_grasp_turn_goes_one_way_from_the_start_pose_and_keeps_the_wrist_in_its_window():
    """Version 7 (issue 21; the probe numbered 6): of the two symmetric grasps (offset modulo π), the demonstrator turns onto the
    one that leaves the wrist in (WRIST_TOP - π, WRIST_TOP]. From the start pose's wrist (0.77 rad) every
    offset gives a turn in [-0.13, π - 0.13), so the first yaw command is never a clear -1: version 3's
    nearer grasp (a turn in [-π/2, π/2)) flipped it from +1 to -1 as the object's yaw crossed a boundary,
    which no policy learnt at the first step. Fails if the turn is the nearer one again, if it is not the
    offset modulo π, or if a retry could drive the wrist past its limit (±2.90 rad)."""
    from suites.robosuite_pick4_expert import ROT_GAIN, WRIST_TOP, grasp_turn

    offsets = np.linspace(-2 * np.pi, 2 * np.pi, 2001)
    for wrist in (0.77, 0.0, -1.5, -2.4, 0.9, 2.0):
        turns = np.array([grasp_turn(o, wrist) for o in offsets])
        assert np.allclose(np.cos(2 * (turns - offsets)), 1.0, atol=1e-9)  # a grasp of the two: offset mod π
        after = wrist - turns
        assert np.all(after <= WRIST_TOP + 1e-9) and np.all(after > WRIST_TOP - np.pi - 1e-9)
        assert np.all(np.abs(after) < 2.90)  # inside Panda joint 7's range
    start = np.array([grasp_turn(o, 0.77) for o in offsets])
    assert start.min() >= 0.77 - WRIST_TOP - 1e-9 and start.max() < np.pi
    assert np.clip(ROT_GAIN * start, -1, 1).min() > -0.3  # the first command: +1 or small, never a clear -1


def test_missing_robosuite_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "robosuite", None)  # import robosuite -> ImportError
    with pytest.raises(ImportError) as exc:
        PICK4.make_env("can")
    msg = str(exc.value)
    assert "\n" not in msg and "pip install" in msg and ".[robosuite]" in msg


def test_the_shared_demo_loop_counts_attempts_and_names_the_fix():
    """suites.base.scripted_demos, with a fake demonstrator that succeeds on every third start."""
    from suites.base import Episode, max_demo_attempts, scripted_demos

    class Env:
        def close(self):
            pass

    class Fake(RobosuitePick4):
        def make_env(self, task_id, cameras=(), image_size=64):
            return Env()

    suite = Fake()
    tried = []

    def attempt(env, tid, s, k):
        tried.append((tid, k))
        ok = k % 3 == 2 or tid == "can"
        return Episode(tid, np.zeros((2, suite.obs_dim), np.float32), np.zeros((2, 7), np.float32)) if ok else None

    eps = scripted_demos(suite, 4, 0, attempt, progress=False, tasks=("can", "milk"))
    assert [e.task_id for e in eps] == ["can"] * 4 + ["milk"] * 4
    assert suite.demo_attempts == {"can": 4, "milk": 12}
    assert [k for t, k in tried if t == "milk"] == list(range(12))  # every start in order, failures skipped

    def never(env, tid, s, k):
        return None

    with pytest.raises(RuntimeError) as exc:
        scripted_demos(suite, 3, 0, never, progress=False, tasks=("bread",))
    msg = str(exc.value)
    assert "\n" not in msg and "'bread'" in msg and f"in {max_demo_attempts(3)} attempts" in msg
    assert "data.n_demos" in msg and "data.demos" in msg


# ---- with robosuite ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def envs():
    pytest.importorskip("robosuite")
    cache: dict = {}
    yield cache
    for env in cache.values():
        env.close()


def _env(cache, suite, task_id):
    if (suite.name, task_id) not in cache:
        cache[(suite.name, task_id)] = suite.make_env(task_id)
    return cache[(suite.name, task_id)]


def test_pick4_env_contract(envs):
    env = _env(envs, PICK4, "can")
    obs, info = env.reset(seed=123, options={"init_index": 4})
    assert obs.shape == (PICK4.obs_dim,) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert info["success"] is False and info["achieved"] == () and info["grasped"] == ()
    assert info["engaged"] is False and len(info["ee_pos"]) == 3 and info["qpos"].shape == (7,)
    # the blocks obs.drop may remove are where this test finds them (the velocities below)
    blocks = {name: slice(o, o + k) for name, o, k in PICK4.state_blocks}
    assert blocks == {"arm_joints": slice(11, 18), "site_velocity": slice(18, 21), "finger_velocity": slice(21, 23)}
    assert np.allclose(obs[blocks["arm_joints"]], info["qpos"], atol=1e-6)
    objects = obs[23:].reshape(4, 12)
    assert np.all(np.abs(objects[:, 0:2] - np.array([0.1, -0.25])) < 0.2)  # all four start in bin 1
    assert np.allclose(objects[:, 9:12], objects[:, 0:3] - obs[0:3], atol=1e-6)  # relative to the grip site
    z0 = obs[2]
    for _ in range(6):
        prev = obs
        obs, r, term, trunc, info = env.step(np.array([0, 0, 1.0, 0, 0, 0, -1]))
    assert obs[2] > z0 + 0.04 and isinstance(r, float) and not (term or trunc)
    # the grip site's velocity (obs 18:21, m/s) is the position's rate of change: rising, about the
    # step's displacement over the 0.05 s step
    v, dz = obs[18:21], (obs[2] - prev[2]) / PICK4.control_dt
    assert v[2] > 0.1 and abs(v[2] - dz) < 0.3 * abs(dz) and np.all(np.abs(v[:2]) < 0.3 * v[2]), (v, dz)
    for _ in range(4):  # closing on nothing: the finger joints (obs 9:11) move together, at obs 21:23's speed
        prev = obs
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    assert obs[21] < -0.01 < 0.01 < obs[22], obs[21:23]
    assert np.allclose(obs[21:23], (obs[9:11] - prev[9:11]) / PICK4.control_dt, atol=0.02), (obs[9:11], obs[21:23])
    with pytest.raises(ValueError):
        env.step(np.zeros(6))
    with pytest.raises(ValueError):
        env.step(np.full(7, np.nan))


def _place(env, name: str, xyz) -> None:
    raw = env.raw
    raw.sim.data.set_joint_qpos(env.objects[name].joints[0], np.concatenate([xyz, [1.0, 0, 0, 0]]))
    raw.sim.forward()


def test_outcome_classifier_on_constructed_states(envs):
    env = _env(envs, PICK4, "can")
    s, k = PICK4.eval_init("can", 0)
    env.reset(seed=s, options={"init_index": k})
    bins = env.raw.target_bin_placements
    # the target in its own bin (the gripper far away): success, achieved
    _place(env, "Can", bins[PICK4_OBJECTS.index("Can")] + np.array([0, 0, 0.05]))
    info = env.task_info()
    assert info["success"] and info["achieved"] == ("can",)
    # the target in another object's bin: not placed
    _place(env, "Can", bins[PICK4_OBJECTS.index("Milk")] + np.array([0, 0, 0.05]))
    assert not env.task_info()["success"]
    # another object in its bin: achieved by the sibling task, which is the wrong task for "can"
    env.reset(seed=s, options={"init_index": k})
    _place(env, "Milk", bins[PICK4_OBJECTS.index("Milk")] + np.array([0, 0, 0.05]))
    info = env.task_info()
    assert not info["success"] and info["achieved"] == ("milk",)
    assert PICK4.outcome("can", EpisodeSummary(achieved=set(info["achieved"]))) == "wrong_task"


def _grasp_then_drop(env, task_id: str, seed: int) -> EpisodeSummary:
    """The demonstrator until it has lifted its object, then the gripper opens over bin 1."""
    env.reset(seed=seed, options={"init_index": 0})
    summary = EpisodeSummary()
    lifted = None
    for t in range(200):
        a = env.expert_action()
        if lifted is not None:
            a = np.array([0, 0, 0, 0, 0, 0, -1.0], dtype=np.float32)
        _, _, _, _, info = env.step(a)
        summary.steps += 1
        summary.add(info)
        if lifted is None and env._expert.phase == "carry":
            lifted = t
        if lifted is not None and t > lifted + 30:
            break
    assert lifted is not None, "the demonstrator never lifted its object"
    return summary


def test_grasped_and_dropped_is_a_missed_grasp_and_a_wrong_object_is_the_wrong_task(envs):
    s, _ = PICK4.eval_init("can", 0)
    summary = _grasp_then_drop(_env(envs, PICK4, "can"), "can", s)
    assert summary.grasped == {"can"} and summary.engaged and not summary.success
    assert PICK4.outcome("can", summary) == "missed_grasp"
    # the milk's demonstrator, run in the "can" task's env: it grasps the wrong object
    env = _env(envs, PICK4, "can")
    env.reset(seed=s, options={"init_index": 0})
    from suites.robosuite_pick4_expert import PickPlaceExpert

    expert, summary = PickPlaceExpert(env.raw, "Milk"), EpisodeSummary()
    for _ in range(PICK4.max_steps):
        _, _, _, _, info = env.step(expert.act())
        summary.add(info)
        if expert.finished:
            break
    assert "milk" in summary.grasped and not summary.success
    assert PICK4.outcome("can", summary) == "wrong_task"


@pytest.mark.parametrize("task_id", PICK4.task_ids)
def test_pick4_demonstrator_succeeds_on_a_fixed_start(envs, task_id):
    s, k = PICK4.eval_init(task_id, DEMO_EPISODES[0])
    ep = expert_rollout(_env(envs, PICK4, task_id), s, k, PICK4.max_steps)
    assert ep["success_step"] is not None and PICK4.outcome(task_id, ep["summary"]) == "success"


@pytest.mark.slow
@pytest.mark.parametrize("task_id", PICK4.task_ids)
def test_pick4_demonstrator_succeeds_on_two_fixed_starts(envs, task_id):
    for i in DEMO_EPISODES:
        s, k = PICK4.eval_init(task_id, i)
        assert expert_rollout(_env(envs, PICK4, task_id), s, k, PICK4.max_steps)["success_step"] is not None


_CHILD = """
import json, os, sys, hashlib, numpy as np
os.environ.setdefault("MUJOCO_GL", "egl")
from harness.protocol.registry import make_suite
h = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]
s = make_suite(sys.argv[1]); t = sys.argv[2]; env = s.make_env(t)
seed, k = s.eval_init(t, 2)
obs, _ = env.reset(seed=seed, options={"init_index": k})
seq = [obs]
for _ in range(40):
    obs, _, _, _, info = env.step(env.expert_action()); seq.append(obs)
print(json.dumps({"obs": h(np.stack(seq)), "sim": h(env.sim_state()), "engaged": bool(info["engaged"])}))
"""


@pytest.mark.parametrize("suite,task_id", [(PICK4, "milk"), (BIMANUAL, "lift")], ids=lambda x: getattr(x, "name", x))
def test_same_seed_same_episode_in_one_and_in_two_processes(envs, suite, task_id):
    env = _env(envs, suite, task_id)

    def episode():
        seed, k = suite.eval_init(task_id, 2)
        obs, _ = env.reset(seed=seed, options={"init_index": k})
        seq = [obs]
        for _ in range(40):
            obs, _, _, _, info = env.step(env.expert_action())
            seq.append(obs)
        return {"obs": _h(np.stack(seq)), "sim": _h(env.sim_state()), "engaged": bool(info["engaged"])}

    first = episode()
    env.reset(seed=99, options={"init_index": 9})  # another episode in between must not leak into the next
    for _ in range(10):
        env.step(np.ones(suite.action_dim))
    assert episode() == first
    out = subprocess.run([sys.executable, "-c", _CHILD, suite.name, task_id], check=True, cwd=ROOT,
                         capture_output=True, text=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == first


def test_bimanual_env_contract(envs):
    for tid in BIMANUAL.task_ids:
        env = _env(envs, BIMANUAL, tid)
        obs, info = env.reset(seed=7, options={"init_index": 0})
        assert obs.shape == (BIMANUAL.obs_dim,) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert info["success"] is False and info["engaged"] is False and info["qpos"].shape == (14,)
        assert np.any(obs[36:39] != 0)  # the first object's pose is in the state
        obs2, *_ = env.step(np.zeros(14))
        assert np.all(np.isfinite(obs2))
    peg = _env(envs, BIMANUAL, "peg-in-hole")
    assert not peg.has_grippers  # 12-d in robosuite: the two grip entries are dropped
    a = np.arange(14, dtype=np.float64)
    assert list(peg.raw_action(a)) == [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]


@pytest.mark.parametrize("task_id", BIMANUAL.task_ids)
def test_bimanual_demonstrator_succeeds_on_a_fixed_start(envs, task_id):
    s, k = BIMANUAL.eval_init(task_id, DEMO_EPISODES[0])
    ep = expert_rollout(_env(envs, BIMANUAL, task_id), s, k, BIMANUAL.max_steps)
    assert ep["success_step"] is not None and BIMANUAL.outcome(task_id, ep["summary"]) == "success"
    assert ep["summary"].engaged


@pytest.mark.slow
@pytest.mark.parametrize("task_id", BIMANUAL.task_ids)
def test_bimanual_demonstrator_succeeds_on_two_fixed_starts(envs, task_id):
    for i in DEMO_EPISODES:
        s, k = BIMANUAL.eval_init(task_id, i)
        assert expert_rollout(_env(envs, BIMANUAL, task_id), s, k, BIMANUAL.max_steps)["success_step"] is not None


def test_bimanual_handover_start_does_not_depend_on_earlier_episodes(envs):
    """Regression: the hammer draws its head flip from its own rng; reseeding must reach it."""
    env = _env(envs, BIMANUAL, "handover")
    first, _ = env.reset(seed=103, options={})
    for s in (104, 105, 106):
        env.reset(seed=s, options={})
    again, _ = env.reset(seed=103, options={})
    np.testing.assert_array_equal(first, again)


def test_one_camera_on_request(envs):
    env = PICK4.make_env("can", cameras=("agentview",), image_size=64)
    try:
        obs, _ = env.reset(seed=5, options={"init_index": 0})
        assert set(obs) == {"state", "agentview"} and obs["state"].shape == (PICK4.obs_dim,)
        img = obs["agentview"]
        assert img.shape == (64, 64, 3) and img.dtype == np.uint8 and img.std() > 10
        plain, _ = _env(envs, PICK4, "can").reset(seed=5, options={"init_index": 0})
        np.testing.assert_array_equal(obs["state"], plain)  # rendering changes no state
        with pytest.raises(ValueError):
            env.render(64, "no-such-camera")
    finally:
        env.close()
    with pytest.raises(ValueError, match="no camera"):
        PICK4.make_camera_env("can", ("no-such-camera",))


def test_a_peg_at_the_hole_but_not_inserted_is_no_success(envs):
    """The bimanual negative: the peg-in-hole expert brings the peg's tip within 5 cm of the hole (the
    target engaged) some steps before robosuite's insertion check holds; at those steps the env reports
    no success, and an episode cut there is 'missed_grasp' (engaged, not achieved), not a success."""
    from suites.base import EpisodeSummary

    env = _env(envs, BIMANUAL, "peg-in-hole")
    s, k = BIMANUAL.eval_init("peg-in-hole", DEMO_EPISODES[0])
    env.reset(seed=s, options={"init_index": k})
    summary, near_not_in, success_at = EpisodeSummary(), [], None
    for t in range(BIMANUAL.max_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["success"]:
            success_at = t
            break
        summary.add(info)
        if info["engaged"]:
            near_not_in.append(t)
            assert not env.raw._check_success()
    assert near_not_in and success_at is not None and near_not_in[0] < success_at
    summary.steps = len(near_not_in)
    assert summary.engaged and not summary.success
    assert BIMANUAL.outcome("peg-in-hole", summary) == "missed_grasp"


def test_a_state_policy_is_recorded_with_frames_and_the_same_row():
    """Regression: `harness eval --video 1` of a state policy on robosuite-pick4 raised "this env was made
    without cameras" (robosuite's envs render only when made with a camera). A recording now makes its
    envs with the suite's first camera; the policy still sees the state alone, and the row is the one
    the evaluation without a recorder wrote."""
    import copy
    from types import SimpleNamespace

    from harness.stages import evaluator
    from harness.stages.record import Recorder

    pytest.importorskip("robosuite")

    seen = []

    class StatePolicy:  # holds still, opens the gripper; records what it was given
        method = SimpleNamespace(spec=SimpleNamespace(cameras=(), image_size=64), reset=lambda: None)
        cfg = SimpleNamespace(method="stub")

        def act(self, batch, tasks, guidance, gens, trace=False):
            seen.append(batch)
            chunks = np.tile(np.array([0, 0, 0, 0, 0, 0, -1.0], np.float32), (len(tasks), 16, 1))
            return (chunks, {}) if trace else chunks

    short = copy.copy(PICK4)
    short.max_steps = 12
    evaluator._W.update(policy=StatePolicy(), suite=short, envs={},
                        guidance=SimpleNamespace(cfg_weight=1.0, critic_lambda=0.0))
    try:
        (plain,) = evaluator.run_group([("can", 0)], 8, 0.0, 0, {}, None)
        rec = Recorder(None, True, "can", 0, "stub")
        (recorded,) = evaluator.run_group([("can", 0)], 8, 0.0, 0, {}, [rec])
    finally:
        for env in evaluator._W.pop("envs", {}).values():
            env.close()
        evaluator._W.clear()
    timing = ("policy_ms", "wall_s")
    assert {k: v for k, v in recorded.items() if k not in timing} == {k: v for k, v in plain.items() if k not in timing}
    assert len(rec.frames) == 13 and rec.frames[0].shape == (evaluator.RECORD_IMAGE_SIZE,) * 2 + (3,)
    assert all(isinstance(b, np.ndarray) and b.shape == (1, PICK4.obs_dim) for b in seen)  # the state only


def test_dart_rollout_perturbs_the_states_and_records_the_demonstrators_action(envs):
    """data.demo_noise on robosuite (``expert_rollout(noise=...)``): the same start gives the same first
    action, later states differ from the noise-free rollout, and replaying the recorded actions open loop
    does not reach the recorded states (they are the demonstrator's, not the perturbed ones that ran).
    Fails if the noise never reaches the env or if the perturbed action is what the demo records."""
    env = _env(envs, PICK4, "can")
    clean = expert_rollout(env, 7, 0, 30)
    noisy = expert_rollout(env, 7, 0, 30, noise=0.3, noise_dims=PICK4.demo_noise_dims)
    assert np.array_equal(clean["actions"][0], noisy["actions"][0])
    assert not np.allclose(clean["obs"][10:30], noisy["obs"][10:30])
    assert np.all(np.abs(noisy["actions"]) <= 1.0)
    # the recorded actions are not the executed ones: replaying them open loop does not give the recorded states
    env.reset(seed=7, options={"init_index": 0})
    for a in noisy["actions"][:10]:
        obs, *_ = env.step(a)
    assert not np.allclose(obs, noisy["obs"][10])
