"""robosuite suites (docs/suites-robosuite.md): ``robosuite-pick4`` (the paper's G1 shared-workspace
pick-and-place, Sec. V-C) and ``robosuite-bimanual`` (its ALOHA contact-rich two-arm tasks, Sec. V-D).

Both run on robosuite 1.5.2 under mujoco 3.3.0, the mujoco that Metaworld 3.1.1 pins, so they share
the main environment (the ``robosuite`` extra). robosuite is imported lazily, inside the methods that
need a simulator: a suite object (task lists, versions, config hashing) costs nothing without it.

Common protocol (part of each suite's version):

- robosuite's default controller for the Panda (BASIC composite, arm OSC_POSE, delta, base frame): a
  unit action moves 0.05 m or 0.5 rad; grip −1 opens, +1 closes; ``control_freq`` 20 Hz;
- soft resets (``hard_reset=False``, the model is built once per env) reseeded per episode: robosuite's
  ``env.rng`` and every placement sampler's rng are replaced by ``default_rng(env seed)`` before
  ``reset()``, so the object placement and the initial joint noise are a pure function of the seed;
- state observations: per arm the grip site's position and rotation (first two columns of its matrix),
  the gripper's finger joints and the seven arm joints (18 values), on suites with ``arm_velocities``
  then the grip site's linear velocity (m/s) and the finger joints' velocities (5 more: what the
  demonstrator's close / release / stall decisions read, so that they are functions of the
  observation), then every object's position and rotation (9 values each; on suites with
  ``object_relative`` 3 more: its position minus the first grip site's), zero-padded to the suite's
  object slots (``object_slots``).
"""
from __future__ import annotations

import os
import time

import numpy as np

from .base import (
    Episode,
    EpisodeSummary,
    SelfCheckError,
    Suite,
    Task,
    check_diverged,
    checked_action,
    dart_action,
    scripted_demos,
    stable_seed,
)
from .robosuite_pick4_expert import site_velocity  # the lower module (numpy only at import)

try:  # gymnasium is a core dependency of the harness; robosuite is not
    import gymnasium as gym
except ImportError as e:  # pragma: no cover - core dependency
    raise ImportError("suites.robosuite_suites needs gymnasium: pip install gymnasium") from e

INSTALL_HINT = "pip install -c constraints-cpu.txt -e '.[robosuite]'  (robosuite==1.5.2, mujoco==3.3.0)"
CONTROL_FREQ = 20  # Hz
ARM_DIM = 18  # per arm: grip site position 3, rotation 6, finger joints 2, arm joints 7
VEL_DIM = 5  # per arm on suites with arm_velocities: grip site linear velocity 3, finger joint velocities 2
POSE_DIM = 9  # per object: position 3, rotation 6
DEMO_TAIL_STEPS = 10  # demos keep this many steps after the first success
IMAGE_SIZE = 128
# cheap renderer settings on CPU (llvmpipe): reflections off halves a frame (notes §1.3); part of the version
RENDER_FLAGS_OFF = ("mjRND_REFLECTION", "mjRND_SHADOW")


def _rot6(mat) -> np.ndarray:
    """A continuous rotation feature: the first two columns of the 3x3 rotation matrix (Zhou et al. 2019)."""
    m = np.asarray(mat, dtype=np.float64).reshape(3, 3)
    return np.concatenate([m[:, 0], m[:, 1]])


def import_robosuite(suite_name: str):
    """The robosuite module (1.5.x, quiet), or a one-line ImportError naming the extra."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import logging
    import warnings

    # robosuite's import-time notices (optional robot models, GR1 IK, macros) and one "Loading controller"
    # line per env are not about anything the suites use: only its errors are shown
    logger = logging.getLogger("robosuite_logs")
    if not any(getattr(f, "_harness", False) for f in logger.filters):
        quiet = logging.Filter()
        quiet.filter = lambda record: record.levelno >= logging.ERROR
        quiet._harness = True
        logger.addFilter(quiet)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import robosuite
    except ImportError as e:
        raise ImportError(f"{suite_name} needs robosuite: {INSTALL_HINT} ({e})") from e
    if not robosuite.__version__.startswith("1.5."):
        raise ImportError(f"{suite_name} needs robosuite 1.5.2, found {robosuite.__version__}: {INSTALL_HINT}")
    return robosuite


def reseed(raw, seed: int) -> None:
    """Make the next ``raw.reset()`` a pure function of ``seed``: robosuite 1.5.2 draws the robots'
    initial joint noise from ``raw.rng`` and the object placements from each sampler's own rng; the
    hammer (TwoArmHandover) draws its head flip from the rng it was given at make time, so every
    sampler's and every placed object's rng is pointed at the new one (object sizes are drawn once, at
    make). Without the last part a Handover episode depended on the episodes before it."""
    raw.rng = np.random.default_rng(int(seed) & 0xFFFFFFFF)
    pi = getattr(raw, "placement_initializer", None)
    if pi is None:
        return
    samplers = list(getattr(pi, "samplers", {}).values()) or [pi]
    for s in [pi] + samplers:
        if hasattr(s, "rng"):
            s.rng = raw.rng
        for obj in getattr(s, "mujoco_objects", []):
            if hasattr(obj, "rng"):
                obj.rng = raw.rng


class RobosuiteEnv(gym.Env):
    """One task of a robosuite suite under the harness env contract (suites/base.py). Subclasses say
    which robosuite env to build, which bodies are its objects and what its info holds.

    Harness-facing attributes: ``raw`` (the robosuite env), ``expert_action()`` (the scripted
    demonstrator's next action for this episode), ``expert_finished``."""

    metadata = {"render_modes": []}
    env_name: str
    robots: tuple[str, ...] = ("Panda",)
    env_kwargs: dict = {}

    def __init__(self, suite: "RobosuiteSuite", task_id: str, cameras: tuple[str, ...] = (),
                 image_size: int = IMAGE_SIZE):
        robosuite = import_robosuite(suite.name)
        self.suite, self.task_id = suite, task_id
        self.cameras, self.image_size = tuple(cameras), int(image_size)
        kw = dict(robots=list(self.robots), has_renderer=False, has_offscreen_renderer=bool(self.cameras),
                  use_camera_obs=False, control_freq=CONTROL_FREQ, horizon=100_000, ignore_done=True,
                  hard_reset=False, seed=0, **self.env_kwargs)
        self.raw = robosuite.make(self.env_name, **kw)
        self.arms = tuple(self.raw.robots)
        self.sites = [r.eef_site_id["right"] for r in self.arms]
        self.raw_action_dim = int(self.raw.action_spec[0].shape[0])
        if abs(self.raw.control_timestep - suite.control_dt) > 1e-12:
            raise SelfCheckError(f"{self.env_name}: control step {self.raw.control_timestep} s, suite says {suite.control_dt}")
        if self.cameras:
            import mujoco

            for f in RENDER_FLAGS_OFF:
                self.raw.sim._render_context_offscreen.scn.flags[getattr(mujoco.mjtRndFlag, f)] = 0
        state_space = gym.spaces.Box(-np.inf, np.inf, (suite.obs_dim,), np.float32)
        if self.cameras:
            img = gym.spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
            self.observation_space = gym.spaces.Dict({"state": state_space, **{c: img for c in self.cameras}})
        else:
            self.observation_space = state_space
        self.action_space = gym.spaces.Box(-1.0, 1.0, (suite.action_dim,), np.float32)
        self._steps, self._started, self._expert = 0, False, None

    # -- what subclasses define --------------------------------------------------------------------------
    def object_bodies(self) -> list[int]:
        """Body ids whose poses follow the arms in the state (at most ``suite.object_slots``)."""
        raise NotImplementedError

    def task_info(self) -> dict:
        """``success``, ``achieved``, ``engaged`` (and optionally ``grasped``) on the current state."""
        raise NotImplementedError

    def make_expert(self):
        """The scripted demonstrator of this episode (an object with ``act()`` and ``finished``)."""
        raise NotImplementedError

    def raw_action(self, a: np.ndarray) -> np.ndarray:
        """The suite's action as robosuite's action vector (the identity unless a subclass maps it)."""
        return a

    def on_reset(self) -> None:
        """Record what ``task_info`` compares against (start poses)."""

    # -- observations ----------------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        d = self.raw.sim.data
        out = np.zeros(self.suite.obs_dim, dtype=np.float64)
        i, vel = 0, self.suite.arm_velocities
        for arm, site in zip(self.arms, self.sites):
            out[i:i + 3] = d.site_xpos[site]
            out[i + 3:i + 9] = _rot6(d.site_xmat[site])
            g = arm._ref_gripper_joint_pos_indexes.get("right") if arm.gripper["right"].dof else None
            if g is not None and len(g):
                out[i + 9:i + 11] = d.qpos[g][:2]
            out[i + 11:i + 18] = d.qpos[arm._ref_joint_pos_indexes]
            if vel:
                out[i + 18:i + 21] = site_velocity(self.raw.sim, site)
                gv = arm._ref_gripper_joint_vel_indexes.get("right") if arm.gripper["right"].dof else None
                if gv is not None and len(gv):
                    out[i + 21:i + 23] = d.qvel[gv][:2]
            i += self.suite.arm_dim
        i = self.suite.arm_dim * self.suite.n_arms
        bodies = self.object_bodies()
        if len(bodies) > self.suite.object_slots:
            raise SelfCheckError(f"{self.task_id}: {len(bodies)} objects do not fit {self.suite.object_slots} slots")
        for b in bodies:
            out[i:i + 3], out[i + 3:i + 9] = d.xpos[b], _rot6(d.xmat[b])
            if self.suite.object_relative:  # the object's position in the first grip site's frame of reference
                out[i + 9:i + 12] = d.xpos[b] - d.site_xpos[self.sites[0]]
            i += self.suite.object_dim
        return out.astype(np.float32)

    def render(self, size: int | None = None, camera: str | None = None) -> np.ndarray:
        """An upright uint8 (size, size, 3) image from ``camera`` (needs an env made with cameras)."""
        camera = camera or self.suite.cameras[0]
        if camera not in self.suite.cameras:
            raise ValueError(f"unknown camera {camera!r}; cameras: {', '.join(self.suite.cameras)}")
        if not self.cameras:
            raise RuntimeError(f"{self.task_id}: this env was made without cameras; make_env(task, cameras=(...))")
        s = int(size or self.image_size)
        img = self.raw.sim.render(width=s, height=s, camera_name=camera)
        return np.ascontiguousarray(img[::-1])

    def _obs(self):
        st = self.state()
        if not self.cameras:
            return st
        return {"state": st, **{c: self.render(self.image_size, c) for c in self.cameras}}

    def _info(self) -> dict:
        d = self.raw.sim.data
        info = self.task_info()
        info["ee_pos"] = tuple(float(x) for x in d.site_xpos[self.sites[0]])
        info["qpos"] = np.concatenate([d.qpos[a._ref_joint_pos_indexes] for a in self.arms]).astype(np.float64)
        return info

    # -- gymnasium API -----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """The episode start of ``seed`` (the init index is only recorded: the seed decides the start)."""
        super().reset(seed=seed)
        self.init_index = int((options or {}).get("init_index", 0))
        reseed(self.raw, 0 if seed is None else int(seed))
        self.raw.reset()
        self._steps, self._started = 0, True
        self.on_reset()
        self._expert = None
        return self._obs(), self._info()

    def step(self, action):
        if not self._started:
            raise RuntimeError(f"{self.task_id}: call reset() before step()")
        self.raw.step(self.raw_action(checked_action(action, self.suite.action_dim, self.task_id)))
        self._steps += 1
        check_diverged(self.raw.sim.data, self.task_id, self._steps)
        info = self._info()
        truncated = self._steps >= self.suite.max_steps
        return self._obs(), float(info["success"]), bool(info["success"]), bool(truncated), info

    def expert_action(self) -> np.ndarray:
        """The scripted demonstrator's next action (suite layout, float32 in [-1, 1]); it is created at
        the first call after a reset and reads only the simulator state."""
        if self._expert is None:
            self._expert = self.make_expert()
        return np.clip(np.asarray(self._expert_action(), dtype=np.float32), -1.0, 1.0)

    def _expert_action(self) -> np.ndarray:
        return self._expert.act()

    @property
    def expert_finished(self) -> bool:
        return self._expert is not None and bool(self._expert.finished)

    def sim_state(self) -> np.ndarray:
        """The flattened MuJoCo state (time, qpos, qvel): what two runs of one episode must agree on."""
        return np.asarray(self.raw.sim.get_state().flatten(), dtype=np.float64)

    def close(self) -> None:
        self.raw.close()


# ---- robosuite-pick4 ---------------------------------------------------------------------------------------
PICK4_OBJECTS = ("Milk", "Bread", "Cereal", "Can")  # robosuite's order (env.object_to_id)


class PickPlaceEnv(RobosuiteEnv):
    """robosuite ``PickPlace`` with all four objects in bin 1 (``single_object_mode=0``); the task
    names the target. ``info``: ``success`` = the target in its own bin with the gripper away
    (robosuite's per-object check, ``objects_in_bins``); ``achieved`` = every object in its own bin;
    ``grasped`` = the tasks whose object the gripper holds (robosuite's ``_check_grasp``);
    ``engaged`` = the target grasped or touched by a finger."""

    env_name = "PickPlace"
    env_kwargs = {"single_object_mode": 0}

    def __init__(self, suite, task_id, cameras=(), image_size=IMAGE_SIZE):
        super().__init__(suite, task_id, cameras, image_size)
        raw = self.raw
        names = tuple(o.name for o in raw.objects)
        if names != PICK4_OBJECTS:
            raise SelfCheckError(f"robosuite PickPlace objects {names}, expected {PICK4_OBJECTS}")
        self.objects = {o.name: o for o in raw.objects}
        self.target = task_id.capitalize()
        self._bodies = [raw.obj_body_id[n] for n in PICK4_OBJECTS]
        gripper = self.arms[0].gripper["right"]
        self._gripper = gripper
        self._finger_geoms = [g for group in ("left_finger", "right_finger", "left_fingerpad", "right_fingerpad")
                              for g in gripper.important_geoms.get(group, [])]

    def object_bodies(self) -> list[int]:
        return self._bodies

    def in_bins(self) -> dict[str, bool]:
        """Each object: in its own bin with the gripper away (robosuite's ``objects_in_bins``)."""
        self.raw._check_success()
        return {n: bool(self.raw.objects_in_bins[i]) for i, n in enumerate(PICK4_OBJECTS)}

    def grasped(self, name: str) -> bool:
        return bool(self.raw._check_grasp(gripper=self._gripper, object_geoms=self.objects[name].contact_geoms))

    def touched(self, name: str) -> bool:
        return bool(self.raw.check_contact(self._finger_geoms, self.objects[name].contact_geoms))

    def task_info(self) -> dict:
        placed = self.in_bins()
        held = tuple(n.lower() for n in PICK4_OBJECTS if self.grasped(n))
        success = placed[self.target]
        return {
            "success": success,
            "achieved": tuple(n.lower() for n in PICK4_OBJECTS if placed[n]),
            "grasped": held,
            "engaged": success or self.task_id in held or self.touched(self.target),
        }

    def make_expert(self):
        from .robosuite_pick4_expert import PickPlaceExpert

        return PickPlaceExpert(self.raw, self.target)


class RobosuiteSuite(Suite):
    """A robosuite suite: envs, scripted demos (failed attempts are dropped and counted), versions."""

    extra = "robosuite"
    control_dt = 1.0 / CONTROL_FREQ
    native_cameras = True
    n_arms: int = 1
    object_slots: int = 1
    arm_velocities: bool = False  # the grip site's and the fingers' velocities join each arm's observation
    object_relative: bool = False  # each object's position minus the first grip site's joins its pose
    env_classes: dict[str, type] = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if getattr(cls, "n_arms", None) and getattr(cls, "object_slots", None):
            cls.arm_dim = ARM_DIM + VEL_DIM * bool(cls.arm_velocities)
            cls.object_dim = POSE_DIM + 3 * bool(cls.object_relative)
            cls.obs_dim = cls.arm_dim * cls.n_arms + cls.object_dim * cls.object_slots

    def make_env(self, task_id: str, cameras: tuple[str, ...] = (), image_size: int = IMAGE_SIZE):
        self.task(task_id)  # ValueError for unknown ids
        return self.env_classes[task_id](self, task_id, cameras=cameras, image_size=image_size)

    simulator_packages = ("mujoco", "robosuite", "numpy")

    def protocol(self) -> dict:
        """What an episode depends on besides the policy, for manifests and fingerprints (no sim)."""
        return {"suite": self.name, "version": self.version, "max_steps": self.max_steps,
                "control_freq": CONTROL_FREQ, "hard_reset": False, "obs_dim": self.obs_dim,
                "render_flags_off": list(RENDER_FLAGS_OFF), "versions": self.simulator_versions()}

    def demonstrator(self, env: RobosuiteEnv, task_id: str, env_seed: int):
        from .metaworld import EnvExpert

        return EnvExpert(env)

    def generate_demos(self, n_per_task: int, seed: int, progress: bool = True, noise: float = 0.0,
                       resume=None, tasks=None) -> list[Episode]:
        """``n_per_task`` successful demos per task (``tasks``, default all) from ``demo_init`` starts (``scripted_demos``: failed
        attempts are dropped and counted; ``resume`` goes on from a smaller run), each cut ``DEMO_TAIL_STEPS``
        after its first success. ``noise``: ``data.demo_noise`` (DART, ``dart_action`` on
        ``demo_noise_dims``), seeded by each start."""

        def attempt(env, tid, s, k):
            ep = expert_rollout(env, s, k, self.max_steps, tail=DEMO_TAIL_STEPS, noise=noise,
                                noise_dims=self.demo_noise_dims)
            return Episode(tid, ep["obs"], ep["actions"], True, start=(s, k)) if ep["success_step"] is not None else None

        return scripted_demos(self, n_per_task, seed, attempt, progress=progress, tasks=tasks, resume=resume)

    def outcome(self, task_id: str, summary: EpisodeSummary) -> str:
        """As ``Suite.outcome``; an engaged target that missed its goal is ``missed_grasp``."""
        out = super().outcome(task_id, summary)
        return "missed_grasp" if out == "failed" else out


def expert_rollout(env: RobosuiteEnv, env_seed: int, init_index: int, max_steps: int,
                   tail: int | None = None, noise: float = 0.0, noise_dims: tuple[int, ...] | None = None) -> dict:
    """The demonstrator from start (env_seed, init_index) until it finishes, ``tail`` steps after the
    first success, or ``max_steps``: policy obs / actions (float32), the first success step (or None),
    the summary the evaluator would have built, the steps and the seconds. With ``noise`` > 0 the env
    executes ``dart_action`` of the demonstrator's action (seeded by the start) and the demonstrator's
    own action is recorded."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(stable_seed("dart", env_seed, init_index)) if noise else None
    obs, info = env.reset(seed=env_seed, options={"init_index": init_index})
    obs_list, act_list = [], []
    summary = EpisodeSummary()
    success_step = None
    for t in range(max_steps):
        a = env.expert_action()
        obs_list.append(obs["state"] if isinstance(obs, dict) else obs)
        act_list.append(a)
        obs, _, _, truncated, info = env.step(dart_action(a, noise, noise_dims, rng) if noise else a)
        summary.steps += 1
        summary.add(info)
        if info["success"] and success_step is None:
            success_step = t + 1
        if success_step is not None and (tail is None or t + 1 >= success_step + tail):
            break
        if env.expert_finished or truncated:
            break
    return {"obs": np.asarray(obs_list, dtype=np.float32), "actions": np.asarray(act_list, dtype=np.float32),
            "success_step": success_step, "summary": summary, "steps": len(act_list),
            "seconds": time.perf_counter() - t0}


class RobosuitePick4(RobosuiteSuite):
    """Four pick-and-place tasks in ONE workspace and one initial-state distribution (the paper's G1
    experiment): all four objects start in bin 1, the instruction says which goes to its own bin."""

    name = "robosuite-pick4"
    # 2: velocities in the observation, the demonstrator's close / release / stall decisions read only
    #    what the policy observes (suites/robosuite_pick4_expert.py); the starts are version 1's
    # 3: each object's position relative to the grip site joins the observation (robomimic's low-dim
    #    "object" observation has the same: ``<object>_to_robot0_eef_pos``)
    # 4, 5, 6: probes on branches, never on main (docs/results.md, issue 21)
    # 7: version 6's probe on main: the demonstrator turns onto the grasp that leaves the wrist in a fixed window
    #    (nearly always the same way from the start pose) and hovers until turned
    #    (suites/robosuite_pick4_expert.py ``grasp_turn``)
    version = "7"
    starts_version = "1"  # the seeds of the starts: versions 2 to 7 are evaluated on version 1's starts (paired)
    # the four instructions differ in one word: MiniLM's vectors differ from their mean by an rms of 0.027 per
    # entry, and a policy barely told them apart; at unit scale MT-ACT gains +20 points on version 7's demos
    # (docs/results.md, "robosuite-pick4: what stops the policies")
    text_scale = "standard"
    arm_velocities = True
    # what obs.drop may leave out (the layout of RobosuiteEnv.state; tests/test_robosuite.py checks each block)
    state_blocks = (("arm_joints", 11, 7), ("site_velocity", 18, 3), ("finger_velocity", 21, 2))
    object_relative = True
    max_steps = 360
    action_dim = 7
    demo_noise_dims = (0, 1, 2, 3, 4, 5)  # the arm's OSC deltas, not the gripper (index 6)
    n_arms = 1
    object_slots = 4
    cameras = ("agentview", "robot0_eye_in_hand", "frontview", "birdview")
    tasks = tuple(Task(n.lower(), f"pick up the {n.lower()} and place it in its bin", "bin1")
                  for n in ("Can", "Milk", "Bread", "Cereal"))
    env_classes = {n.lower(): PickPlaceEnv for n in PICK4_OBJECTS}
    slot_tasks = tuple(n.lower() for n in PICK4_OBJECTS)  # the task whose object fills each object slot, in order

    # Episode i of every task starts from the same state (paired evaluation and paired demos: the
    # observation never says which object is meant), in disjoint "eval" / "demo" namespaces.
    def eval_init(self, task_id: str, episode_index: int) -> tuple[int, int]:
        return stable_seed(self.seed_name, self.starts_version, "eval", episode_index), episode_index

    def demo_init(self, task_id: str, demo_index: int, seed: int) -> tuple[int, int]:
        return stable_seed(self.seed_name, self.starts_version, "demo", seed, demo_index), demo_index


# ---- robosuite-bimanual ------------------------------------------------------------------------------------
class BimanualEnv(RobosuiteEnv):
    """One robosuite two-arm task, two Panda arms side by side (``env_configuration="parallel"``).
    Actions are 14-d, per arm ``[dx, dy, dz, dax, day, daz, grip]`` (arm 0 first); TwoArmPegInHole has
    no grippers, so its grip entries are ignored. ``info``: ``success`` = the task's own check
    (``suites.robosuite_bimanual_experts.check_success``), ``engaged`` = its object engaged
    (``...experts.engaged``); the tasks are in different scenes, so ``achieved`` is at most the task itself."""

    robots = ("Panda", "Panda")
    env_kwargs = {"env_configuration": "parallel"}

    def __init__(self, suite, task_id, cameras=(), image_size=IMAGE_SIZE):
        self.env_name = BIMANUAL_TASKS[task_id][0]
        super().__init__(suite, task_id, cameras, image_size)
        from . import robosuite_bimanual_experts as experts

        self._x = experts
        self._bodies = [self.raw.sim.model.body_name2id(b) for b in BIMANUAL_TASKS[task_id][2]]
        self.has_grippers = self.raw_action_dim == 14
        if self.raw_action_dim not in (12, 14):
            raise SelfCheckError(f"{self.env_name}: action has {self.raw_action_dim} values, expected 12 or 14")

    def object_bodies(self) -> list[int]:
        return self._bodies

    def raw_action(self, a: np.ndarray) -> np.ndarray:
        return a if self.has_grippers else np.concatenate([a[0:6], a[7:13]])

    def _expert_action(self) -> np.ndarray:
        a = np.asarray(self._expert.act(), dtype=np.float64)
        if self.has_grippers:
            return a
        out = np.zeros(14)
        out[0:6], out[7:13] = a[0:6], a[6:12]
        return out

    def on_reset(self) -> None:
        self._engage_state = self._x.engaged_state(self.env_name, self.raw)

    def task_info(self) -> dict:
        success = bool(self._x.check_success(self.env_name, self.raw))
        return {"success": success, "achieved": (self.task_id,) if success else (),
                "engaged": success or bool(self._x.engaged(self.env_name, self.raw, self._engage_state))}

    def make_expert(self):
        return self._x.make_expert(self.env_name, self.raw)


# task id -> (robosuite env, instruction, bodies whose poses are in the state)
BIMANUAL_TASKS = {
    "lift": ("TwoArmLift", "lift the pot by its two handles with both arms", ("pot_root",)),
    "handover": ("TwoArmHandover", "pick up the hammer with one arm and hand it over to the other",
                 ("hammer_root",)),
    "peg-in-hole": ("TwoArmPegInHole", "insert the peg held by one arm into the hole held by the other",
                    ("peg_main", "hole_main")),
}


class RobosuiteBimanual(RobosuiteSuite):
    """Contact-rich two-arm tasks (the paper's ALOHA experiments), each in its own scene."""

    name = "robosuite-bimanual"
    version = "1"
    max_steps = 400
    action_dim = 14
    demo_noise_dims = (0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12)  # both arms' OSC deltas, not the grippers (6, 13)
    n_arms = 2
    object_slots = 2
    cameras = ("agentview", "frontview", "birdview")
    tasks = tuple(Task(tid, instr, tid) for tid, (_, instr, _) in BIMANUAL_TASKS.items())
    env_classes = {tid: BimanualEnv for tid in BIMANUAL_TASKS}
