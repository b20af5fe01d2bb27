"""Sweeps: TOML specs expanded into cells; each cell is a (method, config overrides) pair.

A spec has ``methods`` and a ``[grid]`` of field → list (their product), optional ``[[zip]]`` groups
(fields of equal-length lists that vary together, multiplied with the grid), and/or explicit
``[[cells]]`` (``method = ...`` plus field = value pairs). Shipped specs live in
``harness/specs/sweeps/`` (cfg, critic, codebook, table1); ``--spec FILE`` runs any other.

Running a cell is ``ensure_policy`` (a cache hit unless a *training* field changed, so guidance
sweeps train nothing) then ``evaluate`` (a cache hit once its DONE marker exists; an interrupted
evaluation resumes from its rows). Methods without CFG or critic collapse the guidance fields to
their neutral values, so they contribute one cell instead of repeating it.
"""
from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from harness.protocol.config import (
    SEED_KEYS,
    ConfigError,
    RunConfig,
    parse_override,
    resolve,
)

NEUTRAL = {"eval.cfg_weight": 1.0, "eval.critic_lambda": 0.0, "eval.critic_step": "eq11"}


@dataclass(frozen=True)
class Cell:
    method: str
    settings: tuple[tuple[str, object], ...]  # (dotted field, value), in spec order

    def overrides(self) -> list[tuple[tuple[str, ...], object]]:
        """Typed overrides for ``config.resolve`` (no round trip through text)."""
        return [(tuple(k.split(".")), v) for k, v in self.settings]

    @property
    def label(self) -> str:
        short = {"eval.cfg_weight": "w", "eval.critic_lambda": "λ", "tokenizer.codebook_size": "K",
                 "train.seed": "seed", "eval.critic_step": "step"}
        skip = {"tokenizer.seed", "critic.seed"}  # shown once, as the training seed
        return " ".join([self.method] + [f"{short.get(k, k)}={v:g}" if isinstance(v, float) else
                                         f"{short.get(k, k)}={v}" for k, v in self.settings if k not in skip])


def spec_names() -> list[str]:
    from harness import specs

    return specs.names("sweeps")


def load_spec(name_or_path: str, is_file: bool = False) -> dict:
    """A shipped sweep spec by name, or a TOML file (``is_file``: from ``--spec``, so never a name)."""
    from harness import specs

    return specs.read("sweeps", name_or_path, "sweep", "--spec", is_file)


def _method_caps(method: str) -> tuple[bool, bool]:
    from harness.protocol.registry import METHODS

    entry = METHODS.entry(method)  # unknown names fail here, with the closest names
    return entry.guidance is not None, entry.critic is not None


def expand(spec: dict, methods: list[str] | None = None, values: dict[str, list] | None = None,
           seeds: list[int] | None = None) -> list[Cell]:
    """Spec (+ CLI ``--methods``, value overrides such as ``--weights``, ``--seeds``) → unique cells in order.

    seeds: every cell once per training seed (train.seed, tokenizer.seed and critic.seed together)."""
    unknown = set(spec) - {"name", "description", "methods", "grid", "zip", "cells"}
    if unknown:
        raise ConfigError(f"sweep spec: unknown key {sorted(unknown)[0]!r}; valid: name, description, methods, grid, zip, cells")
    grid = dict(spec.get("grid", {}))
    grid.update(values or {})
    for key, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"sweep grid {key!r}: expected a non-empty list of values")
    zips = spec.get("zip", [])
    for group in zips:
        lengths = {len(v) for v in group.values()}
        if len(lengths) != 1:
            raise ConfigError(f"sweep zip group {sorted(group)}: lists must have equal lengths, got {sorted(lengths)}")
    cells: list[Cell] = []
    for c in spec.get("cells", []):
        c = dict(c)
        if "method" not in c:
            raise ConfigError("sweep [[cells]] entry without method = ...")
        m = c.pop("method")
        if methods and m not in methods:
            continue
        cells.append(_cell(m, list(c.items())))
    for m in methods or spec.get("methods", []):
        if not grid and not zips:
            if not spec.get("cells"):
                cells.append(_cell(m, []))
            continue
        keys = list(grid)
        zip_rows = [list(zip(*[[(k, v) for v in g[k]] for k in g])) for g in zips] or [[()]]
        for combo in itertools.product(*[grid[k] for k in keys]):
            base = list(zip(keys, combo))
            for zrow in itertools.product(*zip_rows):
                cells.append(_cell(m, base + [kv for part in zrow for kv in part]))
    if seeds:  # every cell once per training seed, the seeds of one cell side by side
        cells = [Cell(c.method, c.settings + tuple((k, s) for k in SEED_KEYS)) for c in cells for s in seeds]
    seen, unique = set(), []
    for c in cells:
        if c not in seen:
            seen.add(c)
            unique.append(c)
    return unique


def _cell(method: str, settings: list[tuple[str, object]]) -> Cell:
    has_cfg, has_critic = _method_caps(method)
    out = []
    lam = dict(settings).get("eval.critic_lambda")
    for k, v in settings:
        if (k == "eval.cfg_weight" and not has_cfg) or (k in ("eval.critic_lambda", "eval.critic_step") and not has_critic):
            v = NEUTRAL[k]
        if k == "eval.critic_step" and lam == 0:  # no critic guidance: the step rule is moot
            v = NEUTRAL[k]
        out.append((k, v))
    return Cell(method, tuple(out))


# ---- running -------------------------------------------------------------------------------------
def cell_config(cell: Cell, preset: str | None, config_file, base_overrides, suite: str | None) -> RunConfig:
    return resolve(preset, config_file, list(base_overrides) + cell.overrides(), method=cell.method, suite=suite)


def _one_worker(cfg: RunConfig) -> RunConfig:
    """With several cells evaluated in parallel processes, each runs its episodes in-process (the worker
    count is not part of any key, so rows are unchanged). Thread counts ARE part of the keys and are
    never changed here: with the default of one thread per process, ``--jobs 2`` fills 2 cores."""
    return dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, workers=1))


def prepare(configs: list[RunConfig], root: Path, jobs: int = 1, progress: bool = True,
            backend=None) -> list[tuple[Path, Path | None]]:
    """Stages 1-3 of every cell, each distinct artefact once (cache hits when done): the demos, then the
    shared tokenizers, the policies and the critics, each stage on ``backend`` (default: ``jobs`` local
    processes). Returns (run dir, critic dir or None) per config."""
    from harness.protocol import store
    from harness.scale.backends import (
        LocalBackend,
        critic_task,
        resources,
        tokenize_task,
        train_task,
    )
    from harness.stages.pipeline import critic_dir, method_class, policy_done

    backend = backend or LocalBackend(jobs)
    quiet = backend.name != "local" or backend.jobs > 1  # parallel items: one bar for the stage, none per item

    def stage(fn, cfgs, desc):
        par = quiet and len(cfgs) > 1
        backend.map(fn, [(c, root, progress and not par) for c in cfgs], desc, progress,
                    [resources(c, "train") for c in cfgs])

    tokenizers = {}
    for cfg in configs:
        if method_class(cfg).uses_tokenizer:
            tokenizers.setdefault(store.tokenizer_dir(root, cfg), cfg)
    todo = [cfg for d, cfg in tokenizers.items() if not (d / "report.json").exists()]
    runs = {store.run_dir(root, cfg, method_class(cfg)): cfg for cfg in configs}
    to_train = [cfg for run, cfg in runs.items() if not policy_done(run)]
    # the scripted demos once, in this process (eval.workers processes where that pays), before any parallel
    # stage reads them: two jobs generating the same demos would each pay for them
    from harness.stages.pipeline import ensure_demos

    for cfg in {(c.data.suite, c.data.n_demos, c.data.demo_seed, c.data.demo_noise, c.data.demo_noise_until): c
                for c in todo + to_train if not c.data.demos}.values():
        ensure_demos(cfg, root, progress, workers=max(getattr(backend, "jobs", 1), cfg.eval.workers))
    stage(tokenize_task, todo, f"training {len(todo)} tokenizers")
    todo = to_train
    stage(train_task, todo, f"training {len(todo)} policies")
    critics = {}
    for cfg in configs:
        if cfg.eval.critic_lambda > 0:
            critics.setdefault(critic_dir(cfg, store.run_dir(root, cfg, method_class(cfg))), cfg)
    todo = [c for d, c in critics.items() if not (d / "summary.json").exists()]
    stage(critic_task, todo, "training critics")
    out = []
    for cfg in configs:
        run = store.run_dir(root, cfg, method_class(cfg))
        out.append((run, critic_dir(cfg, run) if cfg.eval.critic_lambda > 0 else None))
    return out


def run_sweep(cells: list[Cell], preset, config_file, base_overrides, suite, root: Path, force=False,
              jobs: int = 1, progress: bool = True, backend=None) -> list[tuple[Cell, Path]]:
    """Run every cell: training first, each distinct artefact once (guidance cells share one
    checkpoint), then the evaluations; on ``backend`` (default: ``jobs`` local processes)."""
    configs = [cell_config(c, preset, config_file, base_overrides, suite) for c in cells]  # validate all first
    return run_configs(cells, configs, root, force, jobs, progress, backend)


def run_configs(cells: list[Cell], configs: list[RunConfig], root: Path, force=False, jobs: int = 1,
                progress: bool = True, backend=None) -> list[tuple[Cell, Path]]:
    """``run_sweep`` on resolved configs (one per cell), e.g. a whole reproduction plan at once."""
    from harness.scale.backends import LocalBackend
    from harness.stages.evaluator import finished_eval
    from harness.stages.pipeline import log

    backend = backend or LocalBackend(jobs)
    prepared = prepare(configs, root, jobs, progress, backend)
    inline = backend.name == "local" and backend.jobs <= 1
    if not inline:
        configs = [_one_worker(cfg) for cfg in configs]
    bar = tqdm(total=len(cells), desc="evaluations", disable=not progress or backend.name != "local")
    args = [(c, cfg, run, critic, force, progress and inline)
            for c, cfg, (run, critic) in zip(cells, configs, prepared)]
    # Finished evaluations are found here, before any worker starts (a cached sweep spawns nothing).
    hits = {} if force else {i: out for i, (_, cfg, run, critic, _, _) in enumerate(args)
                             if (out := finished_eval(run, cfg, critic)) is not None}
    todo = [a for i, a in enumerate(args) if i not in hits]
    bar.update(len(hits))
    done: dict[int, Path] = {}
    try:
        computed = backend.evaluate(todo, progress) if todo else iter(())
        for i, (cell, out) in zip([i for i in range(len(args)) if i not in hits], computed):
            done[i] = Path(out)
            bar.update(1)
            bar.set_postfix_str(cell.label)
    finally:
        bar.close()
    results = [(a[0], done[i] if i in done else hits[i]) for i, a in enumerate(args) if i in done or i in hits]
    log(f"[sweep] {len(results)} evaluations done")
    return results


def parse_values(text: str | None, cast=float) -> list | None:
    if not text:
        return None
    try:
        return [cast(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise ConfigError(f"could not read the list {text!r}: expected comma-separated numbers like 1,2,4") from exc


def parse_grid(items: list[str]) -> dict[str, list]:
    """``--grid model.layers=2,4`` → {"model.layers": [2, 4]} (values read as TOML scalars)."""
    out = {}
    for item in items:
        keys, _ = parse_override(item.split("=", 1)[0] + "=0")
        raw = item.split("=", 1)[1] if "=" in item else ""
        vals = []
        for v in raw.split(","):
            _, val = parse_override(f"x={v}")
            vals.append(val)
        out[".".join(keys)] = vals
    return out
