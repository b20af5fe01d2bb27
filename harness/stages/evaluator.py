"""The evaluator: the chunk executor, env workers and ``episodes.csv`` (DESIGN.md §3, §7).

Every method is executed the same way (matched protocol): the policy predicts a chunk of H actions,
the executor runs ``n_exec`` of them, then the policy replans. Temporal ensembling (ACT's exponential
weights w_i = exp(-k i), i = 0 the oldest prediction) is an option of this executor, for every method.

Episodes are independent units of work: episode e of task τ starts from ``suite.eval_init(τ, e)``
and draws its policy noise from its own generator seeded by (eval seed, suite, τ, e), and the policy
runs at batch size 1 per episode, so rows do not depend on worker count, order or timing. Rows are
appended to ``episodes.csv`` as episodes finish; an interrupted evaluation resumes from the rows
present (read strictly: a torn last row is dropped with a warning, a malformed row elsewhere is an
error naming its line); at the end the file is rewritten atomically in (task, episode) order and
the ``DONE`` marker is written last, which makes a finished evaluation a cache hit.

What becomes a row and what stops the run: an exception raised by the simulator (env reset or step)
is an outcome, ``sim_error``; a policy that returns a non-finite action is a ``PolicyError`` that stops
the evaluation and names the method (rows already written are kept, a rerun resumes); a harness
self-check failure (``suites.base.SelfCheckError``) and any other exception are bugs and raise.
"""
from __future__ import annotations

import csv
import dataclasses
import multiprocessing as mp
import os
import shutil
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from harness.protocol import store
from harness.stages.metrics import jerk
from methods.base import Guidance
from suites.base import (
    CoveredTasks,
    EpisodeSummary,
    SelfCheckError,
    TrainingStarts,
    stable_seed,
)

COLUMNS = [
    "suite", "suite_version", "task", "instruction", "episode", "init_index", "env_seed", "method",
    "cfg_weight", "critic_lambda", "K", "train_seed", "success", "outcome", "steps", "return",
    "peak_jerk", "rms_jerk", "policy_ms", "wall_s", "train_key", "eval_key", "fingerprint",
]
TIMING_COLUMNS = ("policy_ms", "wall_s")  # the only columns that differ between identical runs
INT_COLUMNS = ("episode", "init_index", "env_seed", "success", "steps")
SHARDS = "shards"  # <eval dir>/shards/<first>-<last>.csv: rows of one shard of a sharded (Ray) evaluation


class PolicyError(RuntimeError):
    """The policy produced something the executor cannot run (a non-finite action): the run stops."""


class RowsError(ValueError):
    """An ``episodes.csv`` is malformed somewhere other than its last line (one line, names the line)."""


class ChunkExecutor:
    """Turns predicted chunks (H, A) into one action per step."""

    def __init__(self, n_exec: int, ensemble_k: float = 0.0):
        self.n_exec, self.k = n_exec, ensemble_k
        self.queue: deque = deque()
        self.chunks: list[tuple[int, np.ndarray]] = []  # (step predicted at, chunk) for ensembling
        self.step = 0

    def needs_plan(self) -> bool:
        return self.k > 0 or not self.queue

    def push(self, chunk: np.ndarray) -> None:
        if self.k > 0:
            self.chunks.append((self.step, chunk))
            H = len(chunk)
            self.chunks = [(s, c) for s, c in self.chunks if self.step - s < H]
        else:
            self.queue.extend(chunk[: self.n_exec])

    def next(self) -> np.ndarray:
        if self.k > 0:
            preds = [c[self.step - s] for s, c in self.chunks]  # oldest first
            w = np.exp(-self.k * np.arange(len(preds)))
            action = (w[:, None] * np.stack(preds)).sum(0) / w.sum()
        else:
            action = self.queue.popleft()
        self.step += 1
        return action


# ---- one episode (runs in a worker or in-process) ------------------------------------------------
_W: dict = {}


def _init_worker(run_dir: str, guidance_args: dict, threads: int, critic_dir: str | None, device: str = "cpu",
                 autocast: str = "none", starts: dict | None = None, which: str = "train") -> None:
    """``starts``: the training (or validation) demos' starts per task (``eval.starts = "train"`` or
    ``"val"``: ``which``), else None."""
    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import load_critic, load_policy

    torch.set_num_threads(max(1, threads))
    policy = load_policy(Path(run_dir)).to(device, autocast)
    critic = load_critic(Path(critic_dir), policy) if critic_dir else None
    suite = make_suite(policy.cfg.data.suite)
    _W.update(policy=policy, suite=TrainingStarts(suite, starts, which) if starts else suite, envs={},
              guidance=Guidance(critic=critic, **guidance_args))


class SimError(RuntimeError):
    """The simulator raised during reset or step."""


def _sim(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except SelfCheckError:
        raise  # a harness bug, never an outcome
    except Exception as exc:
        raise SimError(f"{type(exc).__name__}: {exc}") from exc


RECORD_IMAGE_SIZE = 128  # frames of a recording of a state policy on a suite that renders only when asked (robosuite)


class _Episode:
    """One episode of a lockstep group: its env, executor, generator and running summary."""

    def __init__(self, job: tuple[str, int], env, eval_seed: int, n_exec: int, ensemble_k: float, observer):
        suite = _W["suite"]
        self.task, self.episode = job
        self.env, self.observer = env, observer
        self.env_seed, self.init_index = suite.eval_init(self.task, self.episode)
        self.gen = torch.Generator().manual_seed(stable_seed(eval_seed, suite.seed_name, self.task, self.episode))
        self.executor = ChunkExecutor(n_exec, ensemble_k)
        self.summary, self.ret, self.policy_s, self.n_plans, self.traj = EpisodeSummary(), 0.0, 0.0, 0, []
        self.obs, self.live, self.error, self.t0, self.wall = None, True, None, time.perf_counter(), 0.0
        self.sim_s = 0.0  # time inside the simulator (reset and step)
        self.strip = False  # the env renders for a recording only: the policy sees obs["state"]

    def fail(self, exc: SimError) -> None:
        self.summary.sim_error, self.error, self.live = True, f"{type(exc).__name__}: {exc}", False

    def reset(self) -> None:
        ts = time.perf_counter()
        try:
            self.obs, info = _sim(self.env.reset, seed=self.env_seed, options={"init_index": self.init_index})
        except SimError as exc:
            return self.fail(exc)
        finally:
            self.sim_s += time.perf_counter() - ts
        self.traj.append(info.get("qpos", info.get("ee_pos")))
        if self.observer is not None:
            self.observer.reset(self.env, self.obs, info)

    def step(self) -> None:
        env, summary = self.env, self.summary
        action = np.clip(self.executor.next(), env.action_space.low, env.action_space.high)
        ts = time.perf_counter()
        try:
            self.obs, reward, terminated, truncated, info = _sim(env.step, action)
        except SimError as exc:
            return self.fail(exc)
        finally:
            self.sim_s += time.perf_counter() - ts
        summary.steps += 1
        if self.observer is not None:
            self.observer.step(summary.steps, env, self.obs, action, info)
        self.ret += float(reward)
        self.traj.append(info.get("qpos", info.get("ee_pos")))
        summary.add(info)
        self.live = not (summary.success or terminated or truncated)

    def row(self, base_row: dict) -> dict:
        suite = _W["suite"]
        traj = [p for p in self.traj if p is not None]
        peak, rms = jerk(np.asarray(traj), suite.control_dt) if traj else (float("nan"), float("nan"))
        row = dict(base_row)
        row.update(
            task=self.task, instruction=suite.task(self.task).instruction, episode=self.episode,
            init_index=self.init_index, env_seed=self.env_seed, success=int(self.summary.success),
            outcome=suite.outcome(self.task, self.summary), steps=self.summary.steps,
            **{"return": f"{self.ret:.4f}"}, peak_jerk=f"{peak:.6g}", rms_jerk=f"{rms:.6g}",
            policy_ms=f"{1000 * self.policy_s / max(1, self.n_plans):.2f}", wall_s=f"{self.wall:.3f}",
        )
        return row


def _plan(eps: list[_Episode]) -> float:
    """One batched forward for the episodes that need a plan (one row of the batch per episode, each
    with its own generator), pushed into their executors; returns its seconds."""
    policy, suite, guidance = _W["policy"], _W["suite"], _W["guidance"]
    tp = time.perf_counter()
    obs = [ep.obs["state"] if ep.strip else ep.obs for ep in eps]
    if isinstance(obs[0], dict):
        batch = {k: np.stack([np.asarray(o[k]) for o in obs]) for k in obs[0]}
    else:
        batch = np.stack([np.asarray(o) for o in obs])
    tasks, gens = [ep.task for ep in eps], [ep.gen for ep in eps]
    if all(ep.observer is None for ep in eps):
        chunks, trace = policy.act(batch, tasks, guidance, gens), None
    else:
        chunks, trace = policy.act(batch, tasks, guidance, gens, trace=True)
    dt = time.perf_counter() - tp
    for i, ep in enumerate(eps):
        chunk = chunks[i]
        ep.policy_s += dt
        ep.n_plans += 1
        if not np.all(np.isfinite(chunk)):
            raise PolicyError(
                f"method {policy.cfg.method!r} produced a non-finite action chunk on {suite.name} task "
                f"{ep.task!r}, episode {ep.episode}, step {ep.summary.steps} (w={guidance.cfg_weight:g}, "
                f"lambda={guidance.critic_lambda:g}); the evaluation stopped, finished episodes are kept")
        if ep.observer is not None:
            ep.observer.plan(ep.summary.steps, chunk, {k: v[i] for k, v in trace.items()})
        ep.executor.push(chunk)
    return dt


def run_group(jobs: list[tuple[str, int]], n_exec: int, ensemble_k: float, eval_seed: int, base_row: dict,
              observers: list | None = None, timing: dict | None = None) -> list[dict]:
    """The episodes ``jobs`` stepped in lockstep, one batched policy forward per plan (``eval.batch_envs``);
    one row per job, in order. Each episode has its own env, initial state and generator, exactly as when
    it runs alone; only the batch the policy sees differs. ``observers`` (recordings, ``harness/stages/record.py``)
    are told what happens to their episode (reset, every plan with the method's trace, every step) and
    change nothing of it. ``timing`` (a dict) receives the group's seconds, ``policy`` (batched forwards)
    and ``sim`` (env construction, reset and step), and its ``episodes``."""
    policy, suite = _W["policy"], _W["suite"]
    observers = observers or [None] * len(jobs)
    eps, used = [], {}
    sim_build, policy_s = 0.0, 0.0
    spec = policy.method.spec  # image observations: the cameras the policy was trained on
    cameras, size, strip = spec.cameras, spec.image_size, False
    if not cameras and observers and any(o is not None for o in observers) and suite.native_cameras and suite.cameras:
        # a recording of a state policy on a suite whose envs render only when made with a camera: the
        # envs get the suite's first camera, and the policy still sees only the state
        cameras, size, strip = suite.cameras[:1], RECORD_IMAGE_SIZE, True
    vector = getattr(policy, "vector", "state")  # the observation vector it was trained on (state or proprio)
    for job, observer in zip(jobs, observers):
        slot = used[job[0]] = used.get(job[0], -1) + 1  # the slot-th env of this task in the group
        key = (job[0], slot, cameras, vector)
        if key not in _W["envs"]:  # envs are kept per (task, slot, cameras) in a worker, reused across groups
            tb = time.perf_counter()
            _W["envs"][key] = suite.make_camera_env(job[0], cameras, size, vector=vector)
            sim_build += time.perf_counter() - tb
        eps.append(_Episode(job, _W["envs"][key], eval_seed, n_exec, ensemble_k, observer))
        eps[-1].strip = strip
    policy.method.reset()
    for ep in eps:
        ep.t0 = time.perf_counter()
        ep.reset()
    for _ in range(suite.max_steps):
        live = [ep for ep in eps if ep.live]
        if not live:
            break
        need = [ep for ep in live if ep.executor.needs_plan()]
        if need:
            policy_s += _plan(need)
        for ep in live:
            ep.step()
            if not ep.live:
                ep.wall = time.perf_counter() - ep.t0
    for ep in eps:
        if ep.live or ep.wall == 0.0:  # ran to max_steps, or failed at reset or step
            ep.wall = time.perf_counter() - ep.t0
    rows = [ep.row(base_row) for ep in eps]
    if timing is not None:
        timing.update(policy=policy_s, sim=sim_build + sum(ep.sim_s for ep in eps), episodes=len(eps))
    return rows


def run_episode(job: tuple[str, int], n_exec: int, ensemble_k: float, eval_seed: int, base_row: dict,
                observer=None) -> dict:
    """One episode alone (a group of one)."""
    return run_group([job], n_exec, ensemble_k, eval_seed, base_row, [observer])[0]


def eval_rounds(task_ids, ev) -> list[list[list[tuple[str, int]]]]:
    """The evaluation's episodes as rounds of groups of ``ev.batch_envs`` (task, episode) jobs. One round
    of (episode, task) order, or with ``until_ci`` one round per episode index (DESIGN.md §4). The groups
    are cut from the full job list and depend on B only, never on what is already done, so a resumed
    evaluation (or a recording) batches every episode with the same companions as an uninterrupted one."""
    def groups(jobs):
        return [jobs[i:i + ev.batch_envs] for i in range(0, len(jobs), ev.batch_envs)]

    if ev.until_ci > 0:
        return [groups([(t, e) for t in task_ids]) for e in range(ev.episodes)]
    return [groups([(t, e) for e in range(ev.episodes) for t in task_ids])]


def _run_group(args) -> tuple[list[dict], dict]:
    timing: dict = {}
    return run_group(*args, timing=timing), timing


# ---- a whole evaluation --------------------------------------------------------------------------
def read_rows(path: Path, strict: bool = False) -> list[dict]:
    """The rows of an ``episodes.csv`` ([] when absent).

    strict (resume): every row must have every column and integer fields that parse. A malformed LAST
    row is a torn write (a crash or a full disk mid-line): it is dropped with a one-line warning naming
    the file. A malformed row anywhere else raises ``RowsError`` naming the line."""
    if not path.exists():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or []
    if not strict:
        return rows
    if header != COLUMNS:
        raise RowsError(f"{path}: header is not the harness's episode columns; move the file aside to restart "
                        f"this evaluation")
    bad = [i for i, r in enumerate(rows) if not _row_ok(r)]
    if bad and bad[-1] == len(rows) - 1:
        import sys

        print(f"harness: {path}: dropped a torn last row (line {len(rows) + 1}); {len(rows) - 1} rows kept",
              file=sys.stderr, flush=True)
        rows, bad = rows[:-1], bad[:-1]
    if bad:
        raise RowsError(f"{path}: line {bad[0] + 2} is malformed (missing or non-numeric fields); fix or delete "
                        f"that line, or move the file aside to restart this evaluation")
    return rows


def _row_ok(r: dict) -> bool:
    if None in r or any(r.get(c) is None for c in COLUMNS):  # too many / too few fields
        return False
    if r["outcome"] == "" or r["task"] == "":
        return False
    try:
        for c in INT_COLUMNS:
            int(r[c])
    except ValueError:
        return False
    return True


def sim_fingerprint(suite, root: Path) -> dict | None:
    """The suite's ``sim_fingerprint()`` (versions, protocol, a hash of a rendered frame), computed once
    per software stack and cached under ``<root>/cache/sim/`` (building the env to render costs seconds);
    None for suites without one."""
    make = getattr(suite, "sim_fingerprint", None)
    if make is None:
        return None
    versions = getattr(suite, "protocol", dict)() | {"stack": store.manifest()["versions"]}
    path = store.cache_dir(root) / "sim" / f"{suite.name}-{store.key_of(versions)}.json"
    cached = store.load_artefact(path, store.read_json, "simulator fingerprint")
    if cached is None:
        cached = make()
        store.write_json(path, cached)
    return cached


def protocol_fields(cfg, suite, digests: dict, root: Path) -> dict:
    """The fingerprint fields of an evaluation of ``cfg`` on ``suite`` (DESIGN.md §5): the matched-protocol
    fields (``store.fingerprint_fields``), the installed versions of the suite's simulator packages
    (``simulators``; none for pointmass-goal, which is numpy only), and the suite's own simulator
    fingerprint where it declares one (``sim``: LIBERO's rendered frame and initial states)."""
    fields = store.fingerprint_fields(cfg, suite.version, digests, init_states_digest(suite, cfg.eval.episodes))
    simulators = suite.simulator_versions()
    if simulators:  # a table never mixes cells run under other simulator versions silently
        fields["simulators"] = simulators
    if isinstance(suite, CoveredTasks) or isinstance(getattr(suite, "suite", None), CoveredTasks):
        fields["eval_tasks"] = list(suite.task_ids)  # recorded demos: the tasks they cover (tables' coverage)
    sim = sim_fingerprint(suite, root)
    if sim is not None:
        fields["sim"] = store.key_of(sim)
    return fields


def init_states_digest(suite, episodes: int) -> str:
    """A hash of every evaluation episode's (task, episode, env seed, initial-state index)."""
    return store.key_of([[t, e, *suite.eval_init(t, e)] for t in suite.task_ids for e in range(episodes)])


@dataclasses.dataclass
class EvalJob:
    """An opened, unfinished evaluation: what any worker (this process, a pool, a Ray task) needs to
    run some of its groups and append their rows. Small and picklable; the model is not in it."""
    out: Path
    ev: object  # EvalConfig (critic_step normalised)
    task_ids: list
    groups: list  # rounds of groups of (task, episode) still to run: each group has a row missing
    base: dict  # the columns every row shares
    init: tuple  # _init_worker's arguments
    label: str
    n_todo: int
    done: frozenset = frozenset()  # (task, episode) already in episodes.csv when opened


def guidance_arguments(ev) -> dict:
    """``Guidance``'s fields (but the critic) from an ``[eval]`` section: the one place they are read."""
    return dict(cfg_weight=ev.cfg_weight, critic_lambda=ev.critic_lambda, euler_steps=ev.euler_steps,
                critic_step=ev.critic_step if ev.critic_lambda > 0 else "eq11", temperature=ev.temperature)


def _eval_key(run_dir: Path, cfg, critic_dir: Path | None):
    """What keys an evaluation of the policy in ``run_dir`` with ``cfg``'s eval settings, read from small
    JSON files only: (eval dir, preimage, critic preimage, cfg with the moot critic step normalised,
    suite, Guidance arguments). The guidance is checked against the method (a one-line error)."""
    from harness.protocol.registry import METHODS, make_suite

    run_dir = Path(run_dir)
    trained = store.read_json(run_dir / "config.json")["resolved"]
    suite = make_suite(trained["data"]["suite"])
    ev = cfg.eval
    if ev.critic_lambda == 0 and ev.critic_step != "eq11":  # no critic: its step rule is moot, one key
        ev = dataclasses.replace(ev, critic_step="eq11")
        cfg = dataclasses.replace(cfg, eval=ev)
    guidance_args = guidance_arguments(ev)
    METHODS.load(trained["method"]).check_guidance(Guidance(**guidance_args))
    if ev.critic_lambda > 0 and (critic_dir is None or not (Path(critic_dir) / "critic.pt").exists()):
        raise FileNotFoundError(
            f"--critic-lambda {ev.critic_lambda} needs a trained critic for this policy: "
            f"run `harness train-critic` with the same --preset/--set options first"
        )
    summary = store.read_json(run_dir / "summary.json")
    step = int(summary["step"])
    if trained["data"].get("demos") and summary.get("demo_tasks"):  # recorded demos: the tasks they cover
        suite = CoveredTasks(suite, summary["demo_tasks"])
    pre = store.eval_preimage(cfg, run_dir.name, suite.version, step)
    critic_pre = None
    if critic_dir is not None and ev.critic_lambda > 0:
        critic_pre = store.read_json(Path(critic_dir) / "config.json")
        pre["critic"] = store.key_of(critic_pre)
    return store.eval_dir(run_dir, pre), pre, critic_pre, cfg, suite, guidance_args


def finished_eval(run_dir: Path, cfg, critic_dir: Path | None = None) -> Path | None:
    """The eval dir when this evaluation is already finished (its ``DONE`` marker), else None: the cache
    check a sweep makes before it starts any worker (small JSON files only: no model, no simulator)."""
    out = _eval_key(run_dir, cfg, critic_dir)[0]
    return out if (out / "DONE").exists() else None


def open_eval(run_dir: Path, cfg, force: bool = False, critic_dir: Path | None = None) -> EvalJob | Path:
    """Check and key an evaluation, write its ``eval.json``; the eval dir when it is already finished
    (a cache hit, found reading small JSON files only: no model, no workers, no simulator), otherwise
    the ``EvalJob`` of what is left (rows already in ``episodes.csv`` are kept)."""
    from harness.stages.pipeline import load_policy, log

    run_dir = Path(run_dir)
    out, pre, critic_pre, cfg, suite, guidance_args = _eval_key(run_dir, cfg, critic_dir)
    ev, train_key, step = cfg.eval, run_dir.name, pre["step"]
    done, path = out / "DONE", out / "episodes.csv"
    if force and out.exists():
        for f in (done, path):
            f.unlink(missing_ok=True)
        shutil.rmtree(out / SHARDS, ignore_errors=True)
    if done.exists():
        return out
    policy = load_policy(run_dir)
    starts = None
    if ev.starts in ("train", "val"):  # the training-start check: the policy's own (or held-out) demos' starts
        from harness.stages.pipeline import training_starts

        starts = training_starts(policy.cfg, run_dir.parents[3], ev.starts)
        suite = TrainingStarts(suite, starts, ev.starts)
        for t in suite.task_ids:
            suite.eval_init(t, ev.episodes - 1)  # enough training demos for every episode: else one line
    if policy.step != step:
        raise store.ArtefactError(f"{run_dir / 'model.pt'} holds step {policy.step} but its summary.json says {step}; "
                                  f"delete the run directory to retrain it")
    fields = protocol_fields(dataclasses.replace(policy.cfg, eval=ev), suite, policy.digests, run_dir.parents[3])
    fp = store.key_of(fields)
    train_pre = store.read_json(run_dir / "config.json")
    train_pre.pop("resolved", None)
    store.write_json(out / "eval.json", pre | {"fingerprint": fp, "fingerprint_fields": fields,
                                               "cell_key": store.cell_key(train_pre, pre, critic_pre)})
    store.write_json(out / "manifest.json", store.manifest())
    rows = read_rows(path, strict=True)
    rows += _shard_rows(out, {(r["task"], int(r["episode"])) for r in rows})
    if rows or path.exists():  # rewrite what was read (a torn last row is gone) before appending
        _write_rows(path, rows)
    shutil.rmtree(out / SHARDS, ignore_errors=True)
    have = {(r["task"], int(r["episode"])) for r in rows}
    # A group with any row missing runs again whole and only its missing rows are written.
    groups = [[g for g in rnd if any(j not in have for j in g)] for rnd in eval_rounds(suite.task_ids, ev)]
    n_todo = sum(j not in have for rnd in groups for g in rnd for j in g)
    base = dict(suite=suite.name, suite_version=suite.version, method=policy.cfg.method,
                cfg_weight=ev.cfg_weight, critic_lambda=ev.critic_lambda,
                K=policy.cfg.tokenizer.codebook_size if policy.method.uses_tokenizer else "",
                train_seed=policy.cfg.train.seed, train_key=train_key, eval_key=out.name, fingerprint=fp)
    if n_todo:
        log(f"[eval] {policy.cfg.method} on {suite.name}: {'up to ' if ev.until_ci > 0 else ''}{n_todo} episodes "
            f"({len(have)} already done), w={ev.cfg_weight}, lambda={ev.critic_lambda}, {ev.workers} workers"
            + (f", {ev.batch_envs} envs per batch" if ev.batch_envs > 1 else ""))
    init = (str(run_dir), guidance_args, ev.threads, str(critic_dir) if critic_dir and ev.critic_lambda > 0 else None,
            ev.device, ev.autocast, starts, ev.starts)
    return EvalJob(out, ev, list(suite.task_ids), groups, base, init, f"eval {policy.cfg.method} w={ev.cfg_weight}",
                   n_todo, frozenset(have))


def _shard_rows(out: Path, have: set) -> list[dict]:
    """Rows that shards of an interrupted sharded (Ray) evaluation wrote and ``episodes.csv`` lacks:
    opening an evaluation folds them in (each episode once), so no backend recomputes them."""
    rows = []
    for p in sorted((out / SHARDS).glob("*.csv")) if (out / SHARDS).exists() else []:
        for r in read_rows(p, strict=True):
            key = (r["task"], int(r["episode"]))
            if key not in have:
                have.add(key)
                rows.append(r)
    return rows


def run_rows(job: EvalJob, path: Path, groups: list, workers: int = 1, progress: bool = False,
             skip: frozenset = frozenset(), timing: dict | None = None) -> list[dict]:
    """Run ``groups`` (rounds of groups, as in ``EvalJob.groups``) of ``job`` and append their missing
    rows to ``path`` as they finish (fsync'd; read back strictly on resume); returns every row of
    ``path``. Episodes in ``skip`` (rows kept elsewhere) are never written. With ``eval.until_ci``,
    stops between rounds by the sequential rule (``_sequential_check``). ``workers`` > 1: spawned
    processes; otherwise this one. ``timing`` (a dict) receives where the time went (``timing_summary``)."""
    ev = job.ev
    t_start = time.perf_counter()
    spent = {"policy": 0.0, "sim": 0.0, "episodes": 0, "processes": 1}
    rows = read_rows(path, strict=True)
    have = {(r["task"], int(r["episode"])) for r in rows} | set(skip)
    if rows or path.exists():
        _write_rows(path, rows)
    todo = [[g for g in rnd if any(j not in have for j in g)] for rnd in groups]
    try:
        f = path.open("a", newline="")
    except OSError as exc:
        raise store.ArtefactError(f"cannot write {path}: {exc.strerror or exc}") from exc
    pool = None
    with f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        if f.tell() == 0:
            writer.writeheader()
            f.flush()
        n_todo = sum(j not in have for rnd in todo for g in rnd for j in g)
        bar = tqdm(total=n_todo, desc=job.label, disable=not progress, leave=False)
        try:
            for k, rnd in enumerate(todo):
                if ev.until_ci > 0 and _sequential_check(rows, job.task_ids, k, ev.until_ci).get("stopped"):
                    break
                if not rnd:
                    continue
                args = [(g, ev.n_exec, ev.temporal_ensemble, ev.seed, job.base) for g in rnd]
                if workers <= 1 or len(args) <= 1:
                    if not _W:
                        _init_worker(*job.init)
                    results = map(_run_group, args)
                else:
                    if pool is None:
                        from concurrent.futures import ProcessPoolExecutor

                        from harness.stages.procs import init_worker

                        n_groups = sum(map(len, todo))
                        pool = ProcessPoolExecutor(min(workers, n_groups), mp.get_context("spawn"), init_worker,
                                                   (_init_worker, *job.init))
                        spent["processes"] = min(workers, n_groups)
                    results = _completed(pool, args, path)
                for group, t in results:
                    spent["policy"] += t["policy"]
                    spent["sim"] += t["sim"]
                    spent["episodes"] += t["episodes"]
                    for row in group:
                        if (row["task"], row["episode"]) in have:  # written before an interruption: kept
                            continue
                        try:
                            writer.writerow(row)
                            f.flush()
                            os.fsync(f.fileno())
                        except OSError as exc:
                            raise store.ArtefactError(f"cannot write {path}: {exc.strerror or exc}") from exc
                        rows.append(row)
                        bar.update(1)
        finally:
            bar.close()
            _W.clear()
            if pool is not None:
                for proc in list(getattr(pool, "_processes", {}).values()):  # stop now, not after the running groups
                    proc.terminate()
                pool.shutdown(wait=True, cancel_futures=True)
    if timing is not None:
        timing.update(timing_summary(spent, time.perf_counter() - t_start))
    return rows


def _completed(pool, args: list, path: Path):
    """The results of ``_run_group`` over ``args`` in ``pool``, as they complete. A worker that dies (the
    OS's out-of-memory killer, a signal) is a one-line error instead of a wait for its groups forever
    (multiprocessing.Pool's behaviour); the rows already written are kept and a rerun resumes."""
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    try:
        for fut in as_completed([pool.submit(_run_group, a) for a in args]):
            yield fut.result()
    except BrokenProcessPool:
        raise RuntimeError(f"an evaluation worker process died (killed by the OS: out of memory?); the finished "
                           f"episodes are kept in {path}: rerun the command to resume (fewer eval.workers or "
                           f"--jobs use less memory)") from None


def timing_summary(spent: dict, wall: float) -> dict:
    """Where an evaluation's time went: policy forwards, simulator and the rest ("harness": starting
    workers, loading the model, executors, writing rows, waiting), as seconds and as shares of the
    process time it held (processes x wall)."""
    held = max(1e-9, spent["processes"] * wall)
    harness = max(0.0, held - spent["policy"] - spent["sim"])
    n = max(1, spent["episodes"])
    return {"wall_s": round(wall, 3), "processes": spent["processes"], "episodes": spent["episodes"],
            "policy_s": round(spent["policy"], 3), "sim_s": round(spent["sim"], 3), "harness_s": round(harness, 3),
            "policy_ms_per_episode": round(1000 * spent["policy"] / n, 1),
            "sim_ms_per_episode": round(1000 * spent["sim"] / n, 1),
            "harness_ms_per_episode": round(1000 * harness / n, 1),
            "policy_sim_share": round((spent["policy"] + spent["sim"]) / held, 4),
            "episodes_per_min": round(60 * spent["episodes"] / max(1e-9, wall), 1)}


def timing_line(t: dict) -> str:
    """One line of ``timing_summary``: printed after every evaluation that ran episodes."""
    return (f"{t['episodes']} episodes in {t['wall_s']:.1f} s ({t['episodes_per_min']:.0f}/min, {t['processes']} "
            f"process{'es' if t['processes'] > 1 else ''}); per episode: policy {t['policy_ms_per_episode']:.0f} ms, "
            f"sim {t['sim_ms_per_episode']:.0f} ms, harness {t['harness_ms_per_episode']:.0f} ms; "
            f"policy + sim {100 * t['policy_sim_share']:.0f} % of the time")


def finish_eval(job: EvalJob, rows: list[dict], timing: dict | None = None) -> Path:
    """Rewrite ``episodes.csv`` atomically in (task, episode) order with ``rows`` and write the ``DONE``
    marker last (which makes the evaluation a cache hit); returns the eval dir. ``timing`` (of
    ``run_rows``) is recorded in the marker and printed."""
    ev = job.ev
    rows = sorted(rows, key=lambda r: (job.task_ids.index(r["task"]), int(r["episode"])))
    _write_rows(job.out / "episodes.csv", rows)
    marker = {"episodes": len(rows), "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if timing and timing.get("episodes"):
        from harness.stages.pipeline import log

        marker["timing"] = timing
        log(f"[eval] {job.label.removeprefix('eval ')} done: {timing_line(timing)}")
    if ev.until_ci > 0:
        k = _sequential_stop_round(rows, job.task_ids, ev)
        stop = _sequential_check(rows, job.task_ids, k, ev.until_ci)
        if k == ev.episodes:
            stop["stopped"] = "cap"
        marker |= {"episodes_per_task": stop["episodes_per_task"], "sequential": stop}
    store.write_json(job.out / "DONE", marker)
    shutil.rmtree(job.out / SHARDS, ignore_errors=True)
    return job.out


def _sequential_stop_round(rows: list[dict], task_ids, ev) -> int:
    """The number of rounds after which the sequential rule stopped: the first k < cap whose check
    stops, else the cap (the same k the loop of ``run_rows`` stops at)."""
    for k in range(1, ev.episodes):
        if _sequential_check(rows, task_ids, k, ev.until_ci).get("stopped"):
            return k
    return ev.episodes


def evaluate(run_dir: Path, cfg, progress: bool = True, force: bool = False, critic_dir: Path | None = None) -> Path:
    """Evaluate the policy in ``run_dir`` with the eval settings of ``cfg``; returns the eval dir."""
    job = open_eval(run_dir, cfg, force, critic_dir)
    if isinstance(job, Path):
        return job
    timing: dict = {}
    rows = run_rows(job, job.out / "episodes.csv", job.groups, job.ev.workers, progress, timing=timing)
    return finish_eval(job, rows, timing)


def _sequential_check(rows: list[dict], task_ids, k: int, half_width_pts: float) -> dict:
    """The stopping rule of ``eval.until_ci`` after ``k`` complete rounds (k episodes per task): stop when
    the anytime-valid interval (``stats.anytime_interval``, look k) is at most ``half_width_pts`` points
    either side of the pooled success rate. Deterministic in the rows, so a resumed evaluation stops
    where an uninterrupted one would."""
    from harness.protocol.stats import anytime_interval

    if k == 0:
        return {"stopped": None, "episodes_per_task": 0}
    done = [r for r in rows if int(r["episode"]) < k and r["task"] in task_ids]
    s = sum(int(r["success"]) for r in done)
    m, lo, hi = anytime_interval(s, len(done), k)
    out = {"episodes_per_task": k, "success": m, "anytime_lo": lo, "anytime_hi": hi, "look": k,
           "half_width_target": half_width_pts / 100}
    out["stopped"] = "interval" if max(m - lo, hi - m) <= half_width_pts / 100 else None
    return out


def _write_rows(path: Path, rows: list[dict]) -> None:
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    store.write_text(path, buf.getvalue())
