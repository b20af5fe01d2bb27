"""Where sweeps run: the local process pool (default) or Ray (``--backend ray``, docs/scale.md).

A backend does two things for ``sweeps.run_configs``: ``map`` a stage function over items (the
tokenizers, policies, critics; each item declares the CPUs and GPUs it needs) and ``evaluate`` the
cells. Both backends run the same functions and write through the same content-addressed store, so
a result never depends on the backend: the rows of a cell are identical, timing aside.

The local backend is ``jobs`` spawned processes (one cell per process, each evaluating in-process).

The Ray backend runs every training and critic training as a Ray task, and splits each evaluation
into shards: consecutive groups of episodes (``eval.batch_envs`` per group) cut from the full job
list, about ``shard_episodes`` episodes each, so many workers share one cell. A shard appends its rows
to ``<eval dir>/shards/<first group>-<last group>.csv`` as they finish (fsync'd, the evaluator's own
loop); a worker that dies mid-shard is retried by Ray and the retry resumes from the rows present, so
no row is lost or duplicated (``<eval dir>/ray-attempts.log`` lists every attempt: shard, pid, node). When every shard of a cell is done, the driver merges them into
``episodes.csv`` (each episode exactly once, checked) and writes ``DONE``. Sequential evaluations
(``eval.until_ci``) run as one task: their stopping rule needs every round before the next.
On a cluster the results root must be shared storage mounted at the same path on every node; the
backend checks it at start.
"""
from __future__ import annotations

import os
import sys
import uuid
from pathlib import Path

from tqdm import tqdm

ATTEMPTS = "ray-attempts.log"  # <eval dir>/ray-attempts.log: one line per shard attempt (retries show twice)
EVAL_GPU_SHARE = 0.25  # the GPU share an evaluation shard on CUDA declares (4 shards per GPU; envs step on CPUs)


def resources(cfg, stage: str) -> dict:
    """The Ray resources a stage of ``cfg`` declares: its torch threads as CPUs, a GPU when on CUDA."""
    if stage == "eval":
        gpu = EVAL_GPU_SHARE if cfg.eval.device.startswith("cuda") else 0
        return {"num_cpus": cfg.eval.threads, "num_gpus": gpu}
    return {"num_cpus": cfg.train.threads, "num_gpus": 1 if cfg.train.device.startswith("cuda") else 0}


# ---- the stage tasks a backend runs (module-level: spawned processes and Ray pickle them by name) --------
def eval_task(args) -> tuple:
    """(cell, eval dir) of one cell: ``(cell, cfg, run dir, critic dir, force, progress)``."""
    cell, cfg, run, critic, force, progress = args
    from harness.stages.evaluator import evaluate

    return cell, str(evaluate(run, cfg, progress=progress, force=force, critic_dir=critic))


def train_task(args) -> str:
    cfg, root, progress = args
    from harness.stages.pipeline import ensure_policy

    return str(ensure_policy(cfg, root, progress=progress))


def tokenize_task(args) -> str:
    cfg, root, progress = args
    from harness.protocol import store
    from harness.stages.pipeline import ensure_tokenizer

    ensure_tokenizer(cfg, root, progress=progress)
    return str(store.tokenizer_dir(root, cfg))


def critic_task(args) -> str:
    cfg, root, progress = args
    from harness.stages.pipeline import ensure_critic

    return str(ensure_critic(cfg, root, progress=progress))


class LocalBackend:
    """``jobs`` spawned processes on this machine (never forked: MuJoCo's GL contexts)."""

    name = "local"

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, jobs)

    def map(self, fn, items: list, desc: str = "", progress: bool = True, res: list[dict] | None = None) -> list:
        """``map`` in ``jobs`` processes (results in order, a progress bar over finished items), or in
        this process when jobs <= 1 (the items then show their own progress bars)."""
        if self.jobs <= 1 or len(items) <= 1:
            return list(map(fn, items))
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from multiprocessing import get_context

        from harness.stages.procs import init_worker

        out = [None] * len(items)
        n = min(self.jobs, len(items))
        with ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn"), initializer=init_worker) as pool:
            futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
            with tqdm(total=len(items), desc=f"{desc} ({n} in parallel)", disable=not progress) as bar:
                for fut in as_completed(futures):
                    out[futures[fut]] = fut.result()
                    bar.update(1)
        return out

    def evaluate(self, args: list[tuple], progress: bool = True):
        """Yield (cell, eval dir) per ``eval_task`` argument tuple, in order."""
        if self.jobs <= 1:
            yield from map(eval_task, args)
            return
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        from harness.stages.procs import init_worker

        pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=get_context("spawn"), initializer=init_worker)
        try:
            yield from pool.map(eval_task, args)
        finally:
            pool.shutdown(cancel_futures=True)

    def close(self) -> None:
        pass


class BackendError(RuntimeError):
    """The backend cannot run here (one line: what is wrong and how to fix it)."""


def make_backend(name: str, jobs: int = 1, address: str | None = None, root: Path | None = None,
                 shard_episodes: int = 20):
    if name == "local":
        if address:
            raise BackendError("--ray-address needs --backend ray")
        return LocalBackend(jobs)
    if name == "ray":
        return RayBackend(address, root, shard_episodes)
    raise BackendError(f"unknown backend {name!r}: use local or ray")


# ---- Ray ------------------------------------------------------------------------------------------
def _ray_call(fn, item):
    """A stage function in a Ray worker (the harness's own environment: MUJOCO_GL before any import)."""
    import harness  # noqa: F401  (sets MUJOCO_GL and the offline flags before a simulator is imported)

    return fn(item)


def _ray_shard(job, groups: list, path: str) -> int:
    """Run one shard of an evaluation: its groups' missing rows are appended to ``path`` (resuming from
    the rows present when Ray retries a shard whose worker died). Returns the shard's row count."""
    from harness.stages.evaluator import run_rows

    p = Path(path)
    with (p.parents[1] / ATTEMPTS).open("a") as f:  # one line per attempt: which worker ran which shard
        f.write(f"{p.stem} pid={os.getpid()} node={os.uname().nodename}\n")
        f.flush()
        os.fsync(f.fileno())
    return len(run_rows(job, p, [groups], workers=1, skip=job.done))


def _ray_whole(job) -> int:
    """A sequential (``until_ci``) evaluation as one task, appending to its ``episodes.csv``."""
    from harness.stages.evaluator import run_rows

    return len(run_rows(job, job.out / "episodes.csv", job.groups, workers=1))


def _probe(path: str, token: str) -> str | None:
    """On one node: None when the results root there holds the driver's probe file, else the node."""
    p = Path(path)
    ok = p.exists() and p.read_text() == token
    return None if ok else os.uname().nodename


class RayBackend:
    """Trainings, critics and evaluation shards as Ray tasks with declared resources."""

    name = "ray"

    def __init__(self, address: str | None, root: Path | None, shard_episodes: int = 20):
        try:
            import ray
        except ImportError as exc:
            raise BackendError("--backend ray needs Ray: pip install -c constraints-cpu.txt -e '.[ray]'") from exc
        if shard_episodes < 1:
            raise BackendError(f"--shard-episodes {shard_episodes}: must be at least 1")
        self.ray, self.shard_episodes, self.owned = ray, shard_episodes, False
        if not ray.is_initialized():
            repo = str(Path(__file__).resolve().parents[2])
            env = {"PYTHONPATH": os.pathsep.join(p for p in (repo, os.environ.get("PYTHONPATH", "")) if p),
                   "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
            kwargs = {"include_dashboard": False, "log_to_driver": True, "runtime_env": {"env_vars": env}}
            try:
                if address:
                    ray.init(address=address, **kwargs)
                else:  # a local Ray with this machine's cores
                    ray.init(num_cpus=os.cpu_count(), **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise BackendError(f"could not connect to Ray at {address or 'a new local Ray'}: {first} "
                                   f"(start one with `ray start --head`, or drop --ray-address)") from exc
            self.owned = True
        if root is not None:
            self.check_shared(Path(root))

    # -- the results root must be the same folder on every node --------------------------------------
    def check_shared(self, root: Path) -> None:
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from harness.protocol import store

        root = Path(root).resolve()
        token = uuid.uuid4().hex
        probe = root / f".ray-probe-{token[:8]}"
        store.write_text(probe, token)
        try:
            nodes = [n for n in self.ray.nodes() if n.get("Alive")]
            fn = self.ray.remote(_probe)
            refs = [fn.options(num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
                    .remote(str(probe), token) for n in nodes]
            missing = [m for m in self.ray.get(refs) if m]
        finally:
            probe.unlink(missing_ok=True)
        if missing:
            raise BackendError(f"the results root {root} is not shared with Ray node(s) {', '.join(missing)}: put it "
                               f"on storage every node mounts at the same path (NFS, a cluster file system) and "
                               f"pass that path as --results")

    def _wait(self, refs: list, desc: str, progress: bool, poll=None, total: int = 0):
        """Yield (index, result) as tasks finish, with a progress bar (``poll()`` → units done so far)."""
        ray = self.ray
        index = {r: i for i, r in enumerate(refs)}
        pending = list(refs)
        bar = tqdm(total=total or len(refs), desc=desc, disable=not progress)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for r in done:
                    try:
                        result = ray.get(r)
                    except ray.exceptions.RayTaskError as exc:  # re-raise the task's own exception (one line)
                        raise exc.as_instanceof_cause() from None
                    yield index[r], result
                if poll is not None:
                    bar.n = poll()
                    bar.refresh()
                elif done:
                    bar.update(len(done))
        finally:
            bar.close()

    def map(self, fn, items: list, desc: str = "", progress: bool = True, res: list[dict] | None = None) -> list:
        if not items:
            return []
        remote = self.ray.remote(_ray_call)
        res = res or [{"num_cpus": 1}] * len(items)
        refs = [remote.options(max_retries=3, **r).remote(fn, item) for item, r in zip(items, res)]
        out = [None] * len(items)
        for i, result in self._wait(refs, f"{desc} (ray)", progress):
            out[i] = result
        return out

    def evaluate(self, args: list[tuple], progress: bool = True):
        """Open every cell here (cache hits need no task), shard the unfinished ones across the cluster,
        merge each cell's shards when they are all done; yield (cell, eval dir) in order."""
        from harness.stages.evaluator import (
            SHARDS,
            EvalJob,
            eval_rounds,
            open_eval,
            read_rows,
        )

        ray = self.ray
        shard_fn, whole_fn = ray.remote(_ray_shard), ray.remote(_ray_whole)
        outs: dict[int, Path] = {}
        jobs: dict[int, EvalJob] = {}
        refs, owner, shard_paths = [], [], []
        for i, (cell, cfg, run, critic, force, _) in enumerate(args):
            job = open_eval(run, cfg, force, critic)
            if isinstance(job, Path):
                outs[i] = job
                continue
            jobs[i] = job
            res = resources(cfg, "eval")
            if job.ev.until_ci > 0:
                refs.append(whole_fn.options(max_retries=3, **res).remote(job))
                owner.append(i)
                shard_paths.append(job.out / "episodes.csv")
                continue
            (full,) = eval_rounds(job.task_ids, job.ev)
            per = max(1, self.shard_episodes // max(1, job.ev.batch_envs))
            todo = {tuple(g) for g in job.groups[0]}
            (job.out / SHARDS).mkdir(exist_ok=True)
            for a in range(0, len(full), per):
                part = [g for g in full[a:a + per] if tuple(g) in todo]
                if not part:
                    continue
                path = job.out / SHARDS / f"{a:05d}-{min(a + per, len(full)) - 1:05d}.csv"
                refs.append(shard_fn.options(max_retries=3, **res).remote(job, part, str(path)))
                owner.append(i)
                shard_paths.append(path)
        left = {i: owner.count(i) for i in set(owner)}
        total = sum(j.n_todo for j in jobs.values())
        start = {p: _count_rows(p) for p in shard_paths}
        final: dict = {}  # shard path -> rows, frozen when its cell is merged (the shard files are then gone)

        def rows_done() -> int:
            return sum(max(0, final.get(p, _count_rows(p)) - start[p]) for p in shard_paths)

        cells_bar = tqdm(total=len(args), desc="cells done (ray)", disable=not progress, position=1)
        cells_bar.update(len(outs))
        nxt = 0
        try:
            for k, _ in self._wait(refs, f"episodes across the cluster ({len(refs)} shards)", progress,
                                   poll=rows_done, total=total):
                i = owner[k]
                left[i] -= 1
                if left[i] == 0:
                    final.update({p: _count_rows(p) for p, o in zip(shard_paths, owner) if o == i})
                    outs[i] = _merge(jobs[i], read_rows)
                    cells_bar.update(1)
                while nxt in outs:
                    yield args[nxt][0], outs[nxt]
                    nxt += 1
            while nxt < len(args):
                yield args[nxt][0], outs[nxt]
                nxt += 1
        finally:
            cells_bar.close()

    def close(self) -> None:
        if self.owned:
            self.ray.shutdown()


def _count_rows(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


def _merge(job, read_rows) -> Path:
    """The rows of ``episodes.csv`` and every shard, each episode exactly once, finished."""
    from harness.stages.evaluator import SHARDS, eval_rounds, finish_eval

    rows = read_rows(job.out / "episodes.csv", strict=True)
    shards = sorted((job.out / SHARDS).glob("*.csv")) if (job.out / SHARDS).exists() else []
    for p in shards:
        rows += read_rows(p, strict=True)
    seen: dict = {}
    for r in rows:
        key = (r["task"], int(r["episode"]))
        if key in seen:
            raise RuntimeError(f"{job.out}: episode {key} appears twice across its shards (a harness bug; "
                               f"delete {job.out / SHARDS} and rerun)")
        seen[key] = r
    if job.ev.until_ci <= 0:
        want = {j for rnd in eval_rounds(job.task_ids, job.ev) for g in rnd for j in g}
        missing = want - set(seen)
        if missing:
            raise RuntimeError(f"{job.out}: {len(missing)} episodes missing after every shard finished, e.g. "
                               f"{sorted(missing)[0]}; rerun the sweep to complete them")
    print(f"[ray] merged {len(shards)} shard(s) into {job.out / 'episodes.csv'}", file=sys.stderr, flush=True)
    return finish_eval(job, rows)

