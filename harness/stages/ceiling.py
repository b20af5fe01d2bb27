"""Ceilings: what a perfect policy reaches through the harness's action representation and chunk
executor, per suite, on the evaluation starts (``harness ceiling --suite S``).

Three rows, each the suite's scripted demonstrator run on the evaluation starts:

- ``demonstrator``: closed loop, one action per step (what the demos were made with);
- ``chunks``: every ``eval.n_exec`` steps the demonstrator's next ``data.horizon`` actions are read by
  rolling a fork of (env, demonstrator) ahead, and the chunk executor runs the first n_exec of them,
  as it runs a policy's chunk. On a deterministic simulator this equals the closed loop exactly: the
  rows' ``fork_gap`` (the largest difference between an executed action and the demonstrator's own
  action at that step) is 0, a self-check of the fork;
- ``tokens``: the same chunks through the tokenizer before execution: normalised as for training,
  encoded, quantised to the nearest codes, decoded and unnormalised (a policy that always picked the
  right codes could do no better).

The demonstrator is called at every executed step in every mode, so a stateful script (phase and step
counters) stays in step with the episode the env really runs; in ``tokens`` mode its action is only
read, never executed. A fork shares the env's MuJoCo model, copies its data (``copy.copy(MjData)``)
and deep-copies the rest, so rolling it ahead leaves the real env as it was.

Rows go to ``<results>/ceilings/<suite>/<key>/episodes.csv`` as episodes finish; a rerun skips the
rows already there (the key holds everything the rows depend on, never the worker count).
"""
from __future__ import annotations

import copy
import csv
import io
import multiprocessing as mp
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MODES = ("demonstrator", "chunks", "tokens")
# objects of these packages are shared by a fork, never walked or copied: MuJoCo's models, data and
# render contexts (its MjData is copied, below), and numba's compiled functions (robosuite's transforms)
SHARED_PACKAGES = ("mujoco", "numba", "llvmlite")
COLUMNS = ("mode", "task", "episode", "init_index", "env_seed", "success", "outcome", "steps", "plans", "fork_gap")


# ---- forking an env and its demonstrator ----------------------------------------------------------
def _reachable(root, limit: int = 2_000_000) -> tuple[list, list, list]:
    """(mujoco objects, pickle-by-constructor objects, closures) reachable from ``root``: the objects
    whose type comes from the mujoco package (models, data, render contexts), which a fork shares or
    copies itself; the ``EzPickle`` ones (gymnasium's: metaworld's envs), which ``copy.deepcopy`` would
    rebuild from their constructor's arguments instead of copying their state; and the functions with
    a closure (LIBERO's scripted phases hold lambdas over the env), which ``copy.deepcopy`` would share,
    so that the fork's phases would read the original env."""
    try:
        from gymnasium.utils.ezpickle import EzPickle
    except ImportError:  # pragma: no cover - gymnasium is a base dependency
        EzPickle = ()
    mj, ez, fns, seen, stack = [], [], [], set(), [root]
    while stack:
        obj = stack.pop()
        if obj is None or isinstance(obj, (str, bytes, int, float, bool, np.ndarray, type)) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, types.ModuleType):  # shared, never walked (its namespace reaches every package's
            mj.append(obj)  # lazy loaders); robosuite's two-arm envs hold one
            continue
        if len(seen) > limit:
            raise RuntimeError(f"harness.stages.ceiling: more than {limit} objects reachable from the env; cannot fork it")
        if type(obj).__module__.split(".")[0] in SHARED_PACKAGES:
            mj.append(obj)
            continue
        if isinstance(obj, types.FunctionType):
            if obj.__closure__ and (obj.__module__ or "").startswith("suites."):  # the demonstrators' own
                fns.append(obj)
                for cell in obj.__closure__:
                    try:
                        stack.append(cell.cell_contents)
                    except ValueError:  # an empty cell
                        pass
            continue
        if EzPickle and isinstance(obj, EzPickle):
            ez.append(obj)
        if isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset)):
            stack.extend(obj)
        else:
            fields = getattr(obj, "__dict__", None)  # a proxy may answer any attribute: only a real dict
            if isinstance(fields, dict):
                stack.extend(fields.values())
    return mj, ez, fns


class ForkError(RuntimeError):
    """An env that the fork cannot copy (the chunks and tokens rows need one)."""


def _cannot_fork(env, exc: BaseException) -> str:
    suite = getattr(getattr(env, "suite", None), "name", None)
    where = f"the {type(env).__name__} env" + (f" of {suite}" if suite else "")
    cause = " ".join(f"{type(exc).__name__}: {exc}".split())
    return f"harness ceiling: cannot fork {where} ({cause}); the chunks and tokens rows need one: run --modes demonstrator"


class Fork:
    """``with Fork(env, demonstrator) as (env2, dem2):`` a copy of both that may be stepped freely. The
    copy shares the env's MuJoCo models and render contexts, gets its own copy of each ``MjData``
    (``copy.copy``: every state and derived array) and a field-by-field deep copy of everything else,
    so the original env is never touched."""

    def __init__(self, env, demonstrator):
        self.objs = (env, demonstrator)
        try:
            mj, self.ez, self.fns = _reachable(self.objs)
        except Exception as exc:  # whatever an object's attribute access raises: the env cannot be forked
            raise ForkError(_cannot_fork(env, exc)) from exc
        self.memo = {id(o): copy.copy(o) if type(o).__name__ == "MjData" and type(o).__module__.startswith("mujoco")
                     else o for o in mj}

    def __enter__(self):
        try:
            return self._copy()
        except Exception as exc:  # deepcopy's TypeError on a module, RecursionError, a copy hook's own error
            raise ForkError(_cannot_fork(self.objs[0], exc)) from exc

    def _copy(self):
        memo = dict(self.memo)
        for o in self.ez:  # copied by their fields, not rebuilt by their constructor
            memo[id(o)] = object.__new__(type(o))
        for f in self.fns:  # closures get their own cells, filled with copies below
            g = types.FunctionType(f.__code__, f.__globals__, f.__name__, f.__defaults__,
                                   tuple(types.CellType() for _ in f.__closure__))
            g.__kwdefaults__, g.__qualname__ = f.__kwdefaults__, f.__qualname__
            memo[id(f)] = g
        for o in self.ez:
            memo[id(o)].__dict__.update(copy.deepcopy(o.__dict__, memo))
        for f in self.fns:
            memo[id(f)].__dict__.update(copy.deepcopy(f.__dict__, memo))  # function attributes (robosuite's sensors)
            for old, new in zip(f.__closure__, memo[id(f)].__closure__):
                try:
                    value = old.cell_contents
                except ValueError:
                    continue
                new.cell_contents = copy.deepcopy(value, memo)
        return copy.deepcopy(self.objs, memo)

    def __exit__(self, *exc):
        return False


def demonstrator_chunk(env, demonstrator, horizon: int) -> np.ndarray | None:
    """The demonstrator's next ``horizon`` actions from the env's current state (a fork rolled ahead),
    padded past its end by repeating the last action as the training chunks are; None when it has
    finished. The env and the demonstrator are left as they were."""
    acts = []
    with Fork(env, demonstrator) as (e, d):
        for _ in range(horizon):
            a = d.act()
            if a is None:
                break
            acts.append(np.asarray(a, dtype=np.float64))
            truncated = e.step(a)[3]
            if truncated:
                break
    if not acts:
        return None
    acts += [acts[-1]] * (horizon - len(acts))
    return np.stack(acts)


@dataclass
class TokenCodec:
    """A chunk through the tokenizer: normalise, encode, nearest codes, decode, unnormalise."""

    tokenizer: object
    norm: object

    def __call__(self, chunk: np.ndarray) -> np.ndarray:
        import torch

        x = torch.as_tensor(self.norm.act(np.asarray(chunk, dtype=np.float32)), dtype=torch.float32)[None]
        with torch.no_grad():
            tok = self.tokenizer
            y = tok.decode(tok.embed(tok.nearest(tok.encode(x))))[0]
        return self.norm.unact(y.numpy().astype(np.float64))


# ---- one episode ----------------------------------------------------------------------------------
def run_episode(suite, env, task: str, episode: int, mode: str, horizon: int, n_exec: int,
                codec: TokenCodec | None = None) -> dict:
    """One ceiling episode of ``mode`` from evaluation start ``episode`` of ``task``: its row."""
    from harness.stages.evaluator import ChunkExecutor
    from suites.base import EpisodeSummary

    if mode not in MODES:
        raise ValueError(f"unknown ceiling mode {mode!r}; modes: {', '.join(MODES)}")
    env_seed, init_index = suite.eval_init(task, episode)
    env.reset(seed=env_seed, options={"init_index": init_index})
    dem = suite.demonstrator(env, task, env_seed)
    executor, summary = ChunkExecutor(n_exec), EpisodeSummary()
    plans, gap = 0, 0.0
    for _ in range(suite.max_steps):
        if mode != "demonstrator" and executor.needs_plan():
            chunk = demonstrator_chunk(env, dem, horizon)
            if chunk is None:
                break  # the demonstrator has finished
            executor.push(codec(chunk) if mode == "tokens" else chunk)
            plans += 1
        own = dem.act()  # the demonstrator at this step, in every mode (its counters follow the episode)
        if own is None:
            break  # it has finished: the episode ends here in every mode (not after a padded chunk)
        if mode == "demonstrator":
            action = own
        else:
            action = executor.next()
            if mode == "chunks":
                gap = max(gap, float(np.abs(np.asarray(action, np.float64) - np.asarray(own, np.float64)).max()))
        action = np.clip(action, env.action_space.low, env.action_space.high)
        _, _, terminated, truncated, info = env.step(action)
        summary.steps += 1
        summary.add(info)
        if summary.success or terminated or truncated:
            break
    return {"mode": mode, "task": task, "episode": episode, "init_index": init_index, "env_seed": env_seed,
            "success": int(summary.success), "outcome": suite.outcome(task, summary), "steps": summary.steps,
            "plans": plans, "fork_gap": f"{gap:.3g}"}


# ---- many episodes, in worker processes -----------------------------------------------------------
_W: dict = {}


def _init(suite_name: str, horizon: int, n_exec: int, codec_state) -> None:
    import torch

    from harness.protocol.registry import make_suite

    torch.set_num_threads(1)
    codec = None
    if codec_state is not None:
        from harness.stages.data import Normalizer
        from harness.stages.tokenizer import VQVAE

        tok_cfg, sd, norm_sd, A = codec_state
        tok = VQVAE(A, horizon, tok_cfg)
        tok.load_state_dict(sd)
        codec = TokenCodec(tok.freeze(), Normalizer.from_state_dict(norm_sd))
    _W.update(suite=make_suite(suite_name), horizon=horizon, n_exec=n_exec, codec=codec, envs={})


def _job(job: tuple[str, str, int]) -> dict:
    mode, task, episode = job
    if task not in _W["envs"]:
        _W["envs"][task] = _W["suite"].make_env(task)
    return run_episode(_W["suite"], _W["envs"][task], task, episode, mode, _W["horizon"], _W["n_exec"],
                       _W["codec"] if mode == "tokens" else None)


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _append(path: Path, row: dict) -> None:
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)
        f.flush()


def ceiling_key(cfg, suite, modes: tuple[str, ...], tokenizer_key: str | None) -> dict:
    """What the rows depend on: suite (and version, simulators), H, n_exec, and for ``tokens`` the
    tokenizer (its key) and the normaliser (in the tokenizer's data key)."""
    from harness.protocol.config import PROTOCOL_VERSION

    return {"protocol": PROTOCOL_VERSION, "stage": "ceiling", "suite": suite.name, "suite_version": suite.version,
            "simulators": suite.simulator_versions(), "horizon": cfg.data.horizon, "n_exec": cfg.eval.n_exec,
            "tokenizer": tokenizer_key if "tokens" in modes else None}


def run_ceiling(cfg, root: Path, episodes: int, modes: tuple[str, ...] = MODES, tasks: tuple[str, ...] | None = None,
                workers: int = 1, progress: bool = True) -> tuple[Path, list[dict]]:
    """The ceiling rows of ``modes`` on the first ``episodes`` evaluation starts of each task (trains
    the tokenizer first when ``tokens`` is asked for and none is stored). Returns (folder, rows)."""
    from tqdm import tqdm

    from harness.protocol import store
    from harness.protocol.registry import make_suite

    suite = make_suite(cfg.data.suite)
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise ValueError(f"unknown ceiling mode {bad[0]!r}; modes: {', '.join(MODES)}")
    tasks = tuple(tasks or suite.task_ids)
    codec_state, tok_key = None, None
    if "tokens" in modes:
        from harness.stages.pipeline import build_data, ensure_tokenizer

        data = build_data(cfg, root, progress)
        tok, _ = ensure_tokenizer(cfg, root, data, progress)
        tok_key = store.tokenizer_dir(root, cfg).name
        codec_state = (cfg.tokenizer, tok.state_dict(), data.norm.state_dict(), data.spec.action_dim)
    pre = ceiling_key(cfg, suite, modes, tok_key)
    folder = Path(root) / "ceilings" / suite.name / store.key_of(pre)
    folder.mkdir(parents=True, exist_ok=True)
    store.write_json(folder / "config.json", pre)
    path = folder / "episodes.csv"
    done = {(r["mode"], r["task"], int(r["episode"])) for r in read_rows(path)}
    jobs = [(m, t, e) for m in modes for t in tasks for e in range(episodes) if (m, t, e) not in done]
    bar = tqdm(total=len(jobs), desc=f"ceiling {suite.name}", disable=not progress or not jobs)
    args = (suite.name, cfg.data.horizon, cfg.eval.n_exec, codec_state)
    if workers <= 1 or len(jobs) <= 1:
        _init(*args)
        for job in jobs:
            _append(path, _job(job))
            bar.update(1)
    else:
        with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_init, initargs=args) as pool:
            for row in pool.imap_unordered(_job, jobs):
                _append(path, row)
                bar.update(1)
    bar.close()
    wanted = {(m, t, e) for m in modes for t in tasks for e in range(episodes)}
    rows = [r for r in read_rows(path) if (r["mode"], r["task"], int(r["episode"])) in wanted]
    order = {k: i for i, k in enumerate(sorted(wanted, key=lambda k: (MODES.index(k[0]), tasks.index(k[1]), k[2])))}
    rows.sort(key=lambda r: order[(r["mode"], r["task"], int(r["episode"]))])
    return folder, rows


# ---- the table ------------------------------------------------------------------------------------
LABELS = {"demonstrator": "demonstrator, closed loop",
          "chunks": "demonstrator chunks (H = {H}, n_exec = {n})",
          "tokens": "the same chunks through the tokenizer (K = {K})"}


def ceiling_table(rows: list[dict], cfg, tasks: tuple[str, ...]) -> str:
    """Markdown: one row per mode, success % (mean over tasks, 95 % stratified bootstrap over the
    task x episode matrix), the outcome counts, and the per-task successes."""
    from harness.protocol.stats import stratified_bootstrap

    out = io.StringIO()
    out.write("| row | success % | 95 % CI | outcomes | per task (successes / episodes) |\n|---|---|---|---|---|\n")
    for mode in MODES:
        rs = [r for r in rows if r["mode"] == mode]
        if not rs:
            continue
        succ = np.array([[sum(int(r["success"]) for r in rs if r["task"] == t) for t in tasks]], dtype=np.float64)
        n = np.array([[sum(1 for r in rs if r["task"] == t) for t in tasks]])
        have = n[0] > 0
        rates = succ[:, have] / n[:, have]
        point, lo, hi = stratified_bootstrap(rates, n[:, have])
        counts: dict[str, int] = {}
        for r in rs:
            counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
        oc = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
        per = ", ".join(f"{t} {int(s)}/{int(m)}" for t, s, m in zip(tasks, succ[0], n[0]) if m)
        gaps = [float(r["fork_gap"]) for r in rs]
        label = LABELS[mode].format(H=cfg.data.horizon, n=cfg.eval.n_exec, K=cfg.tokenizer.codebook_size)
        if mode == "chunks" and max(gaps) > 0:
            label += f" (fork gap {max(gaps):.2g}: the fork is not exact)"
        out.write(f"| {label} | {100 * point:.1f} | [{100 * lo:.1f}, {100 * hi:.1f}] | {oc} | {per} |\n")
    return out.getvalue()
