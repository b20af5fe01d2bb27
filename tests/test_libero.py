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
    Libero10,
    LiberoGoal,
    LiberoObject,
    LiberoSpatial,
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


def model_xml(env) -> str:
    """The MJCF of ``env``'s scene with its current values (the fixtures' poses), as LIBERO's HDF5 files
    store it. robosuite's ``sim.model.get_xml()`` is MuJoCo's mj_saveLastXML: the LAST XML parsed in the
    process, updated from the model it is given, which is another scene's once a second env was built
    (regression: the loaders test failed after a LIBERO-90 env was built in the same process). Parsing
    this env's XML again makes it the last one."""
    import mujoco

    mujoco.MjModel.from_xml_string(env.raw.model.get_xml())
    return env.raw.sim.model.get_xml()


def _env(cache, suite, task_id, cameras=("agentview", "wrist")):
    """The module's env of (suite, task, cameras), built once: a state-only env (cameras=()) and a camera env
    of one task are different envs (the state-only one has no renderer)."""
    key = (suite.name, task_id, tuple(cameras))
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
    (name, off, n), = suite.state_blocks  # obs.drop=arm_joints leaves out the arm's joint angles, these
    assert name == "arm_joints" and n == 7
    np.testing.assert_allclose(st[off:off + n], info["qpos"], atol=1e-5)
    # LIBERO's 8-d proprioception (obs.mode proprio / image+proprio): the eef site position and the finger
    # joints the state holds too, and the axis-angle of the eef body quaternion (robosuite's own observable)
    p = env.proprio()
    assert p.shape == (8,) and p.dtype == np.float32
    np.testing.assert_array_equal(p[:3], st[:3])
    np.testing.assert_array_equal(p[6:8], st[9:11])
    from robosuite.utils.transform_utils import quat2axisangle

    # within 1e-5: the hand points down, an axis-angle near pi (3.13 rad) whose direction amplifies the float
    # rounding of robosuite's cached quaternion (seen: 1.7e-6 on libero-goal)
    np.testing.assert_allclose(p[3:6], quat2axisangle(env.raw._observables["robot0_eef_quat"].obs.copy()), atol=1e-5)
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
s = LiberoGoal(); t = sys.argv[1]; env = s.make_env(t, cameras=("agentview",))
seed, k = s.eval_init(t, 0)
obs, _ = env.reset(seed=seed, options={"init_index": k})
print(json.dumps({"state": h(obs["state"]), "sim": h(env.sim_state()), "agentview": h(obs["agentview"])}))
"""


def test_same_start_same_observation_in_two_processes(libero):
    env = _env(libero, GOAL, BOWL_STOVE)
    seed, k = GOAL.eval_init(BOWL_STOVE, 0)
    obs, _ = env.reset(seed=seed, options={"init_index": k})
    here = {"state": _h(obs["state"]), "sim": _h(env.sim_state()), "agentview": _h(obs["agentview"])}
    out = subprocess.run([sys.executable, "-c", _CHILD, BOWL_STOVE], check=True, cwd=ROOT,
                         capture_output=True, text=True, env=os.environ | {"MUJOCO_GL": "egl"}).stdout
    assert json.loads(out.strip().splitlines()[-1]) == here


def test_a_state_only_env_has_no_renderer_and_runs_the_same_episode(libero):
    """Without cameras the env has no offscreen renderer (0.29 instead of 0.73 GB per env, so an evaluation
    worker's ten LIBERO-Goal envs fit in about 4 GB) and steps exactly as an env with cameras does; a
    render() makes the context on demand."""
    cam = _env(libero, GOAL, BOWL_STOVE)
    state = GOAL.make_env(BOWL_STOVE)
    assert state.raw.sim._render_context_offscreen is None and cam.raw.sim._render_context_offscreen is not None
    seed, k = GOAL.eval_init(BOWL_STOVE, 2)
    a, _ = cam.reset(seed=seed, options={"init_index": k})
    b, _ = state.reset(seed=seed, options={"init_index": k})
    act = np.random.default_rng(0).uniform(-0.5, 0.5, (30, 7))
    for u in act:
        a, *_ = cam.step(u)
        b, *_ = state.step(u)
    np.testing.assert_array_equal(a["state"], b)
    np.testing.assert_array_equal(cam.sim_state(), state.sim_state())
    assert state.raw.sim._render_context_offscreen is None  # stepping never rendered
    img = state.render("agentview")
    assert img.shape == (128, 128, 3) and img.std() > 10 and state.raw.sim._render_context_offscreen is not None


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


def test_a_sampled_start_moves_the_arm_as_libero_s_initial_states_do_and_nothing_else(libero, monkeypatch):
    """libero-goal v4: a demo start (init index -1) holds the arm's joints off the reset pose by the seeded
    N(0, ARM_START_NOISE²) each, the same for the same seed; the objects and fixtures are where the same
    seed put them without the noise (the global RNG LIBERO's samplers read is untouched), and a fixed
    initial state (an evaluation start) is exactly what it was. Fails if the noise is dropped, drawn from
    the global RNG (the objects move), or applied to the evaluation starts."""
    from suites.libero import ARM_START_NOISE

    assert GOAL.arm_start_noise == ARM_START_NOISE > 0 and GOAL.protocol()["arm_start_noise"] == ARM_START_NOISE
    env = _env(libero, GOAL, BOWL_STOVE, cameras=())
    reset_pose = np.asarray(env._arm.init_qpos)
    seed, k = GOAL.eval_init(BOWL_STOVE, 3)
    noisy = [env.reset(seed=s, options={"init_index": -1})[0] for s in (11, 12, 11)]
    eval_noisy = env.reset(seed=seed, options={"init_index": k})[0]
    np.testing.assert_array_equal(noisy[0], noisy[2])
    off = np.stack([o[11:18] for o in noisy[:2]]) - reset_pose
    assert np.all(np.abs(off).max(1) > 0.2 * ARM_START_NOISE) and np.all(np.abs(off) < 6 * ARM_START_NOISE)
    monkeypatch.setattr(type(GOAL), "arm_start_noise", 0.0)
    plain = env.reset(seed=11, options={"init_index": -1})[0]
    np.testing.assert_allclose(plain[11:18], reset_pose, atol=2e-3)  # the settle steps move it a hair
    # objects, fixtures and their joints: where the seed put them (to MuJoCo's solver: the settle steps
    # solve every contact together, so another arm pose changes their last bits)
    np.testing.assert_allclose(plain[18:], noisy[0][18:], atol=1e-4)
    assert np.abs(plain[18:] - env.reset(seed=12, options={"init_index": -1})[0][18:]).max() > 1e-2
    np.testing.assert_array_equal(env.reset(seed=seed, options={"init_index": k})[0], eval_noisy)


# ---- scripted demonstrators ----------------------------------------------------------------------------
def test_uncovered_tasks_are_a_clear_error():
    from suites.libero import Libero10
    from suites.libero_demos import NoDemonstrator

    with pytest.raises(NoDemonstrator, match="no scripted demonstrator") as exc:
        Libero10().generate_demos(1, seed=0, progress=False)  # no LIBERO-10 scripts; raised before any sim
    assert "\n" not in str(exc.value) and "supply recorded demonstrations" in str(exc.value)


def test_coverage_table():
    from suites.libero_demos import COVERED

    covered = COVERED["libero-goal"]
    assert len(covered) >= 8 and set(covered) <= set(GOAL.task_ids)
    l90 = COVERED["libero-90"]  # generic_pick_place, measured at >= 4 of 5 starts
    assert len(l90) >= 30 and len(set(l90)) == len(l90)
    order = TASK_NAMES["libero_90"]
    assert [order.index(t) for t in l90] == sorted(order.index(t) for t in l90)  # benchmark order, real ids


def test_one_libero90_demonstrator_succeeds_in_the_default_run(libero):
    """generic_pick_place on a LIBERO-90 task it failed before its carry and release fixes (0/5 then):
    the milk carton into the basket, from eval init state 0."""
    from suites.libero import Libero90
    from suites.libero_demos import rollout

    suite, tid = Libero90(), "LIVING_ROOM_SCENE2_pick_up_the_milk_and_put_it_in_the_basket"
    env = _env(libero, suite, tid, cameras=())
    seed, k = suite.eval_init(tid, 0)
    ep = rollout(env, tid, seed, k, suite.max_steps, suite_name=suite.name)
    assert ep["success_step"] is not None and tid in ep["achieved"]


def test_one_demonstrator_succeeds_in_the_default_run(libero):
    """The fast twin of the slow per-task check: the bowl-on-the-stove script from eval init state 0."""
    from suites.libero_demos import rollout

    env = _env(libero, GOAL, BOWL_STOVE, cameras=())
    seed, k = GOAL.eval_init(BOWL_STOVE, 0)
    ep = rollout(env, BOWL_STOVE, seed, k, GOAL.max_steps)
    assert ep["success_step"] is not None and ep["achieved"] == {BOWL_STOVE}
    assert ep["actions"].shape == (ep["steps"], 7)


def test_dart_demos_record_the_scripts_action_at_the_states_the_noise_reached(libero):
    """DART on LIBERO (``data.demo_noise``): replaying a noisy rollout with its seeded noise stream, the
    script's action at every recorded state is the recorded action, the observations are the recorded
    ones, and they are not the clean rollout's. Fails if the demo records the executed (noisy) action, if
    the noise never reaches the env, or if the noise stream is not the start's."""
    from suites.base import dart_action, stable_seed
    from suites.libero_demos import goal_script, rollout

    env = _env(libero, GOAL, BOWL_STOVE, cameras=())
    seed, k = GOAL.demo_init(BOWL_STOVE, 0, 0)
    steps, dims = 40, GOAL.demo_noise_dims
    clean = rollout(env, BOWL_STOVE, seed, k, steps)
    noisy = rollout(env, BOWL_STOVE, seed, k, steps, noise=0.1, noise_dims=dims)
    obs, _ = env.reset(seed=seed, options={"init_index": k})
    script, rng = goal_script(env, BOWL_STOVE), np.random.default_rng(stable_seed("dart", seed, k))
    for t in range(noisy["steps"]):
        a = script.action()
        assert np.array_equal(np.asarray(obs["state"] if isinstance(obs, dict) else obs, np.float32), noisy["obs"][t])
        assert np.array_equal(a.astype(np.float32), noisy["actions"][t])
        obs, *_ = env.step(dart_action(a, 0.1, dims, rng))
    assert np.array_equal(clean["obs"][0], noisy["obs"][0])
    assert not np.allclose(clean["obs"][-1], noisy["obs"][-1], atol=1e-3)
    assert dims == (0, 1, 2)  # the hand's position deltas; orientation (3-5) and gripper (6) are not perturbed


def test_demos_in_two_worker_processes_equal_one_process(libero):
    """``harness demos --workers 2`` on LIBERO (``harness.stages.pipeline.generate_demos``): a demo made in a
    worker process that built another task's env before is the demo of one process, bit for bit (fails
    if a LIBERO demo depended on what the process built before it, or if the workers' order leaked)."""
    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import generate_demos

    name = f"libero-goal@{BOWL_STOVE}+turn_on_the_stove+put_the_bowl_on_the_plate"
    one, att_one, _, _ = generate_demos(make_suite(name), 1, 0, {"noise": 0.05}, workers=1, progress=False)
    two, att_two, used, _ = generate_demos(make_suite(name), 1, 0, {"noise": 0.05}, workers=2, progress=False)
    assert used == 2 and att_one == att_two and len(two) == 3
    assert [(e.task_id, e.start) for e in one] == [(e.task_id, e.start) for e in two]
    assert all(np.array_equal(x.obs, y.obs) and np.array_equal(x.actions, y.actions) for x, y in zip(one, two))


# The one script that fails on many layouts (docs/suites-libero.md: 25/81 of the sampled training starts;
# scripts version 3, eval init states 0-11: 5/12 here). Where the bowl stands close to the cabinet, the
# open top drawer's handle overhangs it and the outer finger lands on the handle. Its check is a rate over
# twelve fixed starts, not two starts: version 3's minimum approach speed turned eval state 0 from a
# success into a missed grasp (CI, 2026-12-18) while the rate stayed where it was.
TOP_DRAWER = "open_the_top_drawer_and_put_the_bowl_inside"
TOP_DRAWER_MIN = 3  # of 12
# training starts (demo_init, seed 0) with the bowl 0.223 / 0.228 m in front of the cabinet: the default script
# fails on both, the slide variant (tried as version 6, not kept: docs/results.md) succeeds
TOP_DRAWER_CLOSE = (7, 8)


@pytest.mark.slow
@pytest.mark.parametrize("task_id", [t for t in __import__("suites.libero_demos", fromlist=["COVERED"]).COVERED[
    "libero-goal"] if t != TOP_DRAWER])
def test_demonstrator_on_two_init_states(libero, task_id):
    from suites.libero_demos import COVERED, rollout

    assert task_id in COVERED["libero-goal"]
    env = _env(libero, GOAL, task_id, cameras=())
    for i in (0, 1):
        seed, k = GOAL.eval_init(task_id, i)
        ep = rollout(env, task_id, seed, k, GOAL.max_steps)
        assert ep["success_step"] is not None and ep["achieved"] == {task_id}, (task_id, i)
        assert ep["obs"].shape == (ep["steps"], GOAL.obs_dim) and ep["actions"].shape == (ep["steps"], 7)


@pytest.mark.slow
def test_top_drawer_demonstrator_keeps_its_rate(libero):
    from suites.libero_demos import rollout

    env = _env(libero, GOAL, TOP_DRAWER, cameras=())
    wins = []
    for i in range(12):
        seed, k = GOAL.eval_init(TOP_DRAWER, i)
        ep = rollout(env, TOP_DRAWER, seed, k, GOAL.max_steps)
        if ep["success_step"] is not None:
            assert ep["achieved"] == {TOP_DRAWER}, i
            wins.append(i)
    assert len(wins) >= TOP_DRAWER_MIN, f"top drawer + bowl script: {len(wins)}/12 eval starts ({wins})"


@pytest.mark.slow
@pytest.mark.parametrize("i", TOP_DRAWER_CLOSE)
def test_top_drawer_slide_variant_where_the_bowl_is_close(libero, i):
    """The slide variant (``top_drawer_and_bowl(phi=0.35, slide_margin=0.015)``) succeeds where the bowl stands
    close to the cabinet, under the open drawer's front, and the default script fails there."""
    from suites.libero_demos import SCRIPTS, top_drawer_and_bowl

    env = _env(libero, GOAL, TOP_DRAWER, cameras=())
    seed, k = GOAL.demo_init(TOP_DRAWER, i, 0)

    def run(make):
        env.reset(seed=seed, options={"init_index": k})
        script = make(env)
        for _ in range(GOAL.max_steps):
            a = script.action()
            if a is None:
                return False
            _, _, _, truncated, info = env.step(a)
            if info["success"]:
                return True
            if truncated:
                return False
        return False

    env.reset(seed=seed, options={"init_index": k})
    m, d = env.raw.sim.model, env.raw.sim.data
    gap = d.xpos[m.body_name2id("akita_black_bowl_1_main")][1] - d.xpos[m.body_name2id("wooden_cabinet_1_base")][1]
    assert gap < 0.235, f"start {i} is no longer a close layout ({gap:.3f} m): pick another"
    assert run(lambda e: top_drawer_and_bowl(e, phi=0.35, slide_margin=0.015)), i
    assert not run(lambda e: SCRIPTS["libero-goal"](e, TOP_DRAWER)), i


# ---- recorded demonstrations (suites/libero_data.py) ---------------------------------------------------
try:  # the loaders' own dependencies (the libero extra): only the tests that need one skip without it
    import h5py
except ImportError:  # pragma: no cover
    h5py = None
try:
    import pyarrow as pa
    import pyarrow.parquet as pq
except ImportError:  # pragma: no cover
    pa = pq = None
needs_h5py = pytest.mark.skipif(h5py is None, reason="h5py is not installed")
needs_pyarrow = pytest.mark.skipif(pa is None, reason="pyarrow is not installed")

from suites.libero_data import (
    DemoFileError,
    Reconstructor,
    iter_lerobot,
    iter_lerobot_records,
    iter_libero_hdf5,
    iter_libero_hdf5_records,
    upright,
)

STOVE_LANG = "put the bowl on the stove"


def _write_hdf5(path, demos, language=STOVE_LANG, bddl=None, model_file=None):
    """A LIBERO-layout file: data attrs problem_info / bddl_file_name, data/demo_N/{actions, states, obs/...}."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"problem_name": "libero_kitchen_tabletop_manipulation",
                                                 "domain_name": "robosuite", "language_instruction": language})
        data.attrs["env_name"] = "Libero_Kitchen_Tabletop_Manipulation"
        if bddl:
            data.attrs["bddl_file_name"] = bddl
        for i, d in enumerate(demos):
            g = data.create_group(f"demo_{i}")
            for k, v in d.items():
                g.create_dataset(k, data=v)
            g.create_dataset("obs/gripper_states", data=np.zeros((len(d.get("actions", [0])), 2)))
            g.attrs["num_samples"] = len(d.get("actions", []))
            if model_file:
                g.attrs["model_file"] = model_file
        data.attrs["num_demos"] = len(demos)
    return path


def _write_lerobot(root, episodes, tasks=(STOVE_LANG,), action_dim=7, state_key="observation.environment_state",
                   one_file=False):
    """A LeRobot-layout folder (v2: one parquet per episode; ``one_file``: v3-style, all in one file)."""
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 20,
                                                         "total_episodes": len(episodes)}))
    (root / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n"
                                                       for i, t in enumerate(tasks)))
    (root / "data" / "chunk-000").mkdir(parents=True)
    tables = []
    for e, (task_index, actions, states) in enumerate(episodes):
        n = len(actions)
        cols = {"action": pa.array(list(np.asarray(actions, np.float32)), pa.list_(pa.float32(), action_dim)),
                "observation.state": pa.array(list(np.zeros((n, 8), np.float32)), pa.list_(pa.float32(), 8)),
                "episode_index": pa.array([e] * n, pa.int64()), "frame_index": pa.array(range(n), pa.int64()),
                "task_index": pa.array([task_index] * n, pa.int64())}
        if state_key and states is not None:
            cols[state_key] = pa.array(list(np.asarray(states, np.float32)), pa.list_(pa.float32()))
        tables.append(pa.table(cols))
    if one_file:
        pq.write_table(pa.concat_tables(tables), root / "data" / "chunk-000" / "file-000.parquet", row_group_size=7)
    else:
        for e, t in enumerate(tables):
            pq.write_table(t, root / "data" / "chunk-000" / f"episode_{e:06d}.parquet")
    return root


def _rand_demo(T=6, D=79, adim=7, seed=0):
    r = np.random.default_rng(seed)
    return {"actions": r.uniform(-1, 1, (T, adim)), "states": r.normal(size=(T, D))}


@needs_h5py
def test_hdf5_records_stream_and_find_the_task(tmp_path):
    f = _write_hdf5(tmp_path / "whatever.hdf5", [_rand_demo(5), _rand_demo(7, seed=1)])
    it = iter_libero_hdf5_records(f, GOAL)
    first = next(it)  # a generator: one demo at a time
    assert first.task_id == BOWL_STOVE and first.actions.shape == (5, 7) and first.states.shape == (5, 79)
    assert [r.actions.shape[0] for r in it] == [7]
    # the task from the file name or bddl_file_name when the language is the BDDL's own wording
    g = _write_hdf5(tmp_path / "open_the_middle_drawer_of_the_cabinet_demo.hdf5", [_rand_demo()],
                    language="open the middle layer of the drawer")
    assert next(iter_libero_hdf5_records(g, GOAL)).task_id == "open_the_middle_drawer_of_the_cabinet"
    h = _write_hdf5(tmp_path / "x.hdf5", [_rand_demo()], language="???",
                    bddl="libero/bddl_files/libero_goal/turn_on_the_stove.bddl")
    assert next(iter_libero_hdf5_records(h, GOAL)).task_id == "turn_on_the_stove"
    assert [r.task_id for r in iter_libero_hdf5_records(tmp_path, GOAL, task_id=None)
            if r.task_id == BOWL_STOVE] == [BOWL_STOVE] * 2  # a folder of files


@needs_h5py
@pytest.mark.parametrize("case, match", [
    ("garbage", "not a readable HDF5 file"),
    ("action_dim", r"actions have shape \(6, 6\), libero-goal needs \(T, 7\)"),
    ("no_actions", "missing 'data/demo_0/actions'"),
    ("no_states", "missing 'data/demo_0/states'"),
    ("wrong_task", "holds demos of 'put_the_bowl_on_the_stove', not of the requested 'put_the_bowl_on_the_plate'"),
    ("unknown_task", "task not found in libero-goal"),
    ("no_data", "missing group 'data'"),
    ("nan", "non-finite actions"),
])
def test_hdf5_bad_files_are_one_line_errors(tmp_path, case, match):
    f = tmp_path / f"{case}.hdf5"
    demo = _rand_demo(6)
    task = None
    if case == "garbage":
        f.write_bytes(b"this is not hdf5" * 100)
    elif case == "no_data":
        with h5py.File(f, "w") as h:
            h.create_group("other")
    else:
        lang = STOVE_LANG
        if case == "action_dim":
            demo["actions"] = demo["actions"][:, :6]
        elif case == "no_actions":
            del demo["actions"]
        elif case == "no_states":
            del demo["states"]
        elif case == "wrong_task":
            task = BOWL_PLATE
        elif case == "unknown_task":
            lang = "juggle three oranges"
        elif case == "nan":
            demo["actions"][2, 3] = np.nan
        _write_hdf5(f, [demo], language=lang)
    with pytest.raises(DemoFileError, match=match) as exc:
        list(iter_libero_hdf5_records(f, GOAL, task_id=task))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(f))


@needs_pyarrow
def test_lerobot_records_stream_v2_and_v3(tmp_path):
    eps = [(0, np.ones((4, 7)), np.zeros((4, 79))), (1, -np.ones((3, 7)), np.ones((3, 79)))]
    tasks = (STOVE_LANG, "Put the bowl on the plate")  # matched case- and punctuation-insensitively
    for one_file in (False, True):
        root = _write_lerobot(tmp_path / f"ds{int(one_file)}", eps, tasks, one_file=one_file)
        it = iter_lerobot_records(root, GOAL, batch_rows=2)  # episodes span row batches
        recs = [next(it)] + list(it)
        assert [(r.task_id, r.actions.shape, r.states.shape) for r in recs] == [
            (BOWL_STOVE, (4, 7), (4, 79)), (BOWL_PLATE, (3, 7), (3, 79))]
    native = list(iter_lerobot(tmp_path / "ds0", GOAL, obs="native"))
    assert [e.obs.shape for e in native] == [(4, 8), (3, 8)] and native[1].task_id == BOWL_PLATE


@needs_pyarrow
def test_lerobot_bad_folders_are_one_line_errors(tmp_path):
    ok = [(0, np.ones((4, 7)), np.zeros((4, 79)))]

    def err(root, match, **kw):
        with pytest.raises(DemoFileError, match=match) as exc:
            list(iter_lerobot_records(root, GOAL, **kw))
        assert "\n" not in str(exc.value)
        return str(exc.value)

    msg = err(_write_lerobot(tmp_path / "a", [(0, np.ones((4, 6)), np.zeros((4, 79)))], action_dim=6),
              "column 'action' has 6 values, libero-goal needs 7")
    assert "episode_000000.parquet" in msg
    err(_write_lerobot(tmp_path / "b", ok, tasks=("juggle three oranges",)), "is not a task of libero-goal")
    err(_write_lerobot(tmp_path / "c", ok), "not the requested", task_id=BOWL_PLATE)
    err(_write_lerobot(tmp_path / "d", ok, state_key=None), "no MuJoCo-state column")
    bad = _write_lerobot(tmp_path / "e", ok)
    (bad / "data" / "chunk-000" / "episode_000000.parquet").write_bytes(b"PAR1 corrupt" * 50)
    err(bad, "not a readable parquet file")
    err(tmp_path / "nothing", "no such folder")
    (tmp_path / "f" / "meta").mkdir(parents=True)
    err(tmp_path / "f", "info.json: missing")


def test_upright_conventions():
    img = np.arange(2 * 3).reshape(2, 3, 1).repeat(3, axis=2)
    np.testing.assert_array_equal(upright(img, "hdf5"), img[::-1])
    np.testing.assert_array_equal(upright(img, "lerobot"), img[:, ::-1])


def _record_rollout(env, seed, k, steps=12):
    env.reset(seed=seed, options={"init_index": k})
    r = np.random.default_rng(3)
    states, obs, acts = [], [], []
    for _ in range(steps):
        a = np.concatenate([r.uniform(-0.5, 0.5, 6), [-1.0]])
        states.append(env.libero.get_sim_state().copy())
        obs.append(env.state())
        acts.append(a)
        env.step(a)
    return np.array(states), np.array(obs, np.float32), np.array(acts)


@needs_h5py
@needs_pyarrow
def test_loaders_rebuild_the_suite_state(libero, tmp_path):
    """A recorded rollout written in both layouts comes back as the same (obs, actions) the env produced:
    objects and robot from the MuJoCo states, fixture poses from the HDF5 model file (the env is reset
    with another seed in between, which moves the fixtures)."""
    env = _env(libero, GOAL, BOWL_STOVE)
    rc = Reconstructor(GOAL)
    rc.envs[BOWL_STOVE] = env
    seed, k = GOAL.eval_init(BOWL_STOVE, 2)
    states, obs, acts = _record_rollout(env, seed, k)
    xml = model_xml(env)
    f = _write_hdf5(tmp_path / "demo.hdf5", [{"actions": acts, "states": states}], model_file=xml)
    env.reset(seed=seed + 1, options={"init_index": 5})  # other fixture poses
    (ep,) = list(iter_libero_hdf5(f, GOAL, reconstructor=rc))
    assert ep.task_id == BOWL_STOVE and ep.obs.shape == (12, GOAL.obs_dim)
    np.testing.assert_allclose(ep.obs, obs, atol=1e-5)
    np.testing.assert_array_equal(ep.actions, acts.astype(np.float32))
    nomodel = _write_hdf5(tmp_path / "nomodel.hdf5", [{"actions": acts, "states": states}])
    (ep2,) = list(iter_libero_hdf5(nomodel, GOAL, reconstructor=rc))  # fixtures from the env: they moved
    fix = slice(18 + 4 * 9, 18 + 7 * 9)  # the three fixture poses of libero-goal's layout (4, 3, 4)
    assert not np.allclose(ep2.obs[:, fix], obs[:, fix], atol=1e-4)
    np.testing.assert_allclose(ep2.obs[:, :fix.start], obs[:, :fix.start], atol=1e-5)
    # LeRobot with a MuJoCo-state column: no model file, so the fixtures are the env's own
    states0, obs0, acts0 = _record_rollout(env, 0, 0, steps=5)
    root = _write_lerobot(tmp_path / "lr", [(0, acts0, states0)])
    (ep,) = list(iter_lerobot(root, GOAL, reconstructor=rc))
    np.testing.assert_allclose(ep.obs, obs0, atol=1e-4)  # float32 states in the parquet file
    # a state of another size (another LIBERO version / task) is a clear error
    g = _write_hdf5(tmp_path / "bad.hdf5", [{"actions": acts, "states": np.zeros((12, 80))}])
    with pytest.raises(DemoFileError, match="states have 80 values"):
        list(iter_libero_hdf5(g, GOAL, reconstructor=rc))


def test_settling_runs_its_no_op_steps_after_loading_the_state(libero):
    """reset() loads the initial state, then steps the simulator SETTLE_STEPS times with the no-op
    action (counted here on the LIBERO env itself), and the episode's own step count starts at 0."""
    from suites.libero import NOOP_ACTION

    env = _env(libero, GOAL, BOWL_STOVE)
    real, seen = env.libero.step, []

    def counting(action):
        seen.append(np.asarray(action).copy())
        return real(action)

    env.libero.step = counting
    try:
        seed, k = GOAL.eval_init(BOWL_STOVE, 1)
        env.reset(seed=seed, options={"init_index": k})
        assert len(seen) == SETTLE_STEPS and all(np.array_equal(a, NOOP_ACTION) for a in seen)
        env.step(np.asarray(NOOP_ACTION))
        assert len(seen) == SETTLE_STEPS + 1 and env._steps == 1
    finally:
        env.libero.step = real


def _drop_objects_on_their_goals(env, offset=(0.0, 0.0)) -> dict:
    """Every object goal of the env's task ('X in/on Y') done by hand: each object set upright 5 cm above
    its goal place (shifted by ``offset`` in x, y), then 30 no-op steps to fall and settle; the last info."""
    raw = env.raw
    for i, (kind, obj, place) in enumerate(env.targets):
        assert kind == "object"
        joint = raw.objects_dict[obj].joints[-1]
        # two objects bound for one place (both in the basket) are set side by side, one above the other
        same = sum(t[2] == place for t in env.targets[:i])
        xyz = env._place(place) + np.array([offset[0] + 0.04 * same, offset[1], 0.05 + 0.06 * same])
        raw.sim.data.set_joint_qpos(joint, np.concatenate([xyz, [1.0, 0, 0, 0]]))
        raw.sim.data.qvel[:] = 0
        raw.sim.forward()
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    return info


@pytest.mark.parametrize("cls", [Libero10, LiberoSpatial, LiberoObject], ids=lambda c: c.name)
def test_success_detection_on_libero_10_spatial_and_object(libero, cls):
    """One task of each suite whose goal places objects: its objects dropped on their goals is a success,
    the same drop 15 cm beside them is not (the BDDL predicates are read, not a position guessed)."""
    suite = cls()
    task = next(t for t in suite.task_ids if _object_goals_only(libero, suite, t))
    env = _env(libero, suite, task, cameras=())
    seed, k = suite.eval_init(task, 0)
    env.reset(seed=seed, options={"init_index": k})
    beside = _drop_objects_on_their_goals(env, offset=(0.15, 0.15))
    assert beside["success"] is False and not env.libero.check_success()
    env.reset(seed=seed, options={"init_index": k})
    on = _drop_objects_on_their_goals(env)
    assert on["success"] is True and task in on["achieved"] and env.libero.check_success()


def _object_goals_only(cache, suite, task) -> bool:
    words = suite.task(task).instruction.split()
    if not ({"put", "place", "pick"} & set(words)) or {"turn", "open", "close"} & set(words):
        return False
    return all(t[0] == "object" for t in _env(cache, suite, task, cameras=()).targets)
