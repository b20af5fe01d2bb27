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
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from harness import store
from harness.metrics import jerk
from methods.base import Guidance
from suites.base import EpisodeSummary, SelfCheckError, stable_seed

COLUMNS = [
    "suite", "suite_version", "task", "instruction", "episode", "init_index", "env_seed", "method",
    "cfg_weight", "critic_lambda", "K", "train_seed", "success", "outcome", "steps", "return",
    "peak_jerk", "rms_jerk", "policy_ms", "wall_s", "train_key", "eval_key", "fingerprint",
]
TIMING_COLUMNS = ("policy_ms", "wall_s")  # the only columns that differ between identical runs
INT_COLUMNS = ("episode", "init_index", "env_seed", "success", "steps")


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
                 autocast: str = "none") -> None:
    from harness.pipeline import load_critic, load_policy
    from harness.registry import make_suite

    torch.set_num_threads(max(1, threads))
    policy = load_policy(Path(run_dir)).to(device, autocast)
    critic = load_critic(Path(critic_dir), policy) if critic_dir else None
    _W.update(policy=policy, suite=make_suite(policy.cfg.data.suite), envs={},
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


def run_episode(job: tuple[str, int], n_exec: int, ensemble_k: float, eval_seed: int, base_row: dict,
                observer=None) -> dict:
    """One episode; ``observer`` (recordings, ``harness/record.py``) is told what happens (reset,
    every plan with the method's trace, every step) and changes nothing of it."""
    task_id, episode = job
    policy, suite, guidance = _W["policy"], _W["suite"], _W["guidance"]
    if task_id not in _W["envs"]:  # one env per task per worker, reused across its episodes
        spec = policy.method.spec  # image observations: the cameras the policy was trained on
        _W["envs"][task_id] = suite.make_camera_env(task_id, spec.cameras, spec.image_size)
    env = _W["envs"][task_id]
    env_seed, init_index = suite.eval_init(task_id, episode)
    gen = torch.Generator().manual_seed(stable_seed(eval_seed, suite.name, task_id, episode))
    policy.method.reset()
    executor = ChunkExecutor(n_exec, ensemble_k)
    summary, ret, policy_s, n_plans, traj = EpisodeSummary(), 0.0, 0.0, 0, []
    t0 = time.perf_counter()
    try:
        obs, info = _sim(env.reset, seed=env_seed, options={"init_index": init_index})
        traj.append(info.get("qpos", info.get("ee_pos")))
        if observer is not None:
            observer.reset(env, obs, info)
        for _ in range(suite.max_steps):
            if executor.needs_plan():
                tp = time.perf_counter()
                one = {k: np.asarray(v)[None] for k, v in obs.items()} if isinstance(obs, dict) else obs[None]
                if observer is None:
                    chunk = policy.act(one, [task_id], guidance, [gen])[0]
                else:
                    chunk, tr = policy.act(one, [task_id], guidance, [gen], trace=True)
                    chunk = chunk[0]
                    observer.plan(summary.steps, chunk, {k: v[0] for k, v in tr.items()})
                policy_s += time.perf_counter() - tp
                n_plans += 1
                if not np.all(np.isfinite(chunk)):
                    raise PolicyError(
                        f"method {policy.cfg.method!r} produced a non-finite action chunk on {suite.name} task "
                        f"{task_id!r}, episode {episode}, step {summary.steps} (w={guidance.cfg_weight:g}, "
                        f"lambda={guidance.critic_lambda:g}); the evaluation stopped, finished episodes are kept")
                executor.push(chunk)
            action = np.clip(executor.next(), env.action_space.low, env.action_space.high)
            obs, reward, terminated, truncated, info = _sim(env.step, action)
            summary.steps += 1
            if observer is not None:
                observer.step(summary.steps, env, obs, action, info)
            ret += float(reward)
            traj.append(info.get("qpos", info.get("ee_pos")))
            summary.achieved.update(info.get("achieved", ()))
            summary.engaged |= bool(info.get("engaged", False))
            if info.get("success"):
                summary.success = True
                break
            if terminated or truncated:
                break
    except SimError as exc:  # a simulator failure is an outcome; a policy bug still raises
        summary.sim_error = True
        base_row = base_row | {"error": f"{type(exc).__name__}: {exc}"}
    traj = [p for p in traj if p is not None]
    peak, rms = jerk(np.asarray(traj), suite.control_dt) if traj else (float("nan"), float("nan"))
    row = dict(base_row)
    row.pop("error", None)
    row.update(
        task=task_id, instruction=suite.task(task_id).instruction, episode=episode, init_index=init_index,
        env_seed=env_seed, success=int(summary.success), outcome=suite.outcome(task_id, summary),
        steps=summary.steps, **{"return": f"{ret:.4f}"}, peak_jerk=f"{peak:.6g}", rms_jerk=f"{rms:.6g}",
        policy_ms=f"{1000 * policy_s / max(1, n_plans):.2f}", wall_s=f"{time.perf_counter() - t0:.3f}",
    )
    return row


def _run_job(args):
    return run_episode(*args)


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
    versions = getattr(suite, "protocol", lambda: {})() | {"stack": store.manifest()["versions"]}
    path = store.cache_dir(root) / "sim" / f"{suite.name}-{store.key_of(versions)}.json"
    cached = store.load_artefact(path, store.read_json, "simulator fingerprint")
    if cached is None:
        cached = make()
        store.write_json(path, cached)
    return cached


def init_states_digest(suite, episodes: int) -> str:
    """A hash of every evaluation episode's (task, episode, env seed, initial-state index)."""
    return store.key_of([[t, e, *suite.eval_init(t, e)] for t in suite.task_ids for e in range(episodes)])


def evaluate(run_dir: Path, cfg, progress: bool = True, force: bool = False, critic_dir: Path | None = None) -> Path:
    """Evaluate the policy in ``run_dir`` with the eval settings of ``cfg``; returns the eval dir."""
    from harness.pipeline import load_policy, log
    from harness.registry import METHODS, make_suite

    # Everything up to the cache check reads small JSON files only: a finished evaluation is found
    # without loading the model, spawning workers or importing a simulator.
    run_dir = Path(run_dir)
    trained = store.read_json(run_dir / "config.json")["resolved"]
    suite = make_suite(trained["data"]["suite"])
    ev = cfg.eval
    if ev.critic_lambda == 0 and ev.critic_step != "eq11":  # no critic: its step rule is moot, one key
        ev = dataclasses.replace(ev, critic_step="eq11")
        cfg = dataclasses.replace(cfg, eval=ev)
    guidance_args = dict(cfg_weight=ev.cfg_weight, critic_lambda=ev.critic_lambda, euler_steps=ev.euler_steps,
                         critic_step=ev.critic_step)
    METHODS.load(trained["method"]).check_guidance(Guidance(**guidance_args))
    if ev.critic_lambda > 0 and (critic_dir is None or not (Path(critic_dir) / "critic.pt").exists()):
        raise FileNotFoundError(
            f"--critic-lambda {ev.critic_lambda} needs a trained critic for this policy: "
            f"run `harness train-critic` with the same --preset/--set options first"
        )
    train_key = run_dir.name
    step = int(store.read_json(run_dir / "summary.json")["step"])
    pre = store.eval_preimage(cfg, train_key, suite.version, step)
    critic_pre = None
    if critic_dir is not None and ev.critic_lambda > 0:
        critic_pre = store.read_json(Path(critic_dir) / "config.json")
        pre["critic"] = store.key_of(critic_pre)
    out = store.eval_dir(run_dir, pre)
    done, path = out / "DONE", out / "episodes.csv"
    if force and out.exists():
        for f in (done, path):
            f.unlink(missing_ok=True)
    if done.exists():
        return out
    policy = load_policy(run_dir)
    if policy.step != step:
        raise store.ArtefactError(f"{run_dir / 'model.pt'} holds step {policy.step} but its summary.json says {step}; "
                                  f"delete the run directory to retrain it")
    fields = store.fingerprint_fields(dataclasses.replace(policy.cfg, eval=ev), suite.version, policy.digests,
                                      init_states_digest(suite, ev.episodes))
    sim = sim_fingerprint(suite, run_dir.parents[3])
    if sim is not None:  # suites that declare one (LIBERO): simulator versions, init states, a rendered frame
        fields["sim"] = store.key_of(sim)
    fp = store.key_of(fields)
    train_pre = store.read_json(run_dir / "config.json")
    train_pre.pop("resolved", None)
    store.write_json(out / "eval.json", pre | {"fingerprint": fp, "fingerprint_fields": fields,
                                               "cell_key": store.cell_key(train_pre, pre, critic_pre)})
    store.write_json(out / "manifest.json", store.manifest())
    rows = read_rows(path, strict=True)
    have = {(r["task"], int(r["episode"])) for r in rows}
    if ev.until_ci > 0:  # sequential: rounds of one episode per task, in episode order (DESIGN.md §4)
        rounds = [[(t, e) for t in suite.task_ids if (t, e) not in have] for e in range(ev.episodes)]
    else:
        rounds = [[(t, e) for e in range(ev.episodes) for t in suite.task_ids if (t, e) not in have]]
    n_todo = sum(map(len, rounds))
    base = dict(suite=suite.name, suite_version=suite.version, method=policy.cfg.method,
                cfg_weight=ev.cfg_weight, critic_lambda=ev.critic_lambda,
                K=policy.cfg.tokenizer.codebook_size if policy.method.uses_tokenizer else "",
                train_seed=policy.cfg.train.seed, train_key=train_key, eval_key=out.name, fingerprint=fp)
    if n_todo:
        log(f"[eval] {policy.cfg.method} on {suite.name}: {'up to ' if ev.until_ci > 0 else ''}{n_todo} episodes "
            f"({len(have)} already done), w={ev.cfg_weight}, lambda={ev.critic_lambda}, {ev.workers} workers")
    init = (str(run_dir), guidance_args, ev.threads, str(critic_dir) if critic_dir and ev.critic_lambda > 0 else None,
            ev.device, ev.autocast)
    if rows or path.exists():  # rewrite what was read (a torn last row is gone) before appending
        _write_rows(path, rows)
    try:
        f = path.open("a", newline="")
    except OSError as exc:
        raise store.ArtefactError(f"cannot write {path}: {exc.strerror or exc}") from exc
    stop: dict = {}
    pool = None
    with f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        if f.tell() == 0:
            writer.writeheader()
            f.flush()
        bar = tqdm(total=n_todo, desc=f"eval {policy.cfg.method} w={ev.cfg_weight}", disable=not progress, leave=False)
        try:
            for k, jobs in enumerate(rounds):
                if ev.until_ci > 0:
                    stop = _sequential_check(rows, suite.task_ids, k, ev.until_ci)
                    if stop.get("stopped"):
                        break
                if not jobs:
                    continue
                args = [(job, ev.n_exec, ev.temporal_ensemble, ev.seed, base) for job in jobs]
                if ev.workers <= 1 or n_todo <= 1:
                    if not _W:
                        _init_worker(*init)
                    results = map(_run_job, args)
                else:
                    if pool is None:
                        from harness.procs import init_worker

                        pool = mp.get_context("spawn").Pool(min(ev.workers, n_todo), init_worker, (_init_worker, *init))
                    results = pool.imap_unordered(_run_job, args)
                for row in results:
                    try:
                        writer.writerow(row)
                        f.flush()
                        os.fsync(f.fileno())
                    except OSError as exc:
                        raise store.ArtefactError(f"cannot write {path}: {exc.strerror or exc}") from exc
                    rows.append(row)
                    bar.update(1)
            if ev.until_ci > 0 and not stop.get("stopped"):
                stop = _sequential_check(rows, suite.task_ids, ev.episodes, ev.until_ci) | {"stopped": "cap"}
        finally:
            bar.close()
            _W.clear()
            if pool is not None:
                pool.terminate()
                pool.join()
    rows.sort(key=lambda r: (suite.task_ids.index(r["task"]), int(r["episode"])))
    _write_rows(path, rows)
    marker = {"episodes": len(rows), "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if ev.until_ci > 0:
        marker |= {"episodes_per_task": stop["episodes_per_task"], "sequential": stop}
    store.write_json(done, marker)
    return out


def _sequential_check(rows: list[dict], task_ids, k: int, half_width_pts: float) -> dict:
    """The stopping rule of ``eval.until_ci`` after ``k`` complete rounds (k episodes per task): stop when
    the anytime-valid interval (``stats.anytime_interval``, look k) is at most ``half_width_pts`` points
    either side of the pooled success rate. Deterministic in the rows, so a resumed evaluation stops
    where an uninterrupted one would."""
    from harness.stats import anytime_interval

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
