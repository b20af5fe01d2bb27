"""The stages, each content-addressed and cached: demos → tokenizer → policy → critic → (evaluator).

Every ``ensure_*`` returns what is on disk when it is already there and computes it otherwise, so the
CLI, sweeps and ``reproduce`` all share one path through the data flow of DESIGN.md §2. A stage is
done only when its artefact loads and its completion marker exists (``report.json`` beside
``tokenizer.pt``, ``summary.json`` beside ``model.pt`` and ``critic.pt``); an artefact that does not
load is reported in one line, moved aside (``*.corrupt``) and rebuilt (``store.load_artefact``).
Every artefact is written with ``store.atomic_write`` (temporary file, fsync, rename).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from harness.protocol import store
from harness.protocol.config import CriticConfig, RunConfig, from_dict, to_dict
from harness.protocol.registry import METHODS, make_suite
from harness.stages.data import (
    ChunkDataset,
    ImageStore,
    Normalizer,
    demo_cache_path,
    demo_parts_dir,
    demo_timing_path,
    image_cache_path,
    image_parts_dir,
    obs_features,
    obs_vector,
    random_shift,
    read_demo_attempts,
    read_demos,
    recorded_image_cache_path,
    spec_mode,
    split_episodes,
    uses_images,
    write_demos,
    write_images,
)
from harness.stages.text import DIMS, embed, scale_text
from harness.stages.tokenizer import VQVAE
from harness.stages.trainer import LoopConfig, train
from methods.base import PolicySpec
from suites.base import Episode, stable_seed

CRITIC_VERSION = "1"  # bump when the meaning of the critic's inputs or training changes


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- demos ---------------------------------------------------------------------------------------
# scripted demos are generated a task per call, in eval.workers processes, each finished task kept, when one
# process would take at least this long (harness.stages.data.demo_seconds): below it, a pool costs more than it saves
PARALLEL_DEMOS_S = 60.0


def demo_processes(serial_s: float, workers: int, n_tasks: int) -> int:
    """The processes a scripted-demo generation of ``serial_s`` seconds in one process runs in (the one rule
    ``ensure_demos`` follows and ``harness.scale.plans.estimate`` counts with)."""
    return min(max(1, workers), n_tasks) if serial_s >= PARALLEL_DEMOS_S else 1


def ensure_demos(cfg: RunConfig, root: Path, progress: bool = True, workers: int | None = None):
    """(suite, demos, seconds): from the cache file of (suite, version, seed, n), generated on a miss in
    ``workers`` processes (default ``eval.workers``) where one process would take ``PARALLEL_DEMOS_S`` or
    more, else in this one (one task per process, ``generate_demos``: the demos do not depend on it). With
    ``data.demos`` set, the recorded demos it names instead (``ensure_recorded_demos``)."""
    if cfg.data.demos:
        return ensure_recorded_demos(cfg, root, progress)
    suite = make_suite(cfg.data.suite)
    vector = obs_vector(cfg)
    if vector != "state":
        from harness.protocol.config import ConfigError

        try:
            suite.check_vector(vector)
        except ValueError as exc:
            raise ConfigError(f"obs.mode={cfg.obs.mode}: {exc}") from None
        raise ConfigError(f"obs.mode={cfg.obs.mode}: the scripted demos of {suite.name} record its state vector, not "
                          f"its {vector!r} observation; train from recorded demos (--set data.demos=PATH) or use "
                          f"obs.mode=state, image or image+state")
    t0 = time.perf_counter()
    n, seed, noise = cfg.data.n_demos, cfg.data.demo_seed, cfg.data.demo_noise
    if noise and suite.demo_noise_dims is None:
        from harness.protocol.config import ConfigError

        raise ConfigError(f"data.demo_noise={noise:g}: {suite.name}'s demonstrator cannot recover from perturbed "
                          f"actions (no Suite.demo_noise_dims); set data.demo_noise=0")
    until = cfg.data.demo_noise_until if noise else "end"
    if until != "end":
        import inspect

        if "noise_until" not in inspect.signature(suite.generate_demos).parameters:
            from harness.protocol.config import ConfigError

            raise ConfigError(f"data.demo_noise_until={until}: {suite.name}'s demonstrators do not report when their "
                              f"target is engaged (LIBERO suites do); leave data.demo_noise_until=end")
    path = demo_cache_path(store.cache_dir(root), suite, n, seed, noise, until)
    episodes = store.load_artefact(path, lambda p: read_demos(p, suite, n), "demo cache")
    if episodes is None and (prefix := larger_demo_cache(suite, path, n, seed, noise)) is not None:
        episodes, attempts, source = prefix
        if progress:
            log(f"[demos] {suite.name}: the first {n} demos per task of {source.name}")
        store.atomic_write(path, lambda tmp: write_demos(tmp, episodes, attempts))
    if episodes is None:
        kw = {"noise": noise} if noise else {}  # suites without demo_noise_dims keep the plain signature
        if until != "end":
            kw["noise_until"] = until
        resume, reused = smaller_demo_cache(suite, path, n, seed, noise), 0
        if resume is not None:
            kw["resume"], reused = resume[1], sum(len(d) for d, _ in resume[1].values())
            if progress:
                log(f"[demos] {suite.name}: going on from the {resume[0]} demos per task of {resume[2].name}")
        kept, source = kept_demos(suite, path, n, seed, noise, until)
        if kept and progress:
            log(f"[demos] {suite.name}: {len(kept)} of {len(suite.task_ids)} tasks' demos from {source.name} (their "
                f"demonstrators are version {suite.demos_kept_from[0]}'s)")
        from harness.stages.data import demo_seconds

        left = len(suite.task_ids) - len(kept)
        serial_s = (n - reused // max(1, len(suite.task_ids))) * left * demo_seconds(root, suite.name)[0]
        long = serial_s >= PARALLEL_DEMOS_S  # a pool pays only then (spawning a process costs seconds)
        workers = demo_processes(serial_s, workers or cfg.eval.workers, max(1, left))
        parts = demo_parts_dir(path) if long else None
        episodes, attempts, used, made = generate_demos(suite, n, seed, kw, workers, progress, parts, kept)
        store.atomic_write(path, lambda tmp: write_demos(tmp, episodes, attempts))
        store.write_json(demo_timing_path(path), {"seconds": round(time.perf_counter() - t0, 3),
                                                  "demos": made, "workers": used})
        if parts is not None:
            shutil.rmtree(parts, ignore_errors=True)
    return suite, episodes, time.perf_counter() - t0


def generate_demos(suite, n: int, seed: int, kw: dict, workers: int = 1, progress: bool = True,
                   parts: Path | None = None, done: dict | None = None):
    """(demos, {task: attempts} or None, processes used, demos generated here): ``suite.generate_demos(n,
    seed, **kw)``, or, on a suite whose ``generate_demos`` takes ``tasks=``, a task per call (``_task_demos``)
    with ``workers`` > 1, ``parts`` or ``done`` set: in a pool of ``workers`` spawned processes, each finished
    task's demos kept in ``parts`` (``demo_parts_dir``: a stopped run goes on from its finished tasks);
    ``done``: {task: (demos, attempts)} already in hand (``kept_demos``), not generated. Every attempt is a
    pure function of its start, so the demos and their order (the suite's task order) are those of one
    process."""
    import inspect

    tasks = tuple(suite.task_ids)
    workers = min(workers, len(tasks))
    per_task = "tasks" in inspect.signature(suite.generate_demos).parameters
    kw = dict(kw)
    if not per_task or (workers <= 1 and parts is None and not done):
        episodes = suite.generate_demos(n, seed, progress=progress, **kw)
        made = len(episodes) - sum(len(d) for d, _ in (kw.get("resume") or {}).values())
        return episodes, getattr(suite, "demo_attempts", None), 1, made  # suites that count their attempts
    from tqdm import tqdm

    resume = kw.pop("resume", None) or {}
    by_task = dict(done or {}) | (_demo_parts(parts, suite, n) if parts is not None else {})
    reused = {t: len(by_task[t][0]) if t in by_task else len(resume.get(t, ((),))[0]) for t in tasks}
    jobs = [(suite.name, n, seed, kw, t, resume.get(t)) for t in tasks if t not in by_task]
    bar = tqdm(total=n * len(tasks), initial=sum(reused.values()), disable=not progress,
               desc=f"demos {suite.name} ({min(workers, max(1, len(jobs)))} process(es), a task each)")
    if len(by_task) > len(done or {}) and progress:
        log(f"[demos] {suite.name}: {len(by_task) - len(done or {})} of {len(tasks)} tasks' demos from {parts}")

    def finished(t, demos, attempts):
        by_task[t] = (demos, attempts)
        if parts is not None:
            parts.mkdir(parents=True, exist_ok=True)
            store.atomic_write(parts / f"{t}.npz",
                               lambda tmp: write_demos(tmp, demos, None if attempts is None else {t: attempts}))
        bar.update(len(demos) - reused[t])
        bar.set_postfix_str(f"{len(by_task)}/{len(tasks)} tasks")

    try:
        if workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                finished(*_task_demos(job))
        else:  # leaving the pool terminates it: a task that fails (or ^C) stops the others at once
            import multiprocessing as mp

            from harness.stages.procs import init_worker

            with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=init_worker) as pool:
                for result in pool.imap_unordered(_task_demos, jobs):
                    finished(*result)
    finally:
        bar.close()
    episodes = [e for t in tasks for e in by_task[t][0]]
    attempts = {t: by_task[t][1] for t in tasks} if all(by_task[t][1] is not None for t in tasks) else None
    suite.demo_attempts = attempts
    made = len(episodes) - sum(reused.values())
    return episodes, attempts, (min(workers, len(jobs)) if len(jobs) > 1 else 1), made


def _demo_parts(parts: Path, suite, n: int) -> dict:
    """{task: (its n demos, attempts or None)} from the readable files in ``parts`` (one per finished task);
    a file that does not read as n demos of its task is ignored (that task is generated again)."""
    from types import SimpleNamespace

    out = {}
    for t in suite.task_ids:
        f = parts / f"{t}.npz"
        if not f.exists():
            continue
        try:
            view = SimpleNamespace(task_ids=(t,), obs_dim=suite.obs_dim, action_dim=suite.action_dim)
            out[t] = (read_demos(f, view, n), (read_demo_attempts(f) or {}).get(t))
        except Exception:  # a torn or foreign file: generate the task again
            continue
    return out


def _task_demos(job):
    """One task's demos (in a worker process or in this one): (task, demos, the attempts they took or None)."""
    suite_name, n, seed, kw, task, resume = job
    suite = make_suite(suite_name)
    episodes = suite.generate_demos(n, seed, progress=False, tasks=(task,),
                                    **kw, **({"resume": {task: resume}} if resume else {}))
    return task, episodes, (getattr(suite, "demo_attempts", None) or {}).get(task)


def _sibling_caches(path: Path) -> list[tuple[int, Path]]:
    """[(m, file)] of the scripted-demo cache files beside ``path`` of the same demos (its name but for the
    demos per task: the same suite, version, seed and noise), by m."""
    import re

    pattern = re.compile(re.escape(path.name.rsplit("-n", 1)[0]) + r"-n(\d+)\.npz")
    return sorted((int(hit.group(1)), f) for f in path.parent.glob("*.npz") if (hit := pattern.fullmatch(f.name)))


def smaller_demo_cache(suite, path: Path, n: int, seed: int, noise: float):
    """(m, {task: (its m demos, the attempts they took)}, file) from the largest cached scripted-demo file of
    the same (suite, version, seed, noise) with m < n demos per task and its attempts recorded, for a suite
    whose ``generate_demos`` takes ``resume=`` (``suites.base.scripted_demos``): its demos are the first m
    of the n asked for, so generation goes on from there. None when there is none (or it is unreadable)."""
    import inspect

    if "resume" not in inspect.signature(suite.generate_demos).parameters:
        return None
    for m, f in reversed([(m, f) for m, f in _sibling_caches(path) if m < n]):
        try:
            attempts = read_demo_attempts(f)
            if not attempts:
                continue
            demos = read_demos(f, suite, m)
        except Exception:  # an unreadable smaller cache is no reason to fail: generate from scratch
            continue
        if set(attempts) != set(suite.task_ids):
            continue
        return m, {t: ([e for e in demos if e.task_id == t], attempts[t]) for t in suite.task_ids}, f
    return None


def larger_demo_cache(suite, path: Path, n: int, seed: int, noise: float):
    """(demos, {task: attempts}, file): the first ``n`` demos per task of the smallest cached scripted-demo
    file of the same (suite, version, seed, noise) with more than ``n`` per task, for a suite whose demos
    come from ``suites.base.scripted_demos`` (``resume=``) and record their starts. ``scripted_demos`` tries
    the starts ``demo_init(task, 0, seed), demo_init(task, 1, seed), ...`` in order and every attempt is a
    pure function of its start, so those demos are the ones a run of ``n`` would make, and the attempts it
    would take are found by walking the starts up to the n-th demo's (what the file of a fresh run records).
    None when there is no such file, or when a task's n-th demo lies past ``max_demo_attempts(n)`` (a fresh
    run of ``n`` would stop there, with its error)."""
    import inspect

    from suites.base import max_demo_attempts

    if "resume" not in inspect.signature(suite.generate_demos).parameters:
        return None
    cap = max_demo_attempts(n)
    for m, f in [(m, f) for m, f in _sibling_caches(path) if m > n]:
        try:
            demos = read_demos(f, suite, m)
        except Exception:  # an unreadable larger cache is no reason to fail: generate from scratch
            continue
        picked, attempts = [], {}
        for t in suite.task_ids:
            mine = [e for e in demos if e.task_id == t][:n]
            if any(e.start is None for e in mine):
                return None
            last = tuple(mine[-1].start)
            idx = next((i for i in range(cap) if tuple(suite.demo_init(t, i, seed)) == last), None)
            if idx is None:
                return None
            picked.extend(mine)
            attempts[t] = idx + 1
        return picked, attempts, f
    return None


def _kept_cache(suite, path: Path, n: int, seed: int, noise: float, until: str) -> Path | None:
    """The cache file of the same demos (seed, noise, n) at the earlier version ``suite.demos_kept_from`` names
    (it may not exist); None where the suite declares none or its ``generate_demos`` takes no ``tasks=`` (it
    cannot generate only the changed tasks). ``path``: this version's cache file."""
    import inspect
    from types import SimpleNamespace

    if not suite.demos_kept_from or "tasks" not in inspect.signature(suite.generate_demos).parameters:
        return None
    return demo_cache_path(path.parent.parent, SimpleNamespace(name=suite.name, version=suite.demos_kept_from[0]),
                           n, seed, noise, until)


def kept_demo_source(suite, path: Path, n: int, seed: int, noise: float, until: str = "end") -> Path | None:
    """The file ``kept_demos`` would read, unread (for plan estimates): ``_kept_cache`` or a larger one of it."""
    old = _kept_cache(suite, path, n, seed, noise, until)
    if old is None:
        return None
    return old if old.exists() else next((f for m, f in _sibling_caches(old) if m > n), None)


def kept_demos(suite, path: Path, n: int, seed: int, noise: float, until: str = "end") -> tuple[dict, Path | None]:
    """({task: (its n demos, attempts or None)}, file) for every task but those ``suite.demos_kept_from`` names:
    from the same demos at that earlier version (``_kept_cache``), or the first n of a larger set of them
    (``larger_demo_cache``); ({}, None) where there is none or it does not read."""
    old = _kept_cache(suite, path, n, seed, noise, until)
    if old is None:
        return {}, None
    try:
        demos, attempts = read_demos(old, suite, n), read_demo_attempts(old)
    except Exception:  # missing or unreadable: the first n of a larger one, else generate every task
        prefix = larger_demo_cache(suite, old, n, seed, noise)
        if prefix is None:
            return {}, None
        demos, attempts, old = prefix
    from suites.base import max_demo_attempts

    changed, cap, out = suite.demos_kept_from[1], max_demo_attempts(n), {}
    if any(e.start is None for e in demos):  # starts not recorded: nothing to check them by, generate every task
        return {}, None
    for t in suite.task_ids:
        if t in changed:
            continue
        mine = [e for e in demos if e.task_id == t]
        starts = iter(tuple(suite.demo_init(t, i, seed)) for i in range(cap))
        if not all(tuple(e.start) in starts for e in mine):  # each in order among this version's starts
            raise RuntimeError(f"{suite.name} version {suite.version} declares demos_kept_from="
                               f"{suite.demos_kept_from!r}, but {old.name}'s demos of {t!r} did not start where this "
                               f"version's would (its demo starts moved with the version): declare no demos_kept_from")
        out[t] = (mine, (attempts or {}).get(t))
    return out, old


def recorded_demo_cache_path(cache_dir: Path, suite, digest: str, n_per_task: int, vector: str = "state") -> Path:
    """The cache file of recorded demos: keyed by the files' content digest (``store.recorded_demos``) and
    the observation vector rebuilt or read (the state's name is the one it always had), never the name of
    a scripted-demo cache (``demo_cache_path``)."""
    tag = "" if vector == "state" else f"-{vector}-r{suite.recorded_reader}"
    return Path(cache_dir) / "demos" / f"{suite.name}-v{suite.version}-recorded-{digest}-n{n_per_task}{tag}.npz"


def read_recorded_demos(path: Path, suite, n_per_task: int, dim: int | None = None) -> list:
    """The recorded demos in a cache file, checked against ``suite``: every array present and consistent
    (observations ``dim``-d, the suite's obs_dim by default), known task ids, between 1 and ``n_per_task``
    demos of each task present (a file may cover a few tasks). Raises ValueError naming what is wrong."""
    dim = suite.obs_dim if dim is None else dim
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("task_ids", "lengths", "obs", "actions") if k not in z.files]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        task_ids, lengths, obs, actions = (z[k] for k in ("task_ids", "lengths", "obs", "actions"))
        sources = z["sources"] if "sources" in z.files else None
    total = int(lengths.sum())
    if (len(task_ids) != len(lengths) or not len(lengths) or obs.shape != (total, dim)
            or actions.shape != (total, suite.action_dim)):
        raise ValueError(f"arrays obs {obs.shape} / actions {actions.shape} do not match {len(lengths)} demos of "
                         f"{total} steps with obs {dim}-d and actions {suite.action_dim}-d")
    if sources is not None and len(sources) != len(lengths):
        raise ValueError(f"{len(sources)} sources for {len(lengths)} demos")
    unknown = set(map(str, task_ids)) - set(suite.task_ids)
    if unknown:
        raise ValueError(f"unknown task ids {sorted(unknown)}")
    counts = {t: int((task_ids == t).sum()) for t in set(map(str, task_ids))}
    if max(counts.values()) > n_per_task:
        raise ValueError(f"more than {n_per_task} demos of a task: {counts}")
    ends = np.cumsum(lengths)
    return [Episode(str(tid), obs[e - k:e], actions[e - k:e], source=None if sources is None else str(sources[i]))
            for i, (tid, k, e) in enumerate(zip(task_ids, lengths, ends))]


def ensure_recorded_demos(cfg: RunConfig, root: Path, progress: bool = True):
    """(suite, demos, seconds) of the recorded demos ``data.demos`` names, read through the suite
    (``Suite.load_recorded_demos``, at most ``data.n_demos`` per task) with the observation vector of
    obs.mode (``data.obs_vector``) and cached under the files' content digest. The suite's state is
    rebuilt from the recorded MuJoCo states in the simulator on a cache miss; proprioception is read."""
    from harness.protocol.config import ConfigError
    from suites.base import DemoFileError

    layout, files, digest = store.recorded_demos(cfg)  # checks the suite and the path, one line each
    suite = make_suite(cfg.data.suite)
    vector = obs_vector(cfg)
    try:
        dim = suite.vector_dim(vector)
    except ValueError as exc:
        raise ConfigError(f"obs.mode={cfg.obs.mode}: {exc}") from None
    t0 = time.perf_counter()
    n = cfg.data.n_demos
    path = recorded_demo_cache_path(store.cache_dir(root), suite, digest, n, vector)
    episodes = store.load_artefact(path, lambda p: read_recorded_demos(p, suite, n, dim), "demo cache")
    if episodes is not None and uses_images(cfg) and any(e.source is None for e in episodes):
        episodes = None  # a cache from before sources were kept: read again (the frames need them)
    if episodes is None:
        if progress:
            how = "rebuilding its state in the simulator" if vector == "state" else "reading its proprioception"
            log(f"reading {len(files)} {layout} demo file(s) from {cfg.data.demos} (at most {n} per task; "
                f"{suite.name}: {how})")
        episodes = suite.load_recorded_demos(cfg.data.demos, layout, n, vector=vector, progress=progress)
        if not episodes:
            raise DemoFileError(cfg.data.demos, "holds no demonstrations")
        store.atomic_write(path, lambda tmp: write_demos(tmp, episodes))
    covered = {e.task_id for e in episodes}
    if progress and len(covered) < len(suite.task_ids):
        log(f"recorded demos cover {len(covered)} of {suite.name}'s {len(suite.task_ids)} tasks")
    return suite, episodes, time.perf_counter() - t0


def training_starts(cfg: RunConfig, root: Path, which: str = "train") -> dict[str, list[tuple[int, int]]]:
    """{task: [(env seed, init index) of each training demo, in order]} of the demos ``cfg`` trains on
    (the validation demos left out): the starts of ``eval.starts = "train"``; ``which = "val"``: those of
    the held-out validation demos instead (``eval.starts = "val"``). Demos without recorded starts
    (recorded files) are a one-line error."""
    suite, episodes, _ = ensure_demos(cfg, root, progress=False)
    train, val = split_episodes(episodes, cfg.data.val_every)
    picked = val if which == "val" else train
    if any(e.start is None for e in picked):
        raise ValueError(f"eval.starts={which}: the demos of {suite.name} do not record where they started "
                         f"(recorded demo files carry no env seed); use eval.starts=eval")
    out: dict[str, list[tuple[int, int]]] = {}
    for e in picked:
        out.setdefault(e.task_id, []).append(tuple(int(x) for x in e.start))
    return out


def text_table(cfg: RunConfig, suite, root: Path) -> torch.Tensor:
    """(n_tasks, Dt) frozen embeddings of the suite's instructions, in suite task order, scaled by
    ``text.scale`` (``scale_text``; ``resolve`` has replaced an unset value with the suite's). The table is
    saved in the checkpoint, so a loaded policy gets the very vectors it was trained with."""
    vecs = embed([t.instruction for t in suite.tasks], cfg.text.encoder, cfg.text.path, store.cache_dir(root))
    return torch.as_tensor(scale_text(vecs, cfg.text.scale))


@dataclass
class Data:
    suite: object
    train: ChunkDataset
    val: ChunkDataset | None
    norm: Normalizer
    text: torch.Tensor  # (n_tasks, Dt)
    spec: PolicySpec
    digests: dict  # hashes of what was trained on: data, split, normalisation, text (the fingerprint's)
    aug_shift: int = 0  # image augmentation (obs.aug_shift), training batches only
    aug_seed: int = 0  # the training seed: the same shifts for every method of a seed

    def val_batch(self, n: int = 256) -> dict | None:
        """Up to ``n`` held-out samples, evenly spaced over the validation demos (no augmentation): the
        batch whose loss joins train.csv's rows (``trainer.validation``); None without them."""
        if self.val is None or len(self.val) == 0:
            return None
        idx = torch.linspace(0, len(self.val) - 1, min(n, len(self.val))).round().long()
        b = self.val.batch(idx)
        b["text"] = self.text[b["task"]]
        return b

    def make_batch(self, idx: torch.Tensor, step: int | None = None) -> dict:
        """A training batch; with images and obs.aug_shift, randomly shifted by offsets drawn from a
        generator seeded by (training seed, step), so every method of a seed sees the same shifts and a
        resumed training the same ones as an uninterrupted run."""
        b = self.train.batch(idx)
        b["text"] = self.text[b["task"]]
        if self.aug_shift and isinstance(b["obs"], dict) and step is not None:
            gen = torch.Generator().manual_seed(stable_seed("aug", self.aug_seed, step))
            b["obs"]["images"] = random_shift(b["obs"]["images"], self.aug_shift, gen)
        return b


def data_digests(episodes, train_eps, norm: Normalizer, text: torch.Tensor) -> dict:
    """The hashes a protocol fingerprint compares: every demo's task, obs and actions (data); which demos
    trained (split); the normalisation statistics; the instruction embeddings."""
    ids = {id(e) for e in train_eps}
    return {
        "data": store.digest(*[a for e in episodes for a in (np.frombuffer(e.task_id.encode(), np.uint8), e.obs, e.actions)]),
        "split": store.digest(np.array([id(e) in ids for e in episodes])),
        "normalisation": store.digest(norm.obs_mean, norm.obs_std, norm.act_min, norm.act_max),
        "text": store.digest(text.numpy()),
    }


def ensure_images(cfg: RunConfig, root: Path, suite, episodes, progress: bool = True) -> tuple[ImageStore, dict]:
    """The demos' camera frames (obs.cameras at obs.image_size), rendered once by replaying each demo's
    actions from its recorded start and cached in one HDF5 file; (store, its file record). A replay
    that does not reproduce a demo's states is an error (the simulator is not deterministic)."""
    from harness.protocol.config import ConfigError

    try:
        cameras = suite.camera_names(cfg.obs.cameras)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    size, n, seed = cfg.obs.image_size, cfg.data.n_demos, cfg.data.demo_seed
    frame0 = np.cumsum([0] + [len(e.actions) for e in episodes])[:-1]
    for e, f0 in zip(episodes, frame0):
        e.frame0 = int(f0)
    if cfg.data.demos:
        return ensure_recorded_images(cfg, root, suite, episodes, cameras, progress)
    path = image_cache_path(store.cache_dir(root), suite, n, seed, cameras, size)
    images = store.load_artefact(path, lambda p: ImageStore.check(p, episodes, cameras, size), "image cache")
    if images is None:
        if any(e.start is None for e in episodes):  # a demo cache without starts: regenerate them (same demos)
            again = suite.generate_demos(n, seed, progress=progress)
            if [e.task_id for e in again] != [e.task_id for e in episodes] or any(
                    not (np.array_equal(a.obs, b.obs) and np.array_equal(a.actions, b.actions)) for a, b in zip(again, episodes)):
                raise store.ArtefactError(f"regenerating the demos of {suite.name} for their starts gave other demos")
            for a, b in zip(again, episodes):
                b.start = a.start
        envs: dict = {}
        from tqdm import tqdm

        bar = tqdm(total=len(episodes), desc=f"rendering {suite.name} demos", disable=not progress)

        def frames(e):
            if e.task_id not in envs:
                envs[e.task_id] = suite.make_camera_env(e.task_id, cameras, size)
            env = envs[e.task_id]
            obs, _ = env.reset(seed=e.start[0], options={"init_index": e.start[1]})
            demo = replay_demonstrator(suite, env, e)
            out = {c: [] for c in cameras}
            for t, a in enumerate(e.actions):
                if not np.array_equal(np.asarray(obs["state"], np.float32), e.obs[t]):
                    raise store.ArtefactError(
                        f"replaying a {e.task_id} demo from its start diverged at step {t} "
                        f"({'its demonstrator re-run' if demo else 'its recorded actions'}): the simulator is not "
                        f"deterministic here, or the cached demos were made by another demonstrator or machine; "
                        f"images cannot be rendered (regenerate the demos: remove {store.cache_dir(root) / 'demos'})")
                for c in cameras:
                    out[c].append(obs[c])
                if t + 1 < len(e.actions):
                    if demo is not None:
                        a = demo(t, a)
                    obs, *_ = env.step(a)
            return {c: np.stack(v) for c, v in out.items()}

        parts = image_parts_dir(path)  # one file per rendered demo: a stopped render resumes

        def resumable(e):
            out = read_demo_frames(parts, e, cameras, size)
            if out is None:
                out = frames(e)
                f = parts / f"{demo_digest(e)}.npz"
                store.atomic_write(f, lambda tmp: _savez(tmp, out))
            bar.update(1)
            return out

        try:
            store.atomic_write(path, lambda tmp: write_images(tmp, episodes, resumable, cameras, size))
        finally:
            bar.close()
            for env in envs.values():
                env.close()
        images = ImageStore.check(path, episodes, cameras, size)
        shutil.rmtree(parts, ignore_errors=True)
    return images, store.file_record(path)


def demo_digest(e) -> str:
    """A demo's identity for its rendered frames: its task, observations and actions."""
    return store.digest(np.frombuffer(e.task_id.encode(), np.uint8), e.obs, e.actions)


def read_demo_frames(parts: Path, e, cameras: tuple[str, ...], size: int) -> dict | None:
    """A demo's frames rendered by an earlier, stopped build of the image cache (``parts``/<digest>.npz),
    or None when there is none or it cannot be read whole (it is then rendered again)."""
    f = parts / f"{demo_digest(e)}.npz"
    if not f.exists():
        return None
    try:
        with np.load(f) as z:
            out = {c: z[c] for c in cameras}
    except (OSError, ValueError, KeyError, EOFError):
        return None
    ok = all(v.shape == (len(e.actions), size, size, 3) and v.dtype == np.uint8 for v in out.values())
    return out if ok else None


def _savez(tmp: Path, frames: dict) -> None:
    with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a path
        np.savez_compressed(fh, **frames)


def replay_demonstrator(suite, env, e):
    """What a demo's replay steps the env with: ``next_action(t, recorded)`` from the suite's demonstrator
    re-run from the demo's start (``env`` just reset there), or None for a suite without one (recorded
    demos: their recorded actions are replayed).

    The demos record actions as float32, and the demonstrators execute their own float64 actions. On a
    contact-rich suite (LIBERO) the rounding alone moves a replay of the recorded actions off the demo, by
    up to 0.09 in a state entry within 250 steps (``experiments/replay_drift.py``). So the replay asks the
    demonstrator for each action, checks that it is the recorded one in float32, and executes the
    demonstrator's own action, as the demo was made; the caller checks every state bit for bit."""
    from suites.base import CameraObs

    try:  # the demonstrator drives an env of make_env's (a CameraObs wraps one)
        demo = suite.demonstrator(env.env if isinstance(env, CameraObs) else env, e.task_id, e.start[0])
    except NotImplementedError:
        return None

    def next_action(t: int, recorded: np.ndarray) -> np.ndarray:
        a = demo.act()
        if a is None or not np.array_equal(np.asarray(a, np.float32), recorded):
            raise store.ArtefactError(
                f"re-running the {e.task_id} demonstrator from a demo's start gave another action at step {t} "
                f"than the cached demo: the demos were made by another demonstrator version; regenerate them")
        return a

    return next_action


def ensure_recorded_images(cfg: RunConfig, root: Path, suite, episodes, cameras: tuple[str, ...],
                           progress: bool = True) -> tuple[ImageStore, dict]:
    """The frames of recorded demos, streamed once from the files into the image cache (one demo in memory
    at a time; ``Suite.recorded_frames``: the files' frames, or frames rendered from their MuJoCo states
    where they hold none at obs.image_size), keyed by the files' content, cameras, size and reader."""
    layout, _files, digest = store.recorded_demos(cfg)
    size, n = cfg.obs.image_size, cfg.data.n_demos
    path = recorded_image_cache_path(store.cache_dir(root), suite, digest, n, cameras, size, suite.recorded_reader)
    images = store.load_artefact(path, lambda p: ImageStore.check(p, episodes, cameras, size), "image cache")
    if images is None:
        from tqdm import tqdm

        frames = suite.recorded_frames(cfg.data.demos, layout, cameras, size)
        bar = tqdm(total=len(episodes), desc=f"frames of {suite.name} demos", disable=not progress)

        def one(e):
            out = frames(e)
            bar.update(1)
            return out

        try:
            store.atomic_write(path, lambda tmp: write_images(tmp, episodes, one, cameras, size))
        finally:
            bar.close()
            frames.close()
        if progress and getattr(frames, "rendered", 0):
            log(f"rendered the frames of {frames.rendered} of {len(episodes)} demos from their MuJoCo states "
                f"({'+'.join(cameras)} at {size}x{size}: the files hold none at that size)")
        images = ImageStore.check(path, episodes, cameras, size)
    return images, store.file_record(path)


def build_data(cfg: RunConfig, root: Path, progress: bool = True) -> Data:
    suite, episodes, _ = ensure_demos(cfg, root, progress)
    images, record = (None, None)
    if uses_images(cfg):
        images, record = ensure_images(cfg, root, suite, episodes, progress)
    train_eps, val_eps = split_episodes(episodes, cfg.data.val_every)
    vector = obs_vector(cfg)
    features = obs_features(cfg, suite)
    norm = Normalizer.fit(train_eps, features)
    H = cfg.data.horizon
    train_ds = ChunkDataset(train_eps, suite.task_ids, H, norm, images)
    val_ds = ChunkDataset(val_eps, suite.task_ids, H, norm, images) if val_eps else None
    text = text_table(cfg, suite, root)
    dim = suite.vector_dim(vector)
    dim = features.dim(dim) if features is not None else dim
    spec = PolicySpec(dim, suite.action_dim, H, DIMS[cfg.text.encoder], suite.task_ids)
    digests = data_digests(episodes, train_eps, norm, text)
    if images is not None:
        spec = dataclasses.replace(spec, obs_mode=spec_mode(cfg), cameras=images.cameras, image_size=images.size)
        digests["images"] = record["sha256"][:16]
    return Data(suite, train_ds, val_ds, norm, text, spec, digests, cfg.obs.aug_shift if images is not None else 0,
                cfg.train.seed)


def _done(artefact: Path, marker: Path, load, what: str, need: bool = True):
    """Whether the stage of ``artefact`` is complete: its marker exists and the artefact is intact.

    The marker (written last) records the artefact's size and sha256; an artefact that no longer
    matches them (truncated, overwritten) is reported, moved aside and rebuilt like one that does not
    load (``store.load_artefact``). need: return the loaded artefact (else True), for stages whose
    caller needs it; a cache hit that only needs to know the stage is done never deserialises it."""
    if not marker.exists():
        return None
    try:
        intact = store.matches_record(artefact, store.read_json(marker).get("artefact"))
    except (OSError, ValueError):
        intact = False  # an unreadable marker: the stage is redone
    if intact is False and artefact.exists():
        def refuse(_):
            raise ValueError(f"its bytes differ from those recorded in {marker.name} (size and sha256)")
        store.load_artefact(artefact, refuse, what)  # reports it, moves it aside (or raises under --no-rebuild)
        return None
    if intact is False:
        return None
    if intact and not need:
        return True
    return store.load_artefact(artefact, load, what)


def _rank() -> int:
    """This process's rank under torchrun (0 otherwise): only rank 0 writes artefacts."""
    import os

    return int(os.environ.get("RANK", "0"))


def _keep_or_drop_ckpt(folder: Path, keep: bool) -> None:
    """After a stage's final artefact is written, its resumable checkpoint is no longer needed."""
    import os

    if not keep and os.environ.get("RANK", "0") == "0":
        shutil.rmtree(folder / "ckpt", ignore_errors=True)


# ---- stage 1: tokenizer --------------------------------------------------------------------------
def _load_tokenizer(cfg: RunConfig, path: Path) -> VQVAE:
    state = store.load_torch(path)
    tok = VQVAE(state["action_dim"], state["horizon"], cfg.tokenizer)
    tok.load_state_dict(state["model"])
    return tok.freeze()


def ensure_tokenizer(cfg: RunConfig, root: Path, data: Data | None = None, progress: bool = True) -> tuple[VQVAE, dict]:
    folder = store.tokenizer_dir(root, cfg)
    path, marker = folder / "tokenizer.pt", folder / "report.json"
    tok = _done(path, marker, lambda p: _load_tokenizer(cfg, p), "tokenizer")
    if tok is not None:
        return tok, store.read_json(marker)
    marker.unlink(missing_ok=True)
    data = data or build_data(cfg, root, progress)
    torch.manual_seed(cfg.tokenizer.seed)
    tok = VQVAE(data.spec.action_dim, cfg.data.horizon, cfg.tokenizer)
    store.write_json(folder / "config.json", store.tokenizer_preimage(cfg))
    store.write_json(folder / "manifest.json", store.manifest())
    t = cfg.tokenizer
    loop = LoopConfig(steps=t.steps, batch_size=t.batch_size, lr=t.lr, warmup=min(200, t.steps // 10),
                      seed=t.seed, ckpt_every=max(1000, t.steps // 4), threads=cfg.train.threads,
                      device=cfg.train.device, autocast=cfg.train.autocast, fused_adamw=cfg.train.fused_adamw)
    tok.set_loss_scale(data.train.actions, t.loss_scale)
    log(f"[tokenizer] training VQ-VAE K={t.codebook_size} S={t.stages} on {len(data.train)} chunks")
    summary = train(tok, len(data.train), data.train.action_batch, loop, folder, desc="tokenizer", progress=progress)
    tok.freeze()
    if _rank() > 0:  # distributed: rank 0 writes the artefacts; this rank keeps the (identical) tokenizer
        return tok, {}
    report = {"train": tok.report(data.train.actions), "train_s": summary["train_s"]}
    if data.val is not None:
        report["val"] = tok.report(data.val.actions)
    store.save_torch({"model": tok.state_dict(), "action_dim": data.spec.action_dim, "horizon": cfg.data.horizon}, path)
    report["artefact"] = store.file_record(path)
    store.write_json(marker, report)  # the completion marker, written last
    _keep_or_drop_ckpt(folder, cfg.train.keep_ckpt)
    return tok, report


# ---- stage 2: policy -----------------------------------------------------------------------------
def method_class(cfg: RunConfig):
    return METHODS.load(cfg.method)


def build_method(cfg: RunConfig, spec: PolicySpec, tokenizer):
    cls = method_class(cfg)
    cfg.method_options(cls.Options)  # validate [methods.<name>] now, before any work
    return cls(spec, cfg, tokenizer)


def policy_done(run: Path) -> bool:
    """Whether the policy stage of ``run`` is complete: ``model.pt`` matches what its marker
    ``summary.json`` recorded (size and hash; without a record, that the marker exists)."""
    marker = run / "summary.json"
    if not (marker.exists() and (run / "model.pt").exists()):
        return False
    try:
        return store.matches_record(run / "model.pt", store.read_json(marker).get("artefact")) is not False
    except (OSError, ValueError):
        return False


def policy_loop(cfg: RunConfig) -> LoopConfig:
    """The shared trainer's settings of every method's policy stage: train.steps under train.warmup and the
    cosine schedule, whatever stages the method trained before it."""
    tr = cfg.train
    return LoopConfig(steps=tr.steps, batch_size=tr.batch_size, lr=tr.lr, weight_decay=tr.weight_decay,
                      warmup=tr.warmup, grad_clip=tr.grad_clip, seed=tr.seed, threads=tr.threads,
                      log_every=tr.log_every, ckpt_every=tr.ckpt_every, device=tr.device, autocast=tr.autocast,
                      fused_adamw=tr.fused_adamw)


def trainable_parameters(model: torch.nn.Module) -> int:
    """The parameters the policy stage trains (a frozen tokenizer or a method's frozen earlier stage not
    counted): the count ``summary.json`` records as ``trainable_parameters`` and tables print."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def _load_stage(module: torch.nn.Module, path: Path) -> torch.nn.Module:
    module.load_state_dict(store.load_torch(path)["model"])
    return module


def train_stages(model, cfg: RunConfig, data: Data, run: Path, progress: bool = True) -> dict:
    """Train (or find) the method's stages before its policy stage (``Method.stages``, e.g. VQ-BeT's
    residual VQ), each through the shared trainer in ``<run>/stages/<name>/`` (train.csv, a resumable
    ckpt/, ``stage.pt`` and its completion marker ``summary.json``), then freeze it. A stage's schedule
    is its own: ``stage.steps`` steps at train.lr, warm-up min(train.warmup, steps // 10), cosine decay;
    its batches are the policy's (train.batch_size, train.seed's order). Returns {name: {"steps",
    "trainable_parameters"}} for the policy's summary ({} for methods without stages)."""
    tr, out = cfg.train, {}
    for stage in model.stages():
        folder = Path(run) / "stages" / stage.name
        path, marker = folder / "stage.pt", folder / "summary.json"
        n_params = trainable_parameters(stage.module)
        done = _done(path, marker, lambda p: _load_stage(stage.module, p), f"{cfg.method} {stage.name} stage")
        if done is None:
            marker.unlink(missing_ok=True)
            loop = dataclasses.replace(policy_loop(cfg), steps=stage.steps, warmup=min(tr.warmup, stage.steps // 10))
            log(f"[train] {cfg.method} stage {stage.name}: {n_params / 1e6:.2f} M trainable parameters, "
                f"{stage.steps} steps, before the policy stage's {tr.steps}")
            summary = train(stage.module, len(data.train), data.make_batch, loop, folder,
                            desc=f"train {cfg.method} {stage.name}", progress=progress)
            if _rank() == 0:
                spath = store.save_torch({"model": stage.module.state_dict(), "step": summary["step"]}, path)
                store.write_json(marker, summary | {"trainable_parameters": n_params, "artefact": store.file_record(spath)})
                _keep_or_drop_ckpt(folder, tr.keep_ckpt)
        stage.module.freeze()
        out[stage.name] = {"steps": stage.steps, "trainable_parameters": n_params}
    return out


def ensure_policy(cfg: RunConfig, root: Path, progress: bool = True) -> Path:
    """Train (or find) the policy of ``cfg``; returns its run directory (model.pt inside). The method's
    stages before its policy stage (``train_stages``) come first; the policy stage then takes exactly
    train.steps steps under the shared schedule (``policy_loop``), for every method alike."""
    cls = method_class(cfg)
    cfg.method_options(cls.Options)
    run = store.run_dir(root, cfg, cls)
    if _done(run / "model.pt", run / "summary.json", load_policy_state, "policy checkpoint", need=False) is not None:
        return run
    (run / "summary.json").unlink(missing_ok=True)
    data = build_data(cfg, root, progress)
    tokenizer = None
    if cls.uses_tokenizer:
        tokenizer, _ = ensure_tokenizer(cfg, root, data, progress)
    torch.manual_seed(cfg.train.seed)
    model = cls(data.spec, cfg, tokenizer)
    store.write_json(run / "config.json", store.train_preimage(cfg, cls) | {"resolved": to_dict(cfg)})
    store.write_json(run / "manifest.json", store.manifest())
    stages = train_stages(model, cfg, data, run, progress)
    tr = cfg.train
    n_params = trainable_parameters(model)
    log(f"[train] {cfg.method} on {cfg.data.suite}: {n_params / 1e6:.2f} M trainable parameters, "
        f"{len(data.train)} samples, {tr.steps} steps, seed {tr.seed}")
    summary = train(model, len(data.train), data.make_batch, policy_loop(cfg), run, desc=f"train {cfg.method}",
                    progress=progress, val_batch=data.val_batch())
    if _rank() > 0:  # distributed: rank 0 saves
        return run
    summary |= {"trainable_parameters": n_params} | ({"stages": stages} if stages else {})
    save_policy(model, cfg, data, summary, run)
    _keep_or_drop_ckpt(run, tr.keep_ckpt)
    log(f"[train] done in {summary['train_s']:.0f} s, final loss {summary['loss']:.4f}")
    return run


def save_policy(model, cfg: RunConfig, data: Data, summary: dict, run: Path) -> Path:
    """Write ``model.pt`` (weights, config, normalisation, text table, spec, digests), then the
    completion marker ``summary.json``."""
    path = store.save_torch({
        "model": model.state_dict(), "config": to_dict(cfg), "norm": data.norm.state_dict(),
        "text": data.text, "spec": dataclasses.asdict(data.spec) | {"task_ids": list(data.spec.task_ids)},
        "step": summary["step"], "digests": data.digests,
    }, run / "model.pt")
    extra = {}
    if cfg.data.demos:  # the tasks the recorded demos cover: the ones evaluated (evaluator._eval_key)
        seen = set(data.train.task.tolist()) | (set(data.val.task.tolist()) if data.val is not None else set())
        extra["demo_tasks"] = [t for i, t in enumerate(data.spec.task_ids) if i in seen]
    store.write_json(run / "summary.json", summary | extra | {"artefact": store.file_record(path)})
    return path


@dataclass
class LoadedPolicy:
    """A trained method plus everything the harness needs around it (normalisation, text table)."""

    method: object
    cfg: RunConfig
    norm: Normalizer
    text: torch.Tensor
    task_ids: tuple[str, ...]
    step: int
    run_dir: Path
    digests: dict
    device: str = "cpu"
    autocast: str = "none"
    vector: str = "state"  # the observation vector it was trained on (data.obs_vector): what its envs give

    def to(self, device: str = "cpu", autocast: str = "none") -> "LoadedPolicy":
        """Run the policy on ``device`` (eval.device), optionally under bf16 autocast (eval.autocast)."""
        self.method.to(torch.device(device))
        self.text = self.text.to(torch.device(device))
        self.device, self.autocast = device, autocast
        return self

    def obs_batch(self, obs):
        """Raw env observations, batched: (B, D), or {"state": (B, D), <camera>: (B, s, s, 3)} → the
        method's normalised input."""
        if isinstance(obs, dict):
            spec = self.method.spec
            return {"state": torch.as_tensor(self.norm.obs(np.asarray(obs["state"], dtype=np.float32)), dtype=torch.float32),
                    "images": torch.as_tensor(np.stack([np.asarray(obs[c]) for c in spec.cameras], axis=1))}
        return torch.as_tensor(self.norm.obs(np.asarray(obs, dtype=np.float32)), dtype=torch.float32)

    def act(self, obs, task_ids: list[str], guidance, generators, trace: bool = False):
        """(B, D) raw observations (or the dict of state and images) → (B, H, A) actions in env units;
        with ``trace``, (actions, the method's trace: ``Method.trace_chunk``, bit-identical actions)."""
        import contextlib

        dev = torch.device(self.device)
        o = self.obs_batch(obs)
        if dev.type != "cpu":
            o = {k: v.to(dev) for k, v in o.items()} if isinstance(o, dict) else o.to(dev)
        txt = self.text[[self.task_ids.index(t) for t in task_ids]]
        amp = torch.autocast(dev.type, dtype=torch.bfloat16) if self.autocast == "bf16" else contextlib.nullcontext()
        with torch.no_grad(), amp:
            if trace:
                a, tr = self.method.trace_chunk(o, txt, guidance, generators)
                return self.norm.unact(a.float().cpu().numpy()), {k: v.detach().float().cpu().numpy() for k, v in tr.items()}
            a = self.method.predict_chunk(o, txt, guidance, generators)
        return self.norm.unact(a.float().cpu().numpy())


def load_policy_state(path: Path) -> dict:
    """The checkpoint dict of ``model.pt``, checked for every key ``load_policy`` reads."""
    state = store.load_torch(path)
    missing = {"model", "config", "norm", "text", "spec", "step", "digests"} - set(state)
    if missing:
        raise KeyError(f"missing keys {sorted(missing)}")
    return state


def load_policy(run: Path) -> LoadedPolicy:
    path = Path(run) / "model.pt"
    state = store.load_artefact(path, load_policy_state, "policy checkpoint")
    if state is None:
        raise FileNotFoundError(f"no trained policy at {path}: run `harness train` with the same options first")
    saved = state["config"]
    if "scale" not in saved.get("text", {}):  # saved before text.scale existed: the vectors as encoded
        saved = saved | {"text": saved.get("text", {}) | {"scale": "none"}}
    cfg = from_dict(RunConfig, saved)
    spec_d = dict(state["spec"])
    spec = PolicySpec(**(spec_d | {"task_ids": tuple(spec_d["task_ids"]), "cameras": tuple(spec_d.get("cameras", ()))}))
    cls = method_class(cfg)
    tokenizer = VQVAE(spec.action_dim, spec.horizon, cfg.tokenizer) if cls.uses_tokenizer else None
    method = cls(spec, cfg, tokenizer)
    method.load_state_dict(state["model"])
    for stage in method.stages():  # trained before the policy: frozen, as the policy stage saw them
        stage.module.freeze()
    method.eval()
    return LoadedPolicy(method, cfg, Normalizer.from_state_dict(state["norm"]), state["text"], spec.task_ids,
                        state["step"], Path(run), dict(state["digests"]), vector=obs_vector(cfg))


# ---- stage 3: the codebook critic (after the policy; paper Sec. IV-D) ------------------------------------
def critic_preimage(cfg: RunConfig, train_key: str) -> dict:
    pre = {"stage": "critic", "version": CRITIC_VERSION, "train_key": train_key, "critic": to_dict(cfg.critic),
           "threads": cfg.train.threads}
    return pre | store._section({k: getattr(cfg.train, k) for k in ("device", "autocast", "fused_adamw")}, "train")


def critic_dir(cfg: RunConfig, run: Path) -> Path:
    """``<run_dir>/critics/<critic_key>``: content-addressed by the [critic] settings and the policy."""
    return Path(run) / "critics" / store.key_of(critic_preimage(cfg, Path(run).name))


def _accuracy_text(rows: list[dict], note: str) -> tuple[str, str]:
    """(markdown, csv) of the per-negative accuracy rows of ``critic.accuracy``."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows({**r, "acc_noised": f"{r['acc_noised']:.4f}", "acc_clean": f"{r['acc_clean']:.4f}"} for r in rows)
    lines = [f"Critic accuracy ({note}): the positive scored above the negative; `all` = above all seven "
             f"(InfoNCE top-1, chance 1/8).", "",
             "| negative | t ~ U(t_min, t_max) | t = 1 | pairs |", "|---|---:|---:|---:|"]
    lines += [f"| {r['negative']} | {100 * r['acc_noised']:.1f} % | {100 * r['acc_clean']:.1f} % | {r['n']} |" for r in rows]
    return "\n".join(lines) + "\n", buf.getvalue()


def _load_critic_state(path: Path) -> dict:
    state = store.load_torch(path)
    missing = {"model", "critic", "train_key"} - set(state)
    if missing:
        raise KeyError(f"missing keys {sorted(missing)}")
    return state


def ensure_critic(cfg: RunConfig, root: Path, progress: bool = True, force: bool = False) -> Path:
    """Train (or find) the critic of the policy of ``cfg``; returns ``critic_dir(cfg, run)``.

    Critics of one policy with different [critic] settings live side by side; ``force`` retrains this
    one from scratch. The policy's observation encoder is copied into the critic and frozen."""
    root = Path(root)
    crit = METHODS.critic_module(cfg.method)
    run = ensure_policy(cfg, root, progress)
    folder = critic_dir(cfg, run)
    if force and folder.exists():
        shutil.rmtree(folder)  # a forced critic starts over, never resumes
    if _done(folder / "critic.pt", folder / "summary.json", _load_critic_state, "critic", need=False) is not None:
        return folder
    (folder / "summary.json").unlink(missing_ok=True)
    policy = load_policy(run)
    data = build_data(cfg, root, progress)
    tok = policy.method.tokenizer
    train_data = crit.ContrastiveData(data.train, data.text, tok)
    c = cfg.critic
    torch.manual_seed(c.seed)
    critic = crit.Critic.for_method(policy.method, policy.text.shape[1], c)
    store.write_json(folder / "config.json", critic_preimage(cfg, run.name))
    store.write_json(folder / "manifest.json", store.manifest())
    loop = LoopConfig(steps=c.steps, batch_size=c.batch_size, lr=c.lr, warmup=min(200, c.steps // 10), seed=c.seed,
                      threads=cfg.train.threads, ckpt_every=max(1000, c.steps // 4), device=cfg.train.device,
                      autocast=cfg.train.autocast, fused_adamw=cfg.train.fused_adamw)
    n_params = sum(p.numel() for p in critic.parameters() if p.requires_grad)
    log(f"[critic] {n_params / 1e6:.2f} M trainable parameters, {len(train_data)} positives "
        f"× (1 + {len(crit.NEGATIVES)} negatives), {c.steps} steps")
    summary = train(critic, len(train_data), train_data.batch, loop, folder, desc="critic", progress=progress)
    if _rank() > 0:  # distributed: rank 0 saves
        return folder
    cpath = store.save_torch({"model": critic.state_dict(), "critic": to_dict(c), "train_key": run.name,
                              "step": summary["step"], "dims": {"obs_dim": data.spec.obs_dim, "text_dim": data.text.shape[1],
                                                                "seq_len": tok.seq_len, "codebook_size": tok.codebook_size}},
                             folder / "critic.pt")
    held_out = data.val is not None
    eval_data = crit.ContrastiveData(data.val, data.text, tok) if held_out else train_data
    rows = crit.accuracy(critic, eval_data, seed=c.seed)
    md, table = _accuracy_text(rows, "held-out demos" if held_out else "TRAINING demos (data.val_every = 0)")
    store.write_text(folder / "critic_accuracy.md", md)
    store.write_text(folder / "critic_accuracy.csv", table)
    store.write_json(folder / "summary.json", summary | {"accuracy": rows, "artefact": store.file_record(cpath)})
    _keep_or_drop_ckpt(folder, cfg.train.keep_ckpt)
    log(f"[critic] done in {summary['train_s']:.0f} s, final loss {summary['loss']:.4f}\n{md}")
    return folder


def load_critic(folder: Path, policy: LoadedPolicy):
    """The trained critic of ``policy``, frozen and in eval mode, for ``Guidance.critic``."""
    from harness.protocol.config import ConfigError

    path = Path(folder) / "critic.pt"
    state = store.load_artefact(path, _load_critic_state, "critic")
    if state is None:
        raise FileNotFoundError(f"no critic at {path}: run `harness train-critic` with the policy's options first")
    if state["train_key"] != policy.run_dir.name:
        raise ConfigError(f"{path} was trained for policy {state['train_key']}, not {policy.run_dir.name}")
    crit = METHODS.critic_module(policy.cfg.method)
    critic = crit.Critic.for_method(policy.method, policy.text.shape[1], from_dict(CriticConfig, state["critic"], "critic"))
    critic.load_state_dict(state["model"])
    critic.to(torch.device(policy.device))
    try:
        critic.check_encoder(policy.method)
    except ValueError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return critic.requires_grad_(False).eval()
