"""``harness`` command line: suites, methods, config, demos, ceiling, train, train-critic, eval, table, figure,
sweep, compare, plan, claims, bench, reproduce, quickstart."""
from __future__ import annotations

import argparse
import json
import sys
import time

from harness.cliargs import (
    _backend_args,
    _cfg,
    _common,
    _eval_args,
    _eval_cfg,
    _root,
    _seeds_arg,
    seed_overrides,
)


# ---- commands ------------------------------------------------------------------------------------
def _listing(registry, line) -> None:
    """Print ``line(entry)`` for every entry; a broken plugin is reported after the others, as the error."""
    from harness.protocol.registry import PluginError

    broken = None
    for e in registry.entries():
        try:
            print(line(registry.entry(e.name)))
        except PluginError as exc:
            broken = broken or exc
    if broken:
        raise broken


def cmd_suites(args) -> None:
    from harness.protocol.registry import SUITES

    def line(e):
        extra = f"  [extra: {e.extra}]" if e.extra else ""
        try:
            n = f"{len(SUITES.load(e.name).tasks):3d}"
        except ImportError:  # a suite whose task list needs its (missing) extra
            n = "  ?"
        return f"{e.name:18s} {n} tasks  {e.summary}{extra}"

    _listing(SUITES, line)


def cmd_methods(args) -> None:
    from harness.protocol.registry import METHODS

    _listing(METHODS, lambda e: f"{e.name:16s} guidance: {e.guidance or 'none':9s} {e.summary}")


def cmd_config(args) -> None:
    from harness.protocol.config import describe_fields, to_dict

    if args.keys:
        for key, default, help in describe_fields():
            print(f"{key:28s} {default:>10s}  {help}")
        return
    print(json.dumps(to_dict(_cfg(args)), indent=2))


def cmd_demos(args) -> None:
    from harness.stages.pipeline import ensure_demos

    cfg = _cfg(args, **{"data.n_demos": args.n, "eval.workers": args.workers})
    suite, episodes, seconds = ensure_demos(cfg, _root(args), progress=not args.quiet)
    lengths = {}
    for e in episodes:
        lengths.setdefault(e.task_id, []).append(len(e.actions))
    print(f"{suite.name} v{suite.version}: {len(episodes)} demos ({cfg.data.n_demos} per task), "
          f"{sum(sum(v) for v in lengths.values())} steps, {seconds:.1f} s")
    attempts = None
    if not cfg.data.demos:
        from harness.protocol import store
        from harness.stages.data import demo_cache_path, read_demo_attempts

        attempts = read_demo_attempts(demo_cache_path(store.cache_dir(_root(args)), suite, cfg.data.n_demos,
                                                      cfg.data.demo_seed, cfg.data.demo_noise,
                                                      cfg.data.demo_noise_until))
    for t in suite.tasks:
        ls = lengths.get(t.id, [])
        rate = ""
        if attempts and t.id in attempts:  # the demonstrator's success rate over its attempts
            rate = f", demonstrator {len(ls)}/{attempts[t.id]} = {100 * len(ls) / attempts[t.id]:.0f} %"
        print(f"  {t.id:28s} {len(ls):3d} demos, length {min(ls, default=0)}–{max(ls, default=0)}{rate}  "
              f"\"{t.instruction}\"")
    if args.ambiguity:
        from harness.stages.data import ambiguity
        from harness.stages.pipeline import build_data

        data = build_data(cfg, _root(args), progress=not args.quiet)
        obs_tol, act_tol = args.obs_tol, args.act_tol
        amb = ambiguity(data.train, obs_tol, act_tol, skip_adjacent=args.skip_adjacent)
        n = sum(v["n"] for v in amb.values())
        print(f"training samples with a twin observation (rms distance <= {obs_tol:g}, normalised) whose target "
              f"differs by > {act_tol:g} rms (normalised actions), H = {cfg.data.horizon}"
              f"{', adjacent steps of a demo not twins' if args.skip_adjacent else ''}:")
        for tid, v in amb.items():
            print(f"  {tid:28s} {v['n']:6d} samples: next action {100 * v['next_action']:5.1f} %, chunk {100 * v['chunk']:5.1f} %")
        print(f"  {'all tasks':28s} {n:6d} samples: next action "
              f"{100 * sum(v['next_action'] * v['n'] for v in amb.values()) / n:5.1f} %, chunk "
              f"{100 * sum(v['chunk'] * v['n'] for v in amb.values()) / n:5.1f} %")


def cmd_ceiling(args) -> None:
    from harness.stages.ceiling import MODES, ceiling_table, run_ceiling

    cfg = _cfg(args)
    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise SystemExit(f"harness ceiling: unknown mode {bad[0] if bad else args.modes!r}; --modes takes a "
                         f"comma-separated subset of {','.join(MODES)}")
    tasks = tuple(t.strip() for t in args.tasks.split(",") if t.strip()) if args.tasks else None
    t0 = time.perf_counter()
    folder, rows = run_ceiling(cfg, _root(args), args.episodes or cfg.eval.episodes, modes, tasks,
                               workers=args.workers or cfg.eval.workers, progress=not args.quiet)
    from harness.protocol.registry import make_suite

    suite = make_suite(cfg.data.suite)
    text = ceiling_table(rows, cfg, tasks or suite.task_ids)
    (folder / "table.md").write_text(text)
    print(text, end="")
    print(f"rows: {folder / 'episodes.csv'}  ({time.perf_counter() - t0:.1f} s)")


def cmd_train(args) -> None:
    from harness.stages.pipeline import ensure_policy

    cfg = _cfg(args)
    t0 = time.perf_counter()
    run = ensure_policy(cfg, _root(args), progress=not args.quiet)
    print(f"trained: {run}  ({time.perf_counter() - t0:.1f} s)")


def cmd_train_critic(args) -> None:
    from harness.stages.pipeline import ensure_critic

    cfg = _cfg(args)
    t0 = time.perf_counter()
    folder = ensure_critic(cfg, _root(args), progress=not args.quiet, force=args.force)
    print((folder / "critic_accuracy.md").read_text(), end="")
    print(f"critic: {folder / 'critic.pt'}  ({time.perf_counter() - t0:.1f} s)")


def cmd_eval(args) -> None:
    from harness.analysis.tables import cells_of, markdown, per_task
    from harness.cliargs import parse_seeds
    from harness.protocol.registry import make_suite
    from harness.stages.evaluator import evaluate
    from harness.stages.pipeline import critic_dir, ensure_policy, method_class
    from methods.base import Guidance

    root = _root(args)
    seeds = parse_seeds(args.seeds)
    cfgs = [_eval_cfg(args, seed_overrides(s)) for s in seeds] if seeds else [_eval_cfg(args)]
    for cfg in cfgs:  # before any training
        method_class(cfg).check_guidance(Guidance(cfg.eval.cfg_weight, cfg.eval.critic_lambda))
    t0 = time.perf_counter()
    outs = []
    for cfg in cfgs:
        run = ensure_policy(cfg, root, progress=not args.quiet)
        critic = None
        if cfg.eval.critic_lambda > 0:
            from harness.stages.pipeline import ensure_critic

            critic = ensure_critic(cfg, root, progress=not args.quiet) if args.train_critic else critic_dir(cfg, run)
        outs.append(evaluate(run, cfg, progress=not args.quiet, force=args.force, critic_dir=critic))
        if args.record or args.video:
            from harness.stages.record import record

            files = record(run, cfg, outs[-1], args.record, args.video, critic, progress=not args.quiet)
            print(f"recordings and videos: {len(files)} files under {outs[-1]}", file=sys.stderr)
    suite = make_suite(cfgs[0].data.suite)
    print(markdown(per_task(cells_of([(None, o) for o in outs], root, cfgs[0].data.suite), suite.task_ids)))
    print(f"episodes: {', '.join(str(o / 'episodes.csv') for o in outs)}  ({time.perf_counter() - t0:.1f} s)")


def cmd_table(args) -> None:
    from harness.analysis import paper_tables

    if paper_tables.is_table(args.name) and not args.methods:
        return paper_tables.cmd_table(args)
    from harness.analysis.tables import (
        TableError,
        check_fingerprints,
        collect,
        markdown,
        per_task,
        write,
    )
    from harness.protocol.registry import SUITES, UnknownName, make_suite

    root = _root(args)
    suite_name = args.suite or args.name
    if suite_name not in SUITES:
        raise UnknownName(f"{args.name!r} is neither a paper table ({', '.join(n for n, _ in paper_tables.list_tables())}) "
                          f"nor a suite ({', '.join(SUITES.names())})")
    suite = make_suite(suite_name)
    cells = collect(root, suite_name, args.methods.split(",") if args.methods else None)
    if not cells:
        raise TableError(f"nothing to tabulate: no evaluations of suite {suite_name!r} under {root}; "
                         f"run `harness eval --suite {suite_name}` first")
    cells.sort(key=lambda c: (c.method, c.cfg_weight, c.critic_lambda))
    note = check_fingerprints(cells, args.allow_mismatch)
    methods = args.methods.split(",") if args.methods else None
    table = per_task(cells, suite.task_ids, note, collect(root, suite_name, methods, starts="train"),
                     collect(root, suite_name, methods, starts="val"))
    title = f"{suite.name} v{suite.version}: success % per task"
    print(markdown(table, title))
    md, cs = write(table, f"{suite_name}-per-task", root, title)
    print(f"written: {md}, {cs}")


def cmd_sweep(args) -> None:
    from harness.analysis.tables import cells_of, markdown, summary_table
    from harness.cliargs import parse_seeds
    from harness.scale.sweeps import (
        expand,
        load_spec,
        parse_grid,
        parse_values,
        run_sweep,
    )

    spec = load_spec(args.spec, is_file=True) if args.spec else load_spec(args.name)
    values = {}
    for flag, key, cast in (("weights", "eval.cfg_weight", float), ("lambdas", "eval.critic_lambda", float),
                            ("sizes", "tokenizer.codebook_size", int)):
        vals = parse_values(getattr(args, flag), cast)
        if vals:
            values[key] = vals
    values.update(parse_grid(args.grid))
    methods = args.methods.split(",") if args.methods else None
    cells = expand(spec, methods, values, seeds=parse_seeds(args.seeds))
    if not cells:
        raise FileNotFoundError(f"sweep {spec.get('name', args.name)!r} has no cells for methods {args.methods}")
    root = _root(args)
    cfg = _cfg(args)  # validates the base options once and gives the suite
    print(f"sweep {spec.get('name', args.name)} on {cfg.data.suite}: {len(cells)} evaluations", file=sys.stderr)
    from harness.cliargs import backend_of

    backend = backend_of(args, root, args.jobs)
    try:
        results = run_sweep(cells, args.preset, args.config, args.overrides, args.suite, root, force=args.force,
                            jobs=args.jobs, progress=not args.quiet, backend=backend)
    finally:
        backend.close()
    from harness.protocol.registry import make_suite

    table = summary_table(cells_of(results, root, cfg.data.suite), task_ids=make_suite(cfg.data.suite).task_ids)
    print(markdown(table, f"sweep {spec.get('name', args.name)} on {cfg.data.suite}"))


def cmd_bench(args) -> None:
    from harness.scale.bench import latency

    root = _root(args)
    if args.autocast not in ("none", "bf16"):
        from harness.protocol.config import ConfigError

        raise ConfigError(f"--autocast {args.autocast!r}: use none or bf16")
    rows = latency(args.preset, args.repeats, args.threads, root, progress=not args.quiet, device=args.device,
                   autocast=args.autocast, batch=args.batch)
    print(f"| config | median ms/chunk | p10 | p90 | ratio to unguided |  (preset {args.preset}, "
          f"{args.repeats} rounds, {args.threads} thread(s), {args.device}, autocast {args.autocast}, "
          f"batch {args.batch})")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['config']} | {r['median_ms']} | {r['p10_ms']} | {r['p90_ms']} | {r['ratio']} |")
    print(f"written under {root / 'bench'}")


def cmd_reproduce(args) -> None:
    """A reproduction plan end to end: every cell trained then evaluated, tables and figures, cached."""
    from harness.analysis import figures, paper_tables
    from harness.analysis.tables import cells_of, collect, markdown, per_task
    from harness.protocol.registry import make_suite
    from harness.scale.bench import latency
    from harness.scale.plans import (
        describe,
        estimate,
        fmt_duration,
        load_plan,
        plan_cells,
    )
    from harness.scale.sweeps import run_configs

    plan = load_plan(args.plan or args.preset)
    if args.costs and not args.dry_run:
        from harness.protocol.config import ConfigError

        raise ConfigError("--costs is read by --dry-run only (the GPU-hours of a cluster plan): add --dry-run")
    root = _root(args)
    suite = args.suite or plan["suite"]
    progress = not args.quiet
    jobs = args.jobs or plan.get("jobs", 1)
    planned = plan_cells(plan, suite, args.overrides, args.config)  # every cell validated before any work
    est = estimate(planned, root, jobs)
    print(describe(plan | {"jobs": jobs}, planned, est, suite), file=sys.stderr, flush=True)
    if args.dry_run:
        if args.backend == "ray" or args.costs:
            from harness.scale.plans import describe_cluster

            print(describe_cluster(planned, root, args.shard_episodes, args.costs))
        return
    from harness.cliargs import backend_of

    t_all = time.perf_counter()
    backend = backend_of(args, root, jobs)
    try:
        results = run_configs([pc.cell for pc in planned], [pc.cfg for pc in planned], root, jobs=jobs,
                              progress=progress, backend=backend)
    finally:
        backend.close()
    print(f"[reproduce] {len(results)} evaluations in {fmt_duration(time.perf_counter() - t_all)}", file=sys.stderr)
    if plan.get("latency_repeats", 0):
        bench_csv = root / "bench" / f"latency-{plan['preset']}.csv"
        if not bench_csv.exists():
            latency(plan["preset"], plan["latency_repeats"], 1, root, progress=progress)
    outs = {out for _, out in results}
    prints = {c.fingerprint for c in collect(root, suite) if any(e.eval_dir in outs for e in c.evals)}
    for name in plan.get("tables", []):
        text, md, _ = paper_tables.render(name, root, suite=suite, fingerprints=prints)
        print(text)
    headline = plan.get("headline")
    if headline:  # the per-task view of the headline method: unguided and at the largest CFG weight run
        mine = sorted((c for c in cells_of(results, root, suite) if c.method == headline and c.critic_lambda == 0
                       and c.K == str(planned[0].cfg.tokenizer.codebook_size)), key=lambda c: c.cfg_weight)
        if mine:
            pick = [mine[0]] + ([mine[-1]] if mine[-1].cfg_weight != mine[0].cfg_weight else [])
            print(markdown(per_task(pick, make_suite(suite).task_ids), f"{headline} on {suite}: success % per task"))
    for name in plan.get("figures", []):
        try:
            paths = figures.render(name, root, suite=suite, fingerprints=prints)
            print(f"figure {name}: {', '.join(str(p) for p in paths)}")
        except (ValueError, FileNotFoundError) as exc:
            print(f"figure {name}: not drawn ({exc})")
    print(f"reproduce done in {fmt_duration(time.perf_counter() - t_all)} (estimated {fmt_duration(est['seconds'])}); "
          f"tables under {root / 'tables'}, figures under {root / 'figures'}")


def cmd_quickstart(args) -> None:
    """CPU quick-start: demos → tokenizer → VQActFlow → eval at w = 1 and a larger w → per-task table."""
    import dataclasses

    from harness.analysis.tables import cells_of, markdown, per_task, write
    from harness.stages.evaluator import evaluate
    from harness.stages.pipeline import build_data, ensure_policy, ensure_tokenizer, log

    cfg = _cfg(args)
    root = _root(args)
    progress = not args.quiet
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    data = build_data(cfg, root, progress)
    t_demo = time.perf_counter() - t0
    log(f"[quickstart] demos: {len(data.train)} training samples in {t_demo:.1f} s")
    t0 = time.perf_counter()
    _, report = ensure_tokenizer(cfg, root, data, progress)
    t_tok = time.perf_counter() - t0
    t0 = time.perf_counter()
    run = ensure_policy(cfg, root, progress)
    t_train = time.perf_counter() - t0
    outs, evals = [], []
    for w in (1.0, args.cfg_weight):
        ecfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, cfg_weight=w))
        t0 = time.perf_counter()
        outs.append(evaluate(run, ecfg, progress=progress))
        evals.append(time.perf_counter() - t0)
    cells = sorted(cells_of([(None, o) for o in outs], root, cfg.data.suite), key=lambda c: c.cfg_weight)
    table = per_task(cells, data.suite.task_ids)
    title = f"quick-start: VQActFlow on {data.suite.name} (cpu preset), success % per task"
    print(markdown(table, title))
    write(table, f"quickstart-{cfg.data.suite}", root, title)
    tr = report["train"]
    n_ep = sum(len(c.rows) for c in cells)
    print(f"demos {t_demo:.0f} s | tokenizer {t_tok:.0f} s (recon MSE {tr['recon_mse']:.4f}, "
          f"perplexity {tr['perplexity']:.1f}, {tr['codes_used']}/{tr['codebook_size']} codes used) | "
          f"training {t_train:.0f} s | evaluation {sum(evals):.0f} s ({n_ep} episodes) | total {time.perf_counter() - t_all:.0f} s")
    print(f"results under {root}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="harness", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("suites", help="list suites").set_defaults(fn=cmd_suites)
    sub.add_parser("methods", help="list methods and their guidance").set_defaults(fn=cmd_methods)
    p = sub.add_parser("config", help="print the resolved config (or --keys: every field with its help)")
    _common(p)
    p.add_argument("--keys", action="store_true")
    p.set_defaults(fn=cmd_config)
    p = sub.add_parser("demos", help="generate (or find cached) scripted-expert demos and describe them")
    _common(p, method=False)
    p.add_argument("--n", type=int, help="demos per task (overrides data.n_demos)")
    p.add_argument("--workers", type=int, help="processes generating the demos, one task each (default "
                                               "eval.workers; the demos do not depend on it)")
    p.add_argument("--ambiguity", action="store_true",
                   help="also print, per task, the share of training samples whose observation has a near-twin "
                        "with a clearly different target (a demonstrator acting on state the policy cannot see)")
    p.add_argument("--obs-tol", type=float, default=0.02, help="--ambiguity: twin observations are within this "
                                                                 "rms distance (normalised units); default 0.02")
    p.add_argument("--act-tol", type=float, default=0.25, help="--ambiguity: targets differ by more than this rms "
                                                                 "(normalised actions in [-1, 1]); default 0.25")
    p.add_argument("--skip-adjacent", action="store_true",
                   help="--ambiguity: a sample's twins leave out the steps just before and after it in its demo "
                        "(a switch on an observed threshold is not hidden state)")
    p.set_defaults(fn=cmd_demos, writes=True)
    p = sub.add_parser("ceiling", help="what a perfect policy reaches through the chunk executor and the tokenizer",
                       description="The suite's scripted demonstrator on the evaluation starts, closed loop, "
                                   "as chunks of data.horizon actions run n_exec at a time, and as the same chunks "
                                   "through the tokenizer (harness/stages/ceiling.py, docs/ceilings.md).")
    _common(p, method=False)
    p.add_argument("--episodes", type=int, help="evaluation starts per task (default eval.episodes)")
    p.add_argument("--modes", default="demonstrator,chunks,tokens", help="rows to run (default all three)")
    p.add_argument("--tasks", help="comma-separated task ids (default every task)")
    p.add_argument("--workers", type=int, help="worker processes (default eval.workers; rows do not depend on it)")
    p.set_defaults(fn=cmd_ceiling, writes=True)
    p = sub.add_parser("train", help="train the tokenizer (if used) and a method; cached by config")
    _common(p)
    p.set_defaults(fn=cmd_train, writes=True)
    p = sub.add_parser("train-critic", help="train the contrastive codebook critic of a policy (trains the policy first if needed)",
                       description="Train the InfoNCE codebook critic (settings: the [critic] table, e.g. "
                                   "--set critic.steps=1500) on the demonstrations of the policy selected by the "
                                   "same --preset/--config/--set/--suite/--method options as `harness train`.")
    _common(p)
    p.add_argument("--force", action="store_true", help="retrain the critic even if one is stored")
    p.set_defaults(fn=cmd_train_critic, writes=True)
    p = sub.add_parser("eval", help="evaluate a trained method (trains it first if needed)")
    _common(p)
    _eval_args(p)
    p.set_defaults(fn=cmd_eval, writes=True)
    p = sub.add_parser("table", help="per-task success table of every evaluation of a suite")
    p.add_argument("name", nargs="?", default="metaworld-goal",
                   help="a paper table (libero-goal, libero90, codebook, g1, bimanual, latency) or a suite "
                        "(its per-task table)")
    p.add_argument("--suite", help="suite (same as NAME)")
    p.add_argument("--methods", help="comma-separated methods to include")
    p.add_argument("--allow-mismatch", action="store_true", help="tabulate cells of different protocols, footnoted")
    p.add_argument("--preset", help="latency table: only this preset's benchmark")
    p.add_argument("--results", help="results root")
    p.set_defaults(fn=cmd_table, writes=True)
    from harness.analysis import claims, figures, report, runs
    from harness.analysis import compare as analysis
    from harness.scale import repro

    figures.add_parser(sub)
    analysis.add_parsers(sub)
    claims.add_parser(sub)
    repro.add_parser(sub)
    runs.add_parser(sub)
    report.add_parser(sub)
    p = sub.add_parser("sweep", help="run a sweep spec (cfg, critic, codebook, table1, or --spec FILE)")
    p.add_argument("name", nargs="?", default="cfg", help="shipped sweep: cfg, critic, codebook, table1")
    _common(p, method=False)
    p.add_argument("--spec", help="a sweep spec TOML file instead of a shipped one")
    p.add_argument("--methods", help="comma-separated methods (default: the spec's)")
    p.add_argument("--weights", help="CFG weights, e.g. 1,2,4,8")
    p.add_argument("--lambdas", help="critic lambda_max values, e.g. 0,0.5,1")
    p.add_argument("--sizes", help="codebook sizes, e.g. 128,256,512,1024")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="any config field over a list of values (product with the spec's grid; repeatable)")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes for independent trainings and evaluations (each then uses one thread)")
    p.add_argument("--force", action="store_true", help="recompute the evaluations even when cached")
    _seeds_arg(p)
    _backend_args(p)
    p.set_defaults(fn=cmd_sweep, writes=True)
    p = sub.add_parser("bench", help="benchmarks: `bench latency` (ms per chunk for the 4 guidance settings)")
    p.add_argument("what", choices=["latency"])
    p.add_argument("--preset", default="cpu", help="network sizes: cpu or paper")
    p.add_argument("--repeats", type=int, default=20, help="timed rounds (each times every configuration once)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1, ...)")
    p.add_argument("--autocast", default="none", help="none or bf16")
    p.add_argument("--batch", type=int, default=1, help="observations per chunk (1 = the paper's Table V)")
    p.add_argument("--results", help="results root")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(fn=cmd_bench, writes=True)
    p = sub.add_parser("reproduce", help="a reproduction plan end to end: sweeps, tables, figures (cached, resumable)")
    _common(p, method=False)
    p.add_argument("--plan", help="a plan in harness/specs/reproduce (cpu, cpu-powered, paper, repro-ci) or a TOML "
                                  "file; default: the preset's name")
    p.add_argument("--jobs", type=int, help="processes for independent trainings and evaluations (default: the plan's)")
    p.add_argument("--dry-run", action="store_true", help="print what the plan would compute and its estimated time; "
                                                          "with --backend ray, every cell's resources and GPU-hours")
    p.add_argument("--costs", help="per-step GPU costs (JSON written by bench/gpu_check.sh) for --dry-run's "
                                   "GPU-hours; default: harness/specs/costs/gpu-default.json")
    _backend_args(p)
    p.set_defaults(fn=cmd_reproduce, writes=True)
    p = sub.add_parser("quickstart", help="CPU quick-start: demos, tokenizer, VQActFlow, eval at two w, table")
    _common(p, method=False)
    p.add_argument("--cfg-weight", type=float, default=3.0, help="the larger CFG weight (default 3)")
    p.set_defaults(fn=cmd_quickstart, writes=True)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from harness.base_errors import USER_ERRORS
    from harness.cliargs import apply_no_rebuild, restore_no_rebuild

    before = apply_no_rebuild(args)
    try:
        import os

        if int(os.environ.get("WORLD_SIZE", "1")) > 1 and args.fn is not cmd_train:
            from harness.protocol.config import ConfigError

            raise ConfigError(f"only `harness train` runs under torchrun (WORLD_SIZE={os.environ['WORLD_SIZE']}); "
                              f"run `harness {args.command}` as one process")
        if getattr(args, "writes", False):
            from harness.protocol.store import check_writable

            check_writable(_root(args))
        args.fn(args)
    except USER_ERRORS as exc:
        print(f"harness: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("harness: interrupted; finished work is kept and a rerun resumes", file=sys.stderr)
        return 130
    finally:
        restore_no_rebuild(before)
    return 0


if __name__ == "__main__":
    sys.exit(main())
