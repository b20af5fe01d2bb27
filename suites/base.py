"""What every suite provides: tasks with instructions, gymnasium envs, demos, fixed initial states,
and an outcome classifier (DESIGN.md §3).

Env contract (every suite's gymnasium env follows it, so the evaluator treats all suites alike):

- ``reset(seed=env_seed, options={"init_index": k})`` puts the env in the k-th fixed initial state of
  its task; the same (seed, k) always gives the same episode start.
- observations are flat float32 vectors of length ``suite.obs_dim`` (what the *policy* sees; suites
  that hide information mask it here, and their scripted experts read the full state internally);
- actions are float vectors of length ``suite.action_dim``;
- ``info["success"]`` (bool) is the suite's success check at this step; ``info["achieved"]`` (tuple of
  task ids, may be empty) lists every task of the suite whose success check holds at this step, so a
  ``wrong_task`` outcome can be told apart; ``info["engaged"]`` (bool, optional) says the instructed
  task's own target was engaged (moved toward its goal, grasped): such an episode is ``failed``, not
  ``timeout``, and never ``wrong_task``; ``info["grasped"]`` (tuple of task ids, optional) lists the
  tasks whose own target object the gripper holds at this step (holding a sibling's object while the
  instructed target was never engaged is ``wrong_task``); ``info["ee_pos"]`` (3 floats, optional)
  and ``info["qpos"]`` (optional) feed the smoothness metrics.
"""
from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

OUTCOMES = ("success", "wrong_task", "missed_grasp", "failed", "timeout", "sim_error")


class DemoFileError(ValueError):
    """A demonstration file that cannot be used: the message names the file and the problem (one line).
    Lives here, with the suite interface, so the pipeline reports any suite's file errors alike."""

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), " ".join(str(problem).split())
        super().__init__(f"{self.path}: {self.problem}")


class SelfCheckError(AssertionError):
    """A harness self-check inside a suite failed (e.g. a reimplemented success check disagrees with the
    simulator's own). This is a bug in the harness, never an episode outcome: the evaluator lets it raise."""


@dataclass(frozen=True)
class Task:
    """One task of a suite: its id, the English instruction the policy is given, and its group
    (tasks of one group start from the same observations in language-needed suites)."""

    id: str
    instruction: str
    group: str = ""


@dataclass
class Episode:
    """One demonstration: T steps of policy observations and the actions the expert took."""

    task_id: str
    obs: np.ndarray  # (T, obs_dim) float32
    actions: np.ndarray  # (T, action_dim) float32
    success: bool = True
    start: tuple[int, int] | None = None  # (env seed, init index) it started from: replaying renders its frames
    frame0: int | None = None  # index of its first frame in an image store (harness/stages/data.py), when loaded
    source: str | None = None  # recorded demos: where in the files it came from ("file::demo_3"), for its frames


@dataclass
class EpisodeSummary:
    """What the evaluator saw over one rollout, enough for ``Suite.outcome``."""

    success: bool = False  # the suite's success check held at some step
    achieved: set[str] = field(default_factory=set)  # every task achieved at some step
    engaged: bool = False  # the right target was touched at some step
    grasped: set[str] = field(default_factory=set)  # every task whose target object was held at some step
    sim_error: bool = False
    steps: int = 0

    def add(self, info: dict) -> None:
        """Fold one step's ``info`` (the env contract above) into the summary (``steps`` aside)."""
        self.achieved.update(info.get("achieved", ()))
        self.grasped.update(info.get("grasped", ()))
        self.engaged |= bool(info.get("engaged", False))
        self.success |= bool(info.get("success", False))


def checked_action(action, dim: int, who: str) -> np.ndarray:
    """``action`` as a float64 vector clipped to [-1, 1]; a ValueError naming ``who`` when it does not
    have ``dim`` values or is not finite (every suite's ``step`` starts with it)."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (dim,):
        raise ValueError(f"{who}: action must have {dim} values, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{who}: non-finite action {a}")
    return np.clip(a, -1.0, 1.0)


def check_diverged(data, who: str, step: int) -> None:
    """RuntimeError (the evaluator's ``sim_error``) when MuJoCo ``data`` holds a non-finite state."""
    if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
        raise RuntimeError(f"{who}: simulation diverged (non-finite state) at step {step}")


def stable_seed(*parts: object) -> int:
    """A 31-bit seed that is a pure function of its parts (no Python hash randomisation)."""
    text = "\x1f".join(str(p) for p in parts)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little") & 0x7FFFFFFF


def max_demo_attempts(n_per_task: int) -> int:
    """Rollouts a task's demonstrator may take to reach ``n_per_task`` successes: enough for one that
    succeeds on about a fifth of its starts (failed attempts only cost time; the demos a successful run
    produces do not depend on the cap). 6n + 20 since 2026-12-18: LIBERO's top-drawer script under DART
    noise succeeds on 20 % of its starts (45 of 50 demos in 4n + 20 = 220 attempts)."""
    return 6 * n_per_task + 20


def dart_action(action: np.ndarray, sigma: float, dims: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """The action a DART demo executes (Laskey et al. 2017, "DART: Noise Injection for Robust Imitation
    Learning"): ``action`` plus N(0, sigma^2) on ``dims``, clipped to [-1, 1]. The demo records ``action``,
    the demonstrator's own choice at the state it reached, so the policy learns to recover from the
    errors it will make; the noise is never in a training target."""
    out = np.array(action, dtype=np.float64, copy=True)
    idx = list(dims)
    out[idx] = np.clip(out[idx] + sigma * rng.standard_normal(len(idx)), -1.0, 1.0)
    return out.astype(np.asarray(action).dtype)


def scripted_demos(suite: "Suite", n_per_task: int, seed: int, attempt, progress: bool = True,
                   tasks=None, resume: dict[str, tuple[list[Episode], int]] | None = None) -> list[Episode]:
    """``n_per_task`` successful scripted demos of each task (``tasks``, default all) from the suite's
    ``demo_init`` starts, the one loop every suite's ``generate_demos`` runs. ``attempt(env, task_id,
    env_seed, init_index)`` rolls the demonstrator out once and returns an ``Episode``, or None when it
    failed; a failed attempt moves on to the next start. ``suite.demo_attempts`` records each task's
    attempts (``harness demos`` prints the rates); a task needing more than ``max_demo_attempts(n)``
    attempts raises RuntimeError naming the task, its rate and the fixes.

    ``resume``: {task: (its first demos, the attempts they took)} from a smaller run of the same (suite,
    version, seed, noise), e.g. a cached n = 50 when n = 100 is asked for; each task goes on from that
    attempt, so the result equals a fresh run's (every attempt is a pure function of its start)."""
    from tqdm import tqdm

    tasks = tuple(tasks or suite.task_ids)
    episodes: list[Episode] = []
    suite.demo_attempts = {}
    resumed = sum(len((resume or {}).get(t, ((),))[0]) for t in tasks)
    bar = tqdm(total=n_per_task * len(tasks), initial=resumed, desc=f"demos {suite.name}", disable=not progress)
    try:
        for tid in tasks:
            done, idx = (resume or {}).get(tid, ([], 0))
            if len(done) >= n_per_task:
                raise ValueError(f"resume holds {len(done)} demos of {tid!r}, not fewer than the {n_per_task} asked for")
            episodes.extend(done)  # counted in the bar's start (``initial``), not in its rate
            got = len(done)
            env = suite.make_env(tid)
            try:
                while got < n_per_task:
                    if idx >= max_demo_attempts(n_per_task):
                        raise RuntimeError(
                            f"{suite.name}: the demonstrator reached only {got}/{n_per_task} successful demos of "
                            f"{tid!r} in {idx} attempts ({100 * got / idx:.0f} % of its starts); ask for fewer "
                            f"(--set data.n_demos={max(1, got)}) or supply recorded demos (--set data.demos=PATH)")
                    env_seed, k = suite.demo_init(tid, idx, seed)
                    ep = attempt(env, tid, env_seed, k)
                    idx += 1
                    if ep is not None:
                        episodes.append(ep)
                        got += 1
                        bar.update(1)
                suite.demo_attempts[tid] = idx
            finally:
                env.close()
    finally:
        bar.close()
    return episodes


class Suite(ABC):
    """A versioned set of tasks. Bump ``version`` whenever anything that changes episodes changes
    (assets, success check, initial states, max steps, observation masking, camera settings)."""

    name: str
    version: str
    max_steps: int
    obs_dim: int
    action_dim: int
    tasks: tuple[Task, ...]
    extra: str | None = None  # pip extra that provides the simulator, for error messages
    control_dt: float = 0.0125  # seconds per env step (the rate of the jerk metrics)
    # (H, n_exec): the action-chunk length and the actions run open loop before replanning, in env steps,
    # that data.horizon = 0 and eval.n_exec = 0 resolve to (harness/protocol/config.py suite_timing). In seconds of
    # control they are H * control_dt and n_exec * control_dt; docs/protocol.md gives each suite's choice.
    chunk: tuple[int, int] = (16, 8)
    # what text.scale = "" resolves to (harness/protocol/config.py suite_text_scale): "none", the encoder's
    # vectors as they are, or "standard", the suite's instruction vectors centred at unit rms (docs/protocol.md)
    text_scale: str = "none"
    cameras: tuple[str, ...] = ()  # cameras its envs can render (the first is the default); () = none
    native_cameras: bool = False  # make_env(task, cameras=, image_size=) returns image observations itself
    default_cameras: tuple[str, ...] = ()  # what obs.cameras = "" names (() = the first camera)
    # the observation vectors its envs can give (obs.mode's vector: "state" = obs_dim, the suite's own;
    # "proprio" = a standard proprioception of ``vector_dims["proprio"]`` values, LIBERO's 8-d)
    vectors: tuple[str, ...] = ("state",)
    # the layouts of recorded demonstrations ``data.demos`` may name ("hdf5", "lerobot"); () = none
    recorded_layouts: tuple[str, ...] = ()
    # where 3-d positions sit in the "state" vector, for ``obs.features = "relative"`` (harness/stages/data.py
    # ObsFeatures: each point's position minus the hand's joins the observation): (the hand's offset, the
    # offsets of the objects', fixtures' or goals' positions); None = not declared (the feature is refused)
    positions: tuple[int, tuple[int, ...]] | None = None
    # named blocks of the "state" vector, (name, offset, length), that ``obs.drop`` may leave out of what the
    # policy observes (harness/stages/data.py ObsFeatures); () = none declared
    state_blocks: tuple[tuple[str, int, int], ...] = ()
    # the tasks where only the instruction decides success (a policy that does a sibling task fails):
    # claims about language (``harness claims``: CFG cuts wrong-task outcomes) are about these; None =
    # every task (libero-goal: ten tasks in one scene). Not part of the episodes, so no version bump.
    language_tasks: tuple[str, ...] | None = None

    # ---- tasks ---------------------------------------------------------------------------------
    def task(self, task_id: str) -> Task:
        for t in self.tasks:
            if t.id == task_id:
                return t
        raise ValueError(f"suite {self.name!r} has no task {task_id!r}; tasks: {', '.join(self.task_ids)}")

    @property
    def task_ids(self) -> tuple[str, ...]:
        return tuple(t.id for t in self.tasks)

    # ---- initial states --------------------------------------------------------------------------
    def eval_init(self, task_id: str, episode_index: int) -> tuple[int, int]:
        """(env seed, initial-state index) of evaluation episode ``episode_index`` of ``task_id``.

        A pure function of (suite, version, task, episode index): independent of batch size, worker
        count and timing. Evaluation starts are drawn from a namespace disjoint from the demos'."""
        seed = stable_seed(self.seed_name, self.version, "eval", task_id, episode_index)
        return seed, episode_index

    def demo_init(self, task_id: str, demo_index: int, seed: int) -> tuple[int, int]:
        """(env seed, initial-state index) of demonstration ``demo_index`` (training namespace)."""
        return stable_seed(self.seed_name, self.version, "demo", seed, task_id, demo_index), demo_index

    # ---- what each suite implements ---------------------------------------------------------------
    @abstractmethod
    def make_env(self, task_id: str):
        """A gymnasium env for ``task_id`` following the env contract in this module's docstring."""

    def make_camera_env(self, task_id: str, cameras: tuple[str, ...] = (), image_size: int = 64,
                        vector: str = "state"):
        """``make_env``, with observations ``{"state": vector, <camera>: uint8 (size, size, 3)}`` when
        ``cameras`` are named (the env's ``render(size=, camera=)`` after every reset and step, unless
        the suite makes image observations itself). ``vector``: which observation vector the env gives
        (one of ``vectors``; a suite with more than "state" makes it itself, ``make_env(vector=)``)."""
        self.check_vector(vector)
        bad = [c for c in cameras if c not in self.cameras]
        if bad:
            raise ValueError(f"suite {self.name!r} has no camera {bad[0]!r}; cameras: {', '.join(self.cameras) or 'none'}")
        if vector != "state":
            return self.make_env(task_id, cameras=tuple(cameras), image_size=image_size, vector=vector)
        if not cameras:
            return self.make_env(task_id)
        if self.native_cameras:
            return self.make_env(task_id, cameras=tuple(cameras), image_size=image_size)
        return CameraObs(self.make_env(task_id), tuple(cameras), image_size)

    def check_vector(self, vector: str) -> None:
        """ValueError (one line) when the suite's envs cannot give the observation vector ``vector``."""
        if vector not in self.vectors:
            raise ValueError(f"suite {self.name!r} has no {vector!r} observation (it gives: {', '.join(self.vectors)}); "
                             f"use obs.mode=state, image or image+state")

    def vector_dim(self, vector: str) -> int:
        """The length of observation vector ``vector`` ("state": ``obs_dim``)."""
        self.check_vector(vector)
        return self.obs_dim if vector == "state" else int(self.vector_dims[vector])

    vector_dims: dict = {}  # noqa: RUF012 - {vector: length} of the vectors other than "state"

    # ---- recorded demonstrations (``data.demos``; suites with ``recorded_layouts``) --------------------
    recorded_reader: str = "1"  # the version of what its reader makes of a file's bytes (names the caches)

    def recorded_demo_files(self, source: str) -> tuple[str, list]:
        """(layout, files in reading order) of a recorded-demo source (a file, folder or glob pattern);
        a source with nothing to read is a ``DemoFileError``. The pipeline hashes these files' content
        into the data keys (``store.recorded_demos``)."""
        raise NotImplementedError(f"suite {self.name!r} reads no recorded demos")

    def load_recorded_demos(self, source: str, layout: str, per_task: int, vector: str = "state",
                            progress: bool = True) -> list[Episode]:
        """At most ``per_task`` episodes of each task from ``source``, in file order, with the observation
        vector ``vector`` (``Episode.source`` says where each came from, for ``recorded_frames``). Every
        problem with a file is a ``DemoFileError`` naming it."""
        raise NotImplementedError(f"suite {self.name!r} reads no recorded demos")

    def recorded_frames(self, source: str, layout: str, cameras: tuple[str, ...], size: int):
        """A callable ``frames(episode) -> {camera: (T, size, size, 3) uint8}`` (upright, the live envs'
        convention) for the episodes ``load_recorded_demos`` gave, called in their order: the files'
        frames, or frames rendered from the files' simulator states where the files hold none at ``size``.
        It may hold simulator envs: call its ``close()`` when done."""
        raise NotImplementedError(f"suite {self.name!r} reads no recorded demos")

    def camera_names(self, requested: str) -> tuple[str, ...]:
        """The cameras an ``obs.cameras`` string names ("" = the default camera); a one-line error otherwise."""
        if not self.cameras:
            raise ValueError(f"suite {self.name!r} renders no images: use obs.mode=state")
        names = tuple(c.strip() for c in requested.split(",") if c.strip()) or self.default_cameras or self.cameras[:1]
        bad = [c for c in names if c not in self.cameras]
        if bad:
            raise ValueError(f"obs.cameras: suite {self.name!r} has no camera {bad[0]!r}; cameras: {', '.join(self.cameras)}")
        return names

    # The action dimensions that ``data.demo_noise`` (DART) perturbs, for suites whose demonstrator is closed
    # loop (it reads the state at every step, so it recovers from a perturbed action) and whose
    # ``generate_demos`` takes ``noise=``; None: the suite's demos cannot be generated with noise.
    demo_noise_dims: tuple[int, ...] | None = None
    # (an earlier version, the tasks whose scripted demos differ from that version's): a version that
    # changed only some tasks' demonstrators (same starts, the other scripts untouched) declares it, and
    # ``harness.stages.pipeline.ensure_demos`` takes every other task's demos from that version's cache
    # (the same bytes as generating them). None: nothing is taken from another version.
    demos_kept_from: tuple[str, tuple[str, ...]] | None = None

    @abstractmethod
    def generate_demos(self, n_per_task: int, seed: int, progress: bool = True) -> list[Episode]:
        """Roll out the scripted experts: ``n_per_task`` successful demos of every task (suites with
        ``demo_noise_dims`` also take ``noise=sigma``: ``dart_action``; suites built on ``scripted_demos``
        also take ``resume=``, which ``harness.stages.pipeline.ensure_demos`` uses to extend a smaller cache, and
        ``tasks=``, which it uses to generate the tasks in parallel worker processes)."""

    def demonstrator(self, env, task_id: str, env_seed: int):
        """The scripted demonstrator of one episode: ``env`` (made by ``make_env(task_id)``) has just been
        reset with ``env_seed``. Returns an object whose ``act()`` gives the next action (suite layout)
        or None once the demonstrator has finished, called once per env step. It holds ``env`` as an
        attribute and no other live reference, so ``copy.deepcopy((env, demonstrator))`` forks the two
        together (``harness/stages/ceiling.py`` rolls a fork ahead to read the demonstrator's next chunk)."""
        raise NotImplementedError(f"suite {self.name!r} has no scripted demonstrator to measure a ceiling with")

    def outcome(self, task_id: str, summary: EpisodeSummary) -> str:
        """Classify one rollout into one of ``OUTCOMES``.

        ``wrong_task`` needs both: another task's success check held, or its target object was held, at
        some step AND the instructed task's target was never engaged (a policy that worked on its own target and then drifted into a
        sibling's goal failed its task; it did not do the wrong one). Engaged but not achieved is
        ``failed``; nothing engaged and nothing achieved is ``timeout``."""
        if summary.sim_error:
            return "sim_error"
        if summary.success:
            return "success"
        if summary.engaged:
            return "failed"
        if (summary.achieved | summary.grasped) - {task_id}:
            return "wrong_task"
        return "timeout"

    #: distributions whose versions an episode depends on (the simulator and what it runs on); their
    #: installed versions go into every evaluation's protocol fingerprint (``simulator_versions``)
    simulator_packages: tuple[str, ...] = ()

    def simulator_versions(self) -> dict:
        """{distribution: installed version or None} of ``simulator_packages``, read from the package
        metadata (nothing is imported). A table refuses, or footnotes, cells run under other versions."""
        from importlib import metadata

        out = {}
        for p in self.simulator_packages:
            try:
                out[p] = metadata.version(p)
            except metadata.PackageNotFoundError:
                out[p] = None
        return out

    def describe(self) -> str:
        return f"{len(self.tasks)} tasks, obs {self.obs_dim}-d, action {self.action_dim}-d, {self.max_steps} steps"

    # ---- task subsets ----------------------------------------------------------------------------------
    @property
    def seed_name(self) -> str:
        """The name every random draw of the suite is keyed by: a task subset draws exactly what its full
        suite draws (the same starts, the same policy noise), so their episodes pair."""
        return getattr(self, "parent_name", self.name)

    def demonstrated_tasks(self) -> tuple[str, ...]:
        """The tasks a scripted demonstrator covers (every task, unless a suite says otherwise)."""
        return self.task_ids

    def subset(self, selector: str) -> "Suite":
        """This suite restricted to some of its tasks, named ``<suite>@<selector>`` (its own results and
        demo cache). ``selector``: ``covered`` (the tasks with a scripted demonstrator) or task ids joined
        by ``+`` or ``,``, kept in the suite's order. Episodes, versions and random draws are the full
        suite's (``seed_name``). A bad selector is a ValueError naming it and the valid choices."""
        import copy

        sel = selector.strip()
        if sel == "covered":
            keep, tag = set(self.demonstrated_tasks()), "covered"
        else:
            want = [t.strip() for t in sel.replace(",", "+").split("+") if t.strip()]
            bad = [t for t in want if t not in self.task_ids]
            if bad or not want:
                raise ValueError(f"suite {self.name!r}: no task {bad[0] if bad else sel!r} in subset {selector!r}; "
                                 f"use {self.name}@covered or task ids joined by '+' from: {', '.join(self.task_ids)}")
            keep = set(want)
            tag = "+".join(t for t in self.task_ids if t in keep)
        tasks = tuple(t for t in self.tasks if t.id in keep)
        if not tasks:
            raise ValueError(f"suite {self.name!r}: subset {selector!r} has no tasks (no scripted demonstrator "
                             f"covers any); name task ids joined by '+' or supply recorded demos")
        out = copy.copy(self)
        out.parent_name, out.parent_tasks = self.name, self.tasks
        out.name, out.tasks = f"{self.name}@{tag}", tasks
        return out

    def coverage(self) -> str | None:
        """"n of N tasks of <suite>" for a task subset, None for a full suite."""
        if not hasattr(self, "parent_name"):
            return None
        return f"{len(self.tasks)} of {len(self.parent_tasks)} tasks of {self.parent_name} ({self.name})"

    @property
    def all_tasks(self) -> tuple[Task, ...]:
        """Every task of the full suite (a subset's envs still check their scene's other tasks: wrong_task)."""
        return getattr(self, "parent_tasks", self.tasks)


class TrainingStarts:
    """``suite`` with its evaluation starts replaced by its training demos' own starts (``eval.starts =
    "train"``): episode e of a task starts where the task's e-th training demo started; with ``which =
    "val"``, where its e-th held-out validation demo started (``eval.starts = "val"``). Everything else
    is the suite's."""

    def __init__(self, suite: Suite, starts: dict[str, list[tuple[int, int]]], which: str = "train"):
        self.suite, self.starts = suite, {t: [tuple(s) for s in v] for t, v in starts.items()}
        self.which = which

    def __getattr__(self, name):
        return getattr(self.suite, name)

    def eval_init(self, task_id: str, episode_index: int) -> tuple[int, int]:
        have = self.starts.get(task_id, [])
        if episode_index >= len(have):
            kind = "validation demos (every data.val_every-th demo)" if self.which == "val" else "training demos"
            raise ValueError(f"eval.starts={self.which}: task {task_id!r} has {len(have)} {kind}, fewer than the "
                             f"{episode_index + 1} episodes asked for; lower eval.episodes")
        return have[episode_index]


class CoveredTasks:
    """``suite`` evaluated on the tasks recorded demos cover (``data.demos``: a task without training demos
    is not evaluated), in the suite's order; its name, version, starts and draws stay the suite's, so
    its episodes pair with the full suite's. Everything else is the suite's."""

    def __init__(self, suite: Suite, task_ids):
        keep = set(task_ids)
        self.suite = suite
        self.tasks = tuple(t for t in suite.tasks if t.id in keep)
        missing = keep - {t.id for t in self.tasks}
        if missing:
            raise ValueError(f"suite {suite.name!r} has no task {sorted(missing)[0]!r}")

    def __getattr__(self, name):
        return getattr(self.suite, name)

    @property
    def task_ids(self) -> tuple[str, ...]:
        return tuple(t.id for t in self.tasks)

    def coverage(self) -> str:
        return f"{len(self.tasks)} of {len(self.suite.tasks)} tasks of {self.suite.name}"


class CameraObs:
    """An env whose observations become ``{"state": vector, <camera>: image}``: the inner env's state
    observation plus ``env.render(size=, camera=)`` for each camera, after every reset and step.
    Everything else (action space, info, the harness-facing attributes) is the inner env's."""

    def __init__(self, env, cameras: tuple[str, ...], size: int):
        self.env, self.cameras, self.size = env, cameras, size

    def __getattr__(self, name):
        return getattr(self.env, name)

    def _obs(self, state) -> dict:
        return {"state": state, **{c: self.env.render(size=self.size, camera=c) for c in self.cameras}}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._obs(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._obs(obs), reward, terminated, truncated, info

    def close(self):
        self.env.close()
