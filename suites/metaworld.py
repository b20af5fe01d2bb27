"""Metaworld suites (docs/suites-metaworld.md): ``metaworld-mt10`` and the language-needed ``metaworld-goal``.

Metaworld is imported lazily, inside the methods that need a simulator, so building a suite object
(for listing tasks, hashing configs, reading the cache) costs nothing and works without the extra.

Both suites use metaworld 3.1.1's v3 environment classes directly (``metaworld.env_dict.
ALL_V3_ENVIRONMENTS``; no ``metaworld.MT10`` benchmark object, which takes seconds to build) and
force each episode's variation ("rand_vec": object and goal positions) through
``env.set_task(Task(...))``. The rand_vec of episode start (env_seed, init_index) is drawn from
``np.random.default_rng([env_seed, init_index])``, so starts are pure functions of the seeds that
``Suite.eval_init`` / ``Suite.demo_init`` hand out (disjoint "eval"/"demo" namespaces).

``metaworld-goal`` groups tasks whose initial *policy* observations are identical (only the
instruction tells them apart): the group shares one rand_vec per start, goals are hidden where they
differ between the tasks of a group, and the faucet handle feature is replaced by one common to
both faucet tasks. Scripted experts always read the full, unmasked state.
"""
from __future__ import annotations

import pickle
import time
from dataclasses import dataclass

import numpy as np

from .base import (
    Episode,
    SelfCheckError,
    Suite,
    Task,
    checked_action,
    scripted_demos,
    stable_seed,
)

try:  # gymnasium is a core dependency of the harness; metaworld is not
    import gymnasium as gym
except ImportError as e:  # pragma: no cover - core dependency
    raise ImportError("suites.metaworld needs gymnasium: pip install gymnasium") from e

DEMO_TAIL_STEPS = 10  # demos keep this many steps after the first success
MW_MAX_PATH_LENGTH = 500  # metaworld truncates (and then refuses to step) at 500 steps


def _import_metaworld(suite_name: str):
    """(ALL_V3_ENVIRONMENTS, ENV_POLICY_MAP, Task) from metaworld, or a one-line ImportError."""
    try:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS
        from metaworld.policies import ENV_POLICY_MAP
        from metaworld.types import Task as MWTask
    except ImportError as e:
        raise ImportError(
            f"{suite_name} needs Metaworld: pip install -c constraints-cpu.txt -e '.[metaworld]' ({e})"
        ) from e
    return ALL_V3_ENVIRONMENTS, ENV_POLICY_MAP, MWTask


# ---- task tables ----------------------------------------------------------------------------------
MT10_TASKS: tuple[tuple[str, str], ...] = (
    ("reach", "reach the goal with the gripper"),
    ("push", "push the puck to the goal"),
    ("pick-place", "pick up the puck and place it at the goal"),
    ("door-open", "open the door"),
    ("drawer-open", "open the drawer"),
    ("drawer-close", "close the drawer"),
    ("button-press-topdown", "press the button down from the top"),
    ("peg-insert-side", "insert the peg into the hole from the side"),
    ("window-open", "slide the window open"),
    ("window-close", "slide the window closed"),
)

# Metaworld's reset_model re-draws the rand_vec while these hold; with a frozen rand_vec that would
# loop forever, so our sampler applies the same rejection (same thresholds as the metaworld source).
_REJECT_MIN_XY_DIST = {"reach": 0.15, "push": 0.15, "pick-place": 0.15, "peg-insert-side": 0.1}


@dataclass(frozen=True)
class _Group:
    """A metaworld-goal group: its tasks, how their shared start is drawn, and what is masked."""

    name: str
    tasks: tuple[tuple[str, str], ...]  # (task id, instruction)
    # shared rand_vec: drawn uniformly from [low, high], a box inside every task's reset space
    low: tuple[float, ...] | None = None
    high: tuple[float, ...] | None = None
    # per-task constant rand_vec (used when the tasks' spaces do not intersect: plate)
    fixed: dict | None = None
    mask_goal: bool = False  # zero obs[36:39]
    faucet_feature: bool = False  # replace obs[4:7] (and its copy obs[22:25]) by the handle-end midpoint
    # the object's start is shifted by U(-jitter, jitter) in x and y (m) from metaworld's fixed start,
    # the same shift for every task of the group (plate: metaworld varies only the hidden goal, so
    # without it every episode would start from one state and evaluation starts would equal demo starts)
    jitter: float = 0.0


GOAL_GROUPS: tuple[_Group, ...] = (
    # Same puck and goal ranges in both envs; the goal stays visible (it is the only place the target
    # appears) and is the same point in both tasks.
    _Group(
        "reach-pick-place",
        (("reach", "move the gripper to the goal"),
         ("pick-place", "pick up the puck and place it at the goal")),
        low=(-0.1, 0.6, 0.02, -0.1, 0.8, 0.05), high=(0.1, 0.7, 0.02, 0.1, 0.9, 0.3),
    ),
    # Same button-box range; the wall is not in the state, the hole (goal) is the same point.
    _Group(
        "button-topdown",
        (("button-press-topdown", "press the button down from the top with the gripper closed"),
         ("button-press-topdown-wall", "reach past the wall and press the button down with the gripper open")),
        low=(-0.1, 0.8, 0.115), high=(0.1, 0.9, 0.115),
    ),
    # Metaworld starts the plate at one fixed spot in both tasks and only varies the goal, in
    # disjoint regions (ahead vs. to the left). The goal is hidden, so it is held at the centre of
    # each task's range: a varying hidden goal would cap any policy's success (plate-slide's goal
    # x spans 0.2 m against a 0.07 m success radius). The plate's start is jittered by up to 3 cm
    # instead (suite version 2), so that starts differ between episodes and from the demos' starts.
    _Group(
        "plate-slide",
        (("plate-slide", "slide the plate forward into the goal"),
         ("plate-slide-side", "slide the plate sideways to the left into the goal")),
        fixed={"plate-slide": (0.0, 0.6, 0.0, 0.0, 0.875, 0.0),
               "plate-slide-side": (0.0, 0.6, 0.0, -0.275, 0.6, 0.0)},
        mask_goal=True, jitter=0.03,
    ),
    # Same XML; faucet-open's base range lies inside faucet-close's, so it is the common range.
    # The goals (handle end turned right / left) differ, so they are hidden; the tasks report
    # different handle sites (3 cm apart), replaced by their midpoint, which both share.
    _Group(
        "faucet",
        (("faucet-open", "open the faucet by turning the handle"),
         ("faucet-close", "close the faucet by turning the handle")),
        low=(-0.05, 0.8, 0.0), high=(0.05, 0.85, 0.0),
        mask_goal=True, faucet_feature=True,
    ),
)


# ---- success criteria, evaluated on the current simulator state --------------------------------------
_BUTTONS = ("button-press-topdown", "button-press-topdown-wall")
_RADIUS = {"reach": 0.05, "pick-place": 0.07, "plate-slide": 0.07, "plate-slide-side": 0.07,
           "faucet-open": 0.07, "faucet-close": 0.07}


def _goal_distance(task_id: str, mw, goals: dict[str, np.ndarray]) -> float:
    """The distance metaworld's success check of ``task_id`` thresholds (``_RADIUS``), on ``mw``'s
    current state: hand to goal (reach), object to goal (pick-place, plate), handle end to goal (faucet)."""
    if task_id == "reach":
        return float(np.linalg.norm(mw.tcp_center - goals["reach"]))
    if task_id == "pick-place":
        return float(np.linalg.norm(mw.get_body_com("obj") - goals["pick-place"]))
    if task_id in ("plate-slide", "plate-slide-side"):
        return float(np.linalg.norm(mw.data.geom("puck").xpos - goals[task_id]))
    if task_id == "faucet-open":
        handle = mw._get_site_pos("handleStartOpen") + np.array([-0.04, 0.0, 0.02])
        return float(np.linalg.norm(handle - goals["faucet-open"]))
    if task_id == "faucet-close":
        handle = mw._get_site_pos("handleStartClose") + np.array([0.0, 0.0, -0.01])
        return float(np.linalg.norm(handle - goals["faucet-close"]))
    raise KeyError(f"no goal distance for {task_id!r}")


def _criterion(task_id: str, mw, goals: dict[str, np.ndarray]) -> bool:
    """Whether ``task_id``'s metaworld success check holds on ``mw``'s current state (reimplemented
    from metaworld 3.1.1's evaluate_state so a sibling task's check can run in this env).
    ``goals`` maps each group task to its goal for this episode start."""
    if task_id in _BUTTONS:
        button_top = mw.get_body_com("button")[2] + 0.193
        return bool(abs(mw._get_site_pos("hole")[2] - button_top) <= 0.024)
    if task_id not in _RADIUS:
        raise KeyError(f"no success criterion for {task_id!r}")
    return _goal_distance(task_id, mw, goals) <= _RADIUS[task_id]


# How a metaworld-goal episode "engages" the instructed task's target (EpisodeSummary.engaged: failed,
# never wrong_task). Where the tasks of a group move the same object (plate, faucet), moving it is not
# enough (the sibling's motion moves it too): it must have covered at least half of the way from its
# start to the INSTRUCTED task's success region.
_ENGAGE_BY_PROGRESS = ("plate-slide", "plate-slide-side", "faucet-open", "faucet-close")
PROGRESS_FRACTION = 0.5


def _group_goals(group: _Group, vec: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each group task's goal (what metaworld's _target_pos would be) for the per-task rand_vecs."""
    out = {}
    for tid, _ in group.tasks:
        v = vec[tid]
        if tid in ("reach", "pick-place", "plate-slide", "plate-slide-side"):
            out[tid] = np.asarray(v[3:6], dtype=np.float64)
        elif tid == "faucet-open":
            out[tid] = v + np.array([0.175, 0.0, 0.125])
        elif tid == "faucet-close":
            out[tid] = v + np.array([-0.175, 0.0, 0.125])
        else:  # button: the hole site, the same point in both tasks; the criterion reads it directly
            out[tid] = np.zeros(3)
    return out


# ---- the gymnasium env --------------------------------------------------------------------------------
class MetaworldEnv(gym.Env):
    """One metaworld task under the harness env contract (suites/base.py).

    Extra, harness-facing attributes: ``mw`` (the raw metaworld env), ``full_obs`` (the unmasked
    39-d state), ``expert_action(as_task=None)`` (the scripted expert's action on the full state;
    ``as_task`` runs a sibling task's expert, fed the state as that task's env would show it)."""

    metadata = {"render_modes": []}

    def __init__(self, suite: "_MetaworldSuite", task_id: str):
        all_envs, policy_map, mw_task_cls = _import_metaworld(suite.name)
        self.suite = suite
        self.task_id = task_id
        self.env_name = f"{task_id}-v3"
        self._group = suite._group_of(task_id)
        self._env_cls = all_envs[self.env_name]
        self._mw_task_cls = mw_task_cls
        self._policy_map = policy_map
        self.mw = self._env_cls()
        self.mw.max_path_length = MW_MAX_PATH_LENGTH
        self._experts: dict[str, object] = {}
        self._check_spaces()
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (suite.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (suite.action_dim,), np.float32)
        self.full_obs: np.ndarray | None = None
        self._goals: dict[str, np.ndarray] = {}
        self._feature_prev: np.ndarray | None = None
        self._obj_start: np.ndarray | None = None
        self._dist_start: float | None = None
        self._steps = 0

    @property
    def _mujoco(self):
        """The mujoco module (a property, not an attribute: an env must deep-copy, harness/stages/ceiling.py)."""
        import mujoco

        return mujoco

    # -- variations -------------------------------------------------------------------------------
    def _check_spaces(self) -> None:
        """The shared/fixed rand_vecs must lie in this env's own reset space (metaworld's ranges)."""
        space = self.mw._random_reset_space
        g = self._group
        if g is None:
            return
        if g.fixed is not None:
            lo = hi = np.asarray(g.fixed[self.task_id])
        else:
            lo, hi = np.asarray(g.low), np.asarray(g.high)
        if lo.shape != space.low.shape or np.any(lo < space.low - 1e-9) or np.any(hi > space.high + 1e-9):
            raise RuntimeError(
                f"{self.suite.name}: group {g.name!r} start box [{lo}, {hi}] is not inside "
                f"{self.env_name}'s reset space [{space.low}, {space.high}] (metaworld version changed?)"
            )

    def rand_vecs(self, seed: int, init_index: int) -> dict[str, np.ndarray]:
        """The rand_vec of every task of this task's group (just this task on mt10) for one start."""
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(init_index)])
        g = self._group
        if g is None:
            space = self.mw._random_reset_space
            low, high = space.low, space.high
            tids = (self.task_id,)
        elif g.fixed is not None:
            return {tid: np.asarray(g.fixed[tid], dtype=np.float64) for tid, _ in g.tasks}
        else:
            low, high = np.asarray(g.low), np.asarray(g.high)
            tids = tuple(t for t, _ in g.tasks)
        min_d = max(_REJECT_MIN_XY_DIST.get(t, 0.0) for t in tids)
        for _ in range(1000):
            vec = rng.uniform(low, high).astype(np.float64)
            if min_d == 0.0 or np.linalg.norm(vec[0:2] - vec[3:5]) >= min_d:
                return {t: vec.copy() for t in tids}
        raise RuntimeError(f"{self.env_name}: no rand_vec passing metaworld's rejection in 1000 draws")

    # -- observations -----------------------------------------------------------------------------
    def _faucet_feature(self) -> np.ndarray:
        mw = self.mw
        mid = 0.5 * (mw._get_site_pos("handleStartOpen") + mw._get_site_pos("handleStartClose"))
        return mid + np.array([0.0, 0.0, -0.01])

    def _policy_obs(self, full: np.ndarray, reset: bool) -> np.ndarray:
        obs = np.array(full, dtype=np.float64)
        g = self._group
        if g is not None and g.faucet_feature:
            feat = self._faucet_feature()
            prev = feat if reset else self._feature_prev
            obs[4:7] = feat
            obs[22:25] = prev
            self._feature_prev = feat
        if g is not None and g.mask_goal:
            obs[36:39] = 0.0
        return obs.astype(np.float32)

    def _info(self, mw_info: dict | None) -> dict:
        mw = self.mw
        full = self.full_obs
        if self._group is None:
            success = bool(mw_info is not None and mw_info["success"] > 0)
            achieved = (self.task_id,) if success else ()
        else:
            achieved = tuple(t for t, _ in self._group.tasks if _criterion(t, mw, self._goals))
            success = self.task_id in achieved
            if mw_info is not None and success != bool(mw_info["success"] > 0):
                raise SelfCheckError(
                    f"{self.env_name}: reimplemented success check ({success}) disagrees with "
                    f"metaworld's ({mw_info['success']}) at step {self._steps}"
                )
        if self.task_id == "reach":  # no object to touch: engaged = the hand came near the goal
            engaged = bool(np.linalg.norm(mw.tcp_center - np.asarray(mw._target_pos)) <= 0.1)
        elif self._group is not None and self.task_id in _ENGAGE_BY_PROGRESS:
            r = _RADIUS[self.task_id]
            engaged = _goal_distance(self.task_id, mw, self._goals) <= r + (1 - PROGRESS_FRACTION) * (self._dist_start - r)
        else:  # the task's object (obs[4:7], full state) moved more than 1 cm from its start
            engaged = bool(np.linalg.norm(full[4:7] - self._obj_start) > 0.01)
        return {
            "success": success,
            "achieved": achieved,
            "engaged": engaged or success,
            "ee_pos": tuple(float(x) for x in full[0:3]),
            "qpos": np.array(mw.data.qpos[:7], dtype=np.float64),
        }

    # -- gymnasium API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        init_index = int((options or {}).get("init_index", 0))
        seed = 0 if seed is None else int(seed)
        vecs = self.rand_vecs(seed, init_index)
        data = dict(rand_vec=vecs[self.task_id], env_cls=self._env_cls, partially_observable=False)
        self.mw.set_task(self._mw_task_cls(env_name=self.env_name, data=pickle.dumps(data)))
        self.mw.reset()
        if self._group is not None and self._group.jitter > 0:
            shift = np.random.default_rng([seed & 0xFFFFFFFF, init_index, 1]).uniform(
                -self._group.jitter, self._group.jitter, size=2)
            self.mw._set_obj_xyz(shift)  # the object's slide joints (plate tasks: qpos[9:11])
            self._mujoco.mj_forward(self.mw.model, self.mw.data)
            self.mw.obj_init_pos = np.array(self.mw._get_pos_objects(), dtype=np.float64)
        # Metaworld builds the reset observation without a final mj_forward in some envs (faucet-open
        # but not faucet-close), which leaves the hand one physics substep stale and makes identical
        # states read differently. Recompute it from fresh kinematics (mj_forward integrates nothing).
        self._mujoco.mj_forward(self.mw.model, self.mw.data)
        cur = self.mw._get_curr_obs_combined_no_goal()
        self.mw._prev_obs = cur.copy()
        full = np.hstack((cur, cur, self.mw._get_pos_goal()))
        self.full_obs = np.asarray(full, dtype=np.float64)
        self._steps = 0
        self._obj_start = self.full_obs[4:7].copy()
        if self._group is not None:
            self._goals = _group_goals(self._group, vecs)
            if self.task_id in _ENGAGE_BY_PROGRESS:
                self._dist_start = _goal_distance(self.task_id, self.mw, self._goals)
        obs = self._policy_obs(self.full_obs, reset=True)
        return obs, self._info(None)

    def step(self, action):
        if self.full_obs is None:
            raise RuntimeError(f"{self.env_name}: call reset() before step()")
        a = checked_action(action, self.suite.action_dim, self.env_name)
        full, reward, terminated, truncated, mw_info = self.mw.step(a)
        self._steps += 1
        if not np.all(np.isfinite(full)):
            raise RuntimeError(f"{self.env_name}: simulation diverged (non-finite state) at step {self._steps}")
        self.full_obs = np.asarray(full, dtype=np.float64)
        obs = self._policy_obs(self.full_obs, reset=False)
        return obs, float(reward), bool(terminated), bool(truncated), self._info(mw_info)

    def expert_action(self, as_task: str | None = None) -> np.ndarray:
        """The scripted expert's action (float32, clipped to [-1, 1]) on the full state. ``as_task``
        (a task of the same group) runs that task's expert on the state as its env would report it."""
        tid = as_task or self.task_id
        if tid not in self._experts:
            self._experts[tid] = self._policy_map[f"{tid}-v3"]()
        obs = self.full_obs.copy()
        if tid != self.task_id:
            if self._group is None or tid not in dict(self._group.tasks):
                raise KeyError(f"{tid!r} is not in {self.task_id!r}'s group")
            if tid in self._goals and tid not in _BUTTONS:
                obs[36:39] = self._goals[tid]
            if tid in ("faucet-open", "faucet-close"):
                site = "handleStartOpen" if tid == "faucet-open" else "handleStartClose"
                obs[4:7] = self.mw._get_site_pos(site) + np.array([0.0, 0.0, -0.01])
        return np.clip(np.asarray(self._experts[tid].get_action(obs), dtype=np.float32), -1.0, 1.0)

    def render(self, size: int = 128, camera: str = "corner2") -> np.ndarray:
        """(size, size, 3) uint8 image from ``camera`` with the settings that are fast on llvmpipe
        (no shadows, reflections or MSAA: notes/metaworld-and-aloha.md §1.6), un-rotated (metaworld's
        corner cameras come out turned 180°). Rendering changes no physics."""
        mj = self._mujoco
        if getattr(self, "_renderer", None) is None or self._renderer[1] != (size, camera):
            self.mw.model.vis.quality.offsamples = 0
            self.mw.model.vis.quality.shadowsize = 0
            self._renderer = (mj.Renderer(self.mw.model, size, size), (size, camera))
        r = self._renderer[0]
        r.update_scene(self.mw.data, camera=camera)
        r.scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = 0
        r.scene.flags[mj.mjtRndFlag.mjRND_REFLECTION] = 0
        return np.ascontiguousarray(r.render()[::-1, ::-1])

    def close(self):
        if getattr(self, "_renderer", None) is not None:
            self._renderer[0].close()
            self._renderer = None
        self.mw.close()


# ---- suites --------------------------------------------------------------------------------------------
class _MetaworldSuite(Suite):
    obs_dim = 39
    action_dim = 4
    positions = (0, (4, 11, 36))  # hand; the first and second object's positions and the goal (this frame's)
    extra = "metaworld"
    cameras = ("corner2", "corner", "topview", "behindGripper")
    version = "1"
    simulator_packages = ("mujoco", "metaworld")
    control_dt = 0.0125  # metaworld: frame_skip 5 x timestep 0.0025 s (checked against env.dt in tests)

    def _group_of(self, task_id: str) -> _Group | None:
        return None

    def make_env(self, task_id: str) -> MetaworldEnv:
        self.task(task_id)  # KeyError for unknown ids
        return MetaworldEnv(self, task_id)

    def demonstrator(self, env: MetaworldEnv, task_id: str, env_seed: int) -> "EnvExpert":
        return EnvExpert(env)

    def generate_demos(self, n_per_task: int, seed: int, progress: bool = True, resume=None,
                       tasks=None) -> list[Episode]:
        """``n_per_task`` successful expert demos per task (``tasks``, default all) from ``demo_init`` starts
        (``scripted_demos``; ``resume`` goes on from a smaller run), each cut ``DEMO_TAIL_STEPS`` steps after
        its first success."""

        def attempt(env, tid, env_seed, k):
            ep = _expert_rollout(env, env_seed, k, self.max_steps, tail=DEMO_TAIL_STEPS)
            if ep["success_step"] is None:
                return None
            return Episode(tid, ep["obs"], ep["actions"], True, start=(env_seed, k))

        return scripted_demos(self, n_per_task, seed, attempt, progress=progress, tasks=tasks, resume=resume)


class EnvExpert:
    """The demonstrator of an env that carries its own (``env.expert_action()``, as the demos use it);
    None once ``env.expert_finished`` holds, for envs that have that flag."""

    def __init__(self, env):
        self.env = env

    def act(self):
        return None if getattr(self.env, "expert_finished", False) else self.env.expert_action()


def _expert_rollout(env: MetaworldEnv, env_seed: int, init_index: int, max_steps: int,
                    tail: int | None = None, as_task: str | None = None) -> dict:
    """Roll the expert out for up to ``max_steps``; with ``tail`` stop ``tail`` steps after the first
    success. Returns policy obs / actions (float32), the first success step (1-based count of
    actions taken, or None) and every task achieved at some step."""
    obs, info = env.reset(seed=env_seed, options={"init_index": init_index})
    obs_list, act_list = [], []
    success_step = None
    achieved: set[str] = set(info["achieved"])
    engaged = False
    for t in range(max_steps):
        a = env.expert_action(as_task)
        obs_list.append(obs)
        act_list.append(a)
        obs, _, _, truncated, info = env.step(a)
        achieved.update(info["achieved"])
        engaged = engaged or info["engaged"]
        if info["success"] and success_step is None:
            success_step = t + 1
        if tail is not None and success_step is not None and t + 1 >= success_step + tail:
            break
        if truncated:
            break
    return {
        "obs": np.asarray(obs_list, dtype=np.float32),
        "actions": np.asarray(act_list, dtype=np.float32),
        "success_step": success_step,
        "achieved": achieved,
        "engaged": engaged,
        "steps": len(act_list),
    }


class MetaworldMT10(_MetaworldSuite):
    """The ten MT10 tasks, 39-d state with the goal visible, one instruction per task."""

    name = "metaworld-mt10"
    version = "1"
    max_steps = 300
    tasks = tuple(Task(tid, instr) for tid, instr in MT10_TASKS)


class MetaworldGoal(_MetaworldSuite):
    """Language-needed suite: within a group every task starts from the same policy observation."""

    name = "metaworld-goal"
    version = "2"  # 2: plate starts jittered; wrong_task needs an unengaged instructed target
    max_steps = 200
    tasks = tuple(Task(tid, instr, g.name) for g in GOAL_GROUPS for tid, instr in g.tasks)
    # measured with each task's sibling expert (docs/suites-metaworld.md): reach succeeds when pick-place
    # is done instead, and the two button tasks share one success check
    language_tasks = ("pick-place", "plate-slide", "plate-slide-side", "faucet-open", "faucet-close")

    # Starts are keyed by the *group*, not the task: episode i of every task of a group starts from
    # the same state (paired evaluation, paired demos), still in disjoint "eval" / "demo" namespaces.
    def eval_init(self, task_id: str, episode_index: int) -> tuple[int, int]:
        group = self._group_of(task_id).name
        return stable_seed(self.seed_name, self.version, "eval", group, episode_index), episode_index

    def demo_init(self, task_id: str, demo_index: int, seed: int) -> tuple[int, int]:
        group = self._group_of(task_id).name
        return stable_seed(self.seed_name, self.version, "demo", seed, group, demo_index), demo_index

    def _group_of(self, task_id: str) -> _Group:
        for g in GOAL_GROUPS:
            if task_id in dict(g.tasks):
                return g
        raise KeyError(task_id)


def expert_success(suite: _MetaworldSuite, n_episodes: int, progress: bool = False,
                   details: bool = False) -> dict:
    """Success rate (success at any step within ``suite.max_steps``) of each task's scripted expert
    on evaluation starts ``suite.eval_init(task, 0..n_episodes-1)``. With ``details`` each value is
    a dict with the rate, mean/max first-success step and rollout steps per second."""
    out: dict = {}
    for task in suite.tasks:
        env = suite.make_env(task.id)
        try:
            steps_ok, total_steps, t0 = [], 0, time.perf_counter()
            for i in range(n_episodes):
                env_seed, k = suite.eval_init(task.id, i)
                ep = _expert_rollout(env, env_seed, k, suite.max_steps)
                total_steps += ep["steps"]
                if ep["success_step"] is not None:
                    steps_ok.append(ep["success_step"])
            dt = time.perf_counter() - t0
        finally:
            env.close()
        rate = len(steps_ok) / n_episodes
        if details:
            out[task.id] = {
                "success": rate,
                "first_success_mean": float(np.mean(steps_ok)) if steps_ok else None,
                "first_success_max": int(max(steps_ok)) if steps_ok else None,
                "steps_per_s": total_steps / dt,
            }
        else:
            out[task.id] = rate
        if progress:
            print(f"{suite.name} {task.id}: {rate:.2f}", flush=True)
    return out


def cross_expert_outcomes(suite: MetaworldGoal, n_episodes: int) -> dict[tuple[str, str], dict[str, int]]:
    """For each ordered pair (task, sibling) of a metaworld-goal group: run the *sibling's* expert in
    the task's env on its evaluation starts and count ``suite.outcome`` classes. Shows what following
    the wrong instruction does (``wrong_task`` where the criteria differ)."""
    from .base import EpisodeSummary

    out = {}
    for task in suite.tasks:
        g = suite._group_of(task.id)
        env = suite.make_env(task.id)
        try:
            for sib, _ in g.tasks:
                if sib == task.id:
                    continue
                counts: dict[str, int] = {}
                for i in range(n_episodes):
                    env_seed, k = suite.eval_init(task.id, i)
                    ep = _expert_rollout(env, env_seed, k, suite.max_steps, as_task=sib)
                    s = EpisodeSummary(success=ep["success_step"] is not None, achieved=ep["achieved"],
                                       engaged=ep["engaged"], steps=ep["steps"])
                    o = suite.outcome(task.id, s)
                    counts[o] = counts.get(o, 0) + 1
                out[(task.id, sib)] = counts
        finally:
            env.close()
    return out
