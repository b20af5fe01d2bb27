"""Reproduction plans (``harness reproduce``) and cost estimates (``harness plan``, the plans' ETA).

A plan is a TOML file in ``harness/specs/reproduce/`` (or any path)::

    name = "cpu"
    description = "..."                # printed at start
    suite = "metaworld-goal"
    preset = "cpu"
    overrides = ["eval.episodes=3"]    # applied to every cell (matched protocol)
    seeds = [0]                        # training seeds (train.seed, tokenizer.seed, critic.seed together)
    jobs = 2                           # processes for independent trainings and evaluations
    cuts = ["..."]                     # what the plan leaves out relative to the paper, printed at start
    headline = "vqactflow"             # the method whose per-task table closes the run
    tables = ["libero-goal", ...]      # paper tables rendered at the end (harness/specs/tables)
    figures = ["cfg-sweep", ...]       # paper figures drawn at the end (harness/specs/figures)
    latency_repeats = 10               # 0: no latency benchmark
    [[sweeps]]                         # each a sweep spec with optional value lists
    name = "cfg"
    methods = ["vqactflow"]
    weights = [1.0, 2.0]               # also: lambdas, sizes, grid = {key = [values]}, set = ["k=v"],
                                       # suite = "..." (this sweep on another suite than the plan's)

Every cell of every sweep is trained first (each distinct artefact once, ``jobs`` at a time), then
evaluated; everything is content-addressed, so an interrupted plan resumes where it stopped and a
finished one is a cache hit. Before it starts, a plan prints what it will compute and an estimate
of the time from throughput measured on this machine (``throughput``).
"""
from __future__ import annotations

import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from harness.protocol.config import ConfigError

_PLAN_KEYS = {"name", "description", "suite", "preset", "overrides", "seeds", "jobs", "cuts", "headline", "tables",
              "figures", "latency_repeats", "sweeps", "estimate"}
_SWEEP_KEYS = {"name", "methods", "weights", "lambdas", "sizes", "grid", "set", "suite"}

# Throughput measured on this project's 2-core machine (docs/results.md: `harness plan` prints the
# source of every figure it uses); a results root with finished runs replaces them with its own.
DEFAULT_S_PER_STEP = {"vqactflow": 0.16, "discrete_policy": 0.17, "cfm": 0.55, "mtact": 0.19, "vqbet": 0.035}
DEFAULT_TOKENIZER_S_PER_STEP = 0.06
DEFAULT_CRITIC_S_PER_STEP = 0.12
DEFAULT_EPISODE_S = {"pointmass-goal": 0.05, "metaworld-goal": 1.1, "metaworld-mt10": 1.6,
                     # the 20 Hz robot suites, one worker, state observations (docs/results.md): libero-goal's
                     # 50-episode cells took about 10 min each (AMD EPYC, 2026-12-17); robosuite-pick4, the median
                     # of 120 MT-ACT episodes (Intel Xeon, 2026-12-17); robosuite-bimanual, VQActFlow's 400-step
                     # episodes beside one other job (Intel Xeon, 2026-12-18). Before these, every robot suite fell
                     # back to 1.5 s per episode. The other LIBERO suites take libero-goal's figure (the same
                     # simulator and robot; not measured on their own).
                     "libero-goal": 12.0, "libero-90": 12.0, "libero-10": 12.0, "libero-spatial": 12.0,
                     "libero-object": 12.0, "robosuite-pick4": 6.0, "robosuite-bimanual": 25.0}
# image observations at the cpu preset (bench/vision_cost.py): a training step ~1.6x a state step, and
# an episode renders a frame per step (~10-20 ms at 64² on llvmpipe, ~3x a state episode of metaworld)
IMAGE_TRAIN_FACTOR, IMAGE_EPISODE_FACTOR = 1.6, 3.0
# seconds to render one scripted demo's frames into the image cache (its demonstrator re-run with the
# cameras on): libero-goal, agentview + wrist at 64², 12 s per demo beside one training (Intel Xeon,
# 2026-12-18); other suites' demos are shorter and cheaper to render. A stopped render's parts
# (``<cache>.parts``, one file per demo) calibrate it: their write times' spread per demo.
DEFAULT_RENDER_S = {"libero-goal": 12.0, "libero-90": 12.0}
DEFAULT_RENDER_S_OTHER = 1.0


def render_progress(cache: Path) -> tuple[int, float | None]:
    """(demos already rendered, seconds per demo measured from their write times, None below 3 parts)
    of a stopped build of the image cache ``cache``."""
    from harness.stages.data import image_parts_dir

    times = sorted(f.stat().st_mtime for f in image_parts_dir(cache).glob("*.npz"))
    return len(times), ((times[-1] - times[0]) / (len(times) - 1) if len(times) >= 3 else None)


def plan_names() -> list[str]:
    from harness import specs

    return specs.names("reproduce")


def load_plan(name_or_path: str) -> dict:
    from harness import specs

    plan = specs.read("reproduce", name_or_path, "reproduce plan", "--plan")
    bad = set(plan) - _PLAN_KEYS
    if bad:
        raise ConfigError(f"reproduce plan {name_or_path}: unknown keys {sorted(bad)}; valid: {sorted(_PLAN_KEYS)}")
    for i, sw in enumerate(plan.get("sweeps", [])):
        bad = set(sw) - _SWEEP_KEYS
        if bad:
            raise ConfigError(f"reproduce plan {name_or_path}, sweep {i}: unknown keys {sorted(bad)}; valid: {sorted(_SWEEP_KEYS)}")
    return plan


@dataclass
class PlannedCell:
    sweep: str
    cell: object  # sweeps.Cell
    cfg: object  # RunConfig


def plan_cells(plan: dict, suite: str, extra_overrides=(), config_file=None) -> list[PlannedCell]:
    """Every (sweep, cell, resolved config) of ``plan`` on ``suite`` (validated before any work)."""
    from harness.scale.sweeps import cell_config, expand, load_spec

    out, seen = [], set()
    for sw in plan.get("sweeps", []):
        spec = load_spec(sw["name"])
        values = {}
        for key, field in (("weights", "eval.cfg_weight"), ("lambdas", "eval.critic_lambda"),
                           ("sizes", "tokenizer.codebook_size")):
            if key in sw:
                values[field] = list(sw[key])
        values.update({k: list(v) for k, v in sw.get("grid", {}).items()})
        cells = expand(spec, sw.get("methods"), values or None, seeds=plan.get("seeds"))
        overrides = list(plan.get("overrides", [])) + list(sw.get("set", [])) + list(extra_overrides)
        sweep_suite = sw.get("suite") or suite
        for c in cells:
            cfg = cell_config(c, plan["preset"], config_file, overrides, sweep_suite)
            key = json.dumps([sweep_suite, c.method, c.settings, overrides], default=str)
            if key not in seen:
                seen.add(key)
                out.append(PlannedCell(sw["name"], c, cfg))
    return out


# ---- throughput and cost ----------------------------------------------------------------------------
def throughput(root: Path, suite: str) -> dict:
    """Seconds per training step per method, per tokenizer / critic step, and per evaluation episode
    (one worker) and per scripted demo on ``suite``: medians over what ``root`` holds (finished runs, demo
    caches that recorded their time), else the defaults above. Returns {"s_per_step": {method: s},
    "tokenizer": s, "critic": s, "episode": s, "demo": s, "source": {...}}."""
    root = Path(root)
    per_method: dict[str, list[float]] = {}
    tok, crit, ep = [], [], []
    for summ in root.glob("runs/*/*/*/summary.json"):
        try:
            s = json.loads(summ.read_text())
            cfg = json.loads((summ.parent / "config.json").read_text())["resolved"]
            if cfg["train"].get("threads", 1) == 1 and s.get("step"):
                per_method.setdefault(cfg["method"], []).append(s["train_s"] / s["step"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    for rep in root.glob("tokenizers/*/*/report.json"):
        try:
            cfg = json.loads((rep.parent / "config.json").read_text())
            tok.append(json.loads(rep.read_text())["train_s"] / cfg["tokenizer"]["steps"])
        except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
            continue
    for summ in root.glob("runs/*/*/*/critics/*/summary.json"):
        try:
            s = json.loads(summ.read_text())
            crit.append(s["train_s"] / s["step"])
        except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
            continue
    import csv

    for rows in list(root.glob(f"runs/{suite}/*/*/eval/*/episodes.csv"))[:40]:
        try:
            with rows.open(newline="") as f:
                ep += [float(r["wall_s"]) for r in csv.DictReader(f) if r.get("wall_s")]
        except (OSError, ValueError, KeyError):
            continue
    from harness.stages.data import demo_seconds

    demo, demo_source = demo_seconds(root, suite)
    med = statistics.median
    out = {"s_per_step": dict(DEFAULT_S_PER_STEP), "tokenizer": DEFAULT_TOKENIZER_S_PER_STEP,
           "critic": DEFAULT_CRITIC_S_PER_STEP, "episode": DEFAULT_EPISODE_S.get(suite, 1.5),
           "demo": demo, "source": {}}
    if demo_source:
        out["source"]["demo"] = demo_source
    for m, v in per_method.items():
        out["s_per_step"][m] = med(v)
        out["source"][m] = f"median of {len(v)} run(s) under {root}"
    if tok:
        out["tokenizer"], out["source"]["tokenizer"] = med(tok), f"median of {len(tok)} tokenizer(s)"
    if crit:
        out["critic"], out["source"]["critic"] = med(crit), f"median of {len(crit)} critic(s)"
    if ep:
        out["episode"], out["source"]["episode"] = med(ep), f"median of {len(ep)} episode(s) of {suite}"
    return out


def eval_dir_of(cfg, root: Path) -> Path:
    """Where ``evaluator.evaluate`` puts the evaluation of ``cfg`` (its policy trained for train.steps)."""
    import dataclasses

    from harness.protocol import store
    from harness.protocol.registry import make_suite
    from harness.stages.pipeline import critic_preimage, method_class

    if cfg.eval.critic_lambda == 0 and cfg.eval.critic_step != "eq11":
        cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, critic_step="eq11"))
    run = store.run_dir(root, cfg, method_class(cfg))
    pre = store.eval_preimage(cfg, run.name, make_suite(cfg.data.suite).version, cfg.train.steps)
    if cfg.eval.critic_lambda > 0:
        pre["critic"] = store.key_of(critic_preimage(cfg, run.name))
    return store.eval_dir(run, pre)


def estimate(planned: list[PlannedCell], root: Path, jobs: int) -> dict:
    """What ``planned`` still has to compute under ``root`` and the estimated wall time (seconds):
    scripted demos (``jobs`` or ``eval.workers`` processes, a task each: ``demo_processes``), tokenizers
    (one at a time), then policies and critics (``jobs`` at a time), then episodes (``jobs`` processes). A
    partly finished evaluation is counted whole (an upper bound)."""
    from harness.protocol import store
    from harness.protocol.registry import make_suite
    from harness.stages.data import demo_cache_path, demo_parts_dir, image_cache_path
    from harness.stages.pipeline import (
        critic_dir,
        demo_processes,
        kept_demo_source,
        larger_demo_cache,
        method_class,
        policy_done,
        smaller_demo_cache,
    )

    if not planned:
        return {"trainings": 0, "critics": 0, "tokenizers": 0, "episodes": 0, "demo_sets": 0, "seconds": 0.0,
                "throughput": {}}
    suites = {s: make_suite(s) for s in {pc.cfg.data.suite for pc in planned}}
    tps = {s: throughput(root, s) for s in suites}
    n_tasks = {s: len(obj.task_ids) for s, obj in suites.items()}
    tokenizers, runs, critics, demos, renders, eval_s, episodes = {}, {}, {}, {}, {}, 0.0, 0
    prefixes: set = set()
    for pc in planned:
        cfg, cls = pc.cfg, method_class(pc.cfg)
        tp = tps[cfg.data.suite]
        run = store.run_dir(root, cfg, cls)
        if not cfg.data.demos:  # scripted demos, generated once per (suite, n, seed, noise) before any training
            cache = demo_cache_path(store.cache_dir(root), suites[cfg.data.suite], cfg.data.n_demos,
                                    cfg.data.demo_seed, cfg.data.demo_noise, cfg.data.demo_noise_until)
            if not cache.exists() and cache not in demos and cache not in prefixes and larger_demo_cache(
                    suites[cfg.data.suite], cache, cfg.data.n_demos, cfg.data.demo_seed, cfg.data.demo_noise):
                prefixes.add(cache)  # the first n of a larger cache of the same demos: nothing to generate
            if not cache.exists() and cache not in demos and cache not in prefixes:  # a smaller cache: the rest
                smaller = smaller_demo_cache(suites[cfg.data.suite], cache, cfg.data.n_demos, cfg.data.demo_seed,
                                             cfg.data.demo_noise)
                have = smaller[0] if smaller else 0
                suite = suites[cfg.data.suite]
                finished = len(list(demo_parts_dir(cache).glob("*.npz")))  # a stopped run's finished tasks
                if kept_demo_source(suite, cache, cfg.data.n_demos, cfg.data.demo_seed, cfg.data.demo_noise,
                                    cfg.data.demo_noise_until) is not None:  # an earlier version's, unchanged
                    finished += len(set(suite.task_ids) - set(suite.demos_kept_from[1]))  # (never in parts)
                serial = (cfg.data.n_demos - have) * max(0, n_tasks[cfg.data.suite] - finished) * tp["demo"]
                demos[cache] = serial / demo_processes(serial, max(jobs, cfg.eval.workers), n_tasks[cfg.data.suite])
        if cls.uses_tokenizer:
            tdir = store.tokenizer_dir(root, cfg)
            if not (tdir / "report.json").exists():
                tokenizers[tdir] = cfg.tokenizer.steps * tp["tokenizer"]
        images = cfg.obs.mode not in ("state", "proprio")
        if images and not cfg.data.demos and not policy_done(run):  # the scripted demos' frames, rendered once
            suite = suites[cfg.data.suite]
            cache = image_cache_path(store.cache_dir(root), suite, cfg.data.n_demos, cfg.data.demo_seed,
                                     suite.camera_names(cfg.obs.cameras), cfg.obs.image_size)
            if not cache.exists() and cache not in renders:
                done, measured = render_progress(cache)
                per = measured or DEFAULT_RENDER_S.get(cfg.data.suite, DEFAULT_RENDER_S_OTHER)
                renders[cache] = (max(0, cfg.data.n_demos * n_tasks[cfg.data.suite] - done), per)
        if not policy_done(run):
            runs[run] = cfg.train.steps * tp["s_per_step"].get(cfg.method, max(tp["s_per_step"].values())) * (
                IMAGE_TRAIN_FACTOR if images else 1.0)
        if cfg.eval.critic_lambda > 0:
            cdir = critic_dir(cfg, run)
            if not (cdir / "summary.json").exists():
                critics[cdir] = cfg.critic.steps * tp["critic"]
        if not (eval_dir_of(cfg, root) / "DONE").exists():
            episodes += cfg.eval.episodes * n_tasks[cfg.data.suite]
            eval_s += cfg.eval.episodes * n_tasks[cfg.data.suite] * tp["episode"] * (IMAGE_EPISODE_FACTOR if images else 1.0)
    par = max(1, jobs)
    seconds = (sum(demos.values()) + sum(n * per for n, per in renders.values())
               + sum(tokenizers.values()) / min(par, max(1, len(tokenizers)))
               + (sum(runs.values()) + sum(critics.values())) / min(par, max(1, len(runs))) + eval_s / par)
    merged = {"source": {k: v for t in tps.values() for k, v in t.get("source", {}).items()}}
    return {"trainings": len(runs), "critics": len(critics), "tokenizers": len(tokenizers), "episodes": episodes,
            "demo_sets": len(demos), "renders": sum(n for n, _ in renders.values()), "seconds": seconds,
            "throughput": merged}


def fmt_duration(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


def describe(plan: dict, planned: list[PlannedCell], est: dict, suite: str) -> str:
    """The lines printed before a plan starts: what it runs, what it cut, how long it should take."""
    by_sweep: dict[str, int] = {}
    for pc in planned:
        by_sweep[pc.sweep] = by_sweep.get(pc.sweep, 0) + 1
    seeds = plan.get("seeds") or [0]
    lines = [f"reproduce {plan.get('name', '')} on {suite}: {plan.get('description', '').strip()}",
             f"  evaluations: {len(planned)} = {len(planned) // len(seeds)} cells x {len(seeds)} training seed(s) "
             f"({', '.join(f'{k} {v}' for k, v in by_sweep.items())}); seeds {', '.join(map(str, seeds))}; "
             f"overrides: {', '.join(plan.get('overrides', [])) or 'none'}",
             f"  to compute: {est.get('demo_sets', 0)} demo set(s), "
             + (f"{est['renders']} demo(s) to render for images, " if est.get("renders") else "")
             + f"{est['tokenizers']} tokenizer(s), "
             f"{est['trainings']} policy training(s), "
             f"{est['critics']} critic(s), {est['episodes']} episode(s); estimated {fmt_duration(est['seconds'])} "
             f"with {plan.get('jobs', 1)} job(s) (throughput: {', '.join(sorted(est.get('throughput', {}).get('source', {}).values())) or 'the defaults in harness/scale/plans.py'})"]
    for cut in plan.get("cuts", []):
        lines.append(f"  cut: {cut}")
    return "\n".join(lines)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- a cluster plan: every cell's resources and GPU-hours ----------------------------------------------
DEFAULT_COSTS = Path(__file__).resolve().parents[1] / "specs" / "costs" / "gpu-default.json"
_COST_KEYS = {"train_s_per_step", "tokenizer_s_per_step", "critic_s_per_step", "chunk_ms"}


def load_costs(path: str | Path | None = None) -> dict:
    """Per-step GPU costs (``harness/specs/costs/gpu-default.json``, or a file ``bench/gpu_check.sh`` wrote)."""
    p = Path(path) if path else DEFAULT_COSTS
    try:
        costs = json.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"--costs {p}: no such file (bench/gpu_check.sh writes one; omit --costs for the "
                          f"defaults)") from None
    except ValueError as e:
        raise ConfigError(f"--costs {p}: not JSON ({e}); rewrite it with bench/gpu_check.sh") from None
    missing = sorted(_COST_KEYS - set(costs))
    if missing:
        raise ConfigError(f"--costs {p}: missing {', '.join(missing)} (see {DEFAULT_COSTS.name} for the layout)")
    return costs


def guidance_of(cfg) -> str:
    """The Table V column of an evaluation: unguided, cfg, critic or cfg+critic."""
    cfg_on = cfg.eval.cfg_weight != 1.0
    critic_on = cfg.eval.critic_lambda > 0
    return {(False, False): "unguided", (True, False): "cfg", (False, True): "critic"}.get((cfg_on, critic_on),
                                                                                          "cfg+critic")


def _res(res: dict) -> str:
    gpu = res.get("num_gpus", 0)
    return f"{res['num_cpus']} CPU" + (f" + {gpu:g} GPU" if gpu else "")


def describe_cluster(planned: list[PlannedCell], root: Path, shard_episodes: int = 20, costs_path=None) -> str:
    """What ``harness reproduce --backend ray`` would submit: every training and evaluation cell with
    its Ray resources (``backends.resources``), its shards, and its GPU-hours from per-step costs
    (``load_costs``). Training GPU-hours = steps x s/step; evaluation GPU-hours = the policy's forward
    time, episodes x (max_steps / n_exec) chunks x the guidance setting's chunk latency (batch_envs = 1,
    an upper bound: a batched forward serves B episodes). Artefacts already under ``root`` cost 0."""
    from harness.protocol import store
    from harness.protocol.registry import make_suite
    from harness.scale.backends import resources
    from harness.stages.pipeline import critic_dir, method_class, policy_done

    costs = load_costs(costs_path)
    tr, tok_s, crit_s, chunk_ms = (costs["train_s_per_step"], costs["tokenizer_s_per_step"],
                                   costs["critic_s_per_step"], costs["chunk_ms"])
    suites: dict[str, object] = {}
    seen: set = set()
    lines = [f"cluster plan on {costs.get('device', '?')} (costs from {costs_path or DEFAULT_COSTS})",
             f"  costs: {costs.get('source', '?')}",
             f"  {'stage':9s} {'what':70s} {'resources':>14s} {'shards':>6s} {'GPU-h':>8s}"]
    totals = {"train": 0.0, "eval": 0.0}
    on_cpu = 0

    def add(stage: str, what: str, res: dict, gpu_h: float, shards: str = "", cached: bool = False) -> None:
        totals["train" if stage != "eval" else "eval"] += 0.0 if cached else gpu_h
        lines.append(f"  {stage:9s} {what[:70]:70s} {_res(res):>14s} {shards:>6s} "
                     f"{'cached' if cached else f'{gpu_h:8.2f}':>8s}")

    for pc in planned:
        cfg, cls = pc.cfg, method_class(pc.cfg)
        suite = suites.setdefault(cfg.data.suite, make_suite(cfg.data.suite))
        run = store.run_dir(root, cfg, cls)
        train_res = resources(cfg, "train")
        on_cpu += train_res["num_gpus"] == 0
        if cls.uses_tokenizer:
            tdir = store.tokenizer_dir(root, cfg)
            if tdir not in seen:
                seen.add(tdir)
                add("tokenizer", f"{cfg.data.suite} K={cfg.tokenizer.codebook_size} seed {cfg.tokenizer.seed} "
                                 f"({cfg.tokenizer.steps} steps)", train_res, cfg.tokenizer.steps * tok_s / 3600,
                    cached=(tdir / "report.json").exists())
        if run not in seen:
            seen.add(run)
            s = tr.get(cfg.method, max(tr.values()))
            add("train", f"{cfg.method} {run.name[:8]} seed {cfg.train.seed} ({cfg.train.steps} steps)", train_res,
                cfg.train.steps * s / 3600, cached=policy_done(run))
        if cfg.eval.critic_lambda > 0:
            cdir = critic_dir(cfg, run)
            if cdir not in seen:
                seen.add(cdir)
                add("critic", f"{cfg.method} {run.name[:8]} critic ({cfg.critic.steps} steps)", train_res,
                    cfg.critic.steps * crit_s / 3600, cached=(cdir / "summary.json").exists())
        episodes = cfg.eval.episodes * len(suite.task_ids)
        g = guidance_of(cfg)
        chunks = episodes * -(-suite.max_steps // cfg.eval.n_exec)
        shards = "1" if cfg.eval.until_ci > 0 else str(-(-episodes // max(1, shard_episodes)))
        add("eval", f"{cfg.method} {run.name[:8]} seed {cfg.train.seed} w={cfg.eval.cfg_weight:g} "
                    f"lambda={cfg.eval.critic_lambda:g} ({g}): {episodes} episodes", resources(cfg, "eval"), chunks * chunk_ms[g] / 1e3 / 3600, shards,
            cached=(eval_dir_of(cfg, root) / "DONE").exists())
    lines.append(f"  total: {totals['train'] + totals['eval']:.1f} GPU-hours "
                 f"({totals['train']:.1f} training, {totals['eval']:.1f} evaluation forwards)")
    if on_cpu:
        lines.append(f"  note: {on_cpu} of {len(planned)} evaluation(s) train on the CPU (train.device=cpu), so they declare no GPU; "
                     f"--set train.device=cuda --set eval.device=cuda makes them GPU tasks (the GPU-hours "
                     f"above assume a GPU either way)")
    return "\n".join(lines)
