"""``harness compare`` (a paired comparison of two cells) and ``harness plan`` (episodes and seeds
needed to detect a difference, and how long that takes here).

A cell is named ``METHOD[:key=value,...]`` with keys ``w`` (CFG weight, default 1), ``lambda`` (critic
lambda_max, default 0), ``step`` (critic step rule, eq11 or unit), ``K`` (codebook size, default:
the suite's main K) and ``tau`` (eval.temperature, default 1), e.g. ``vqactflow:w=2``, ``vqactflow:w=1,lambda=0.3,step=unit``, ``discrete_policy``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness.analysis.tables import TableError, pct
from harness.protocol.config import ConfigError

_KEYS = {"w": "cfg_weight", "lambda": "critic_lambda", "λ": "critic_lambda", "step": "critic_step", "K": "K",
         "tau": "temperature", "τ": "temperature"}


def parse_cell(text: str):
    """``METHOD[:k=v,...]`` → paper_tables.Selector (a one-line ConfigError naming the bad part)."""
    from harness.analysis.paper_tables import Selector
    from harness.protocol.registry import METHODS

    method, _, rest = text.partition(":")
    METHODS.entry(method)  # an unknown method fails with the closest names
    d: dict = {"method": method}
    for part in filter(None, rest.split(",")):
        key, eq, value = part.partition("=")
        if not eq or key.strip() not in _KEYS:
            raise ConfigError(f"cell {text!r}: {part!r} is not key=value with key one of w, lambda, step, K, tau "
                              f"(e.g. vqactflow:w=2,lambda=0.3,step=unit)")
        field = _KEYS[key.strip()]
        try:
            d[field] = value.strip() if field == "critic_step" else (int(value) if field == "K" else float(value))
        except ValueError:
            raise ConfigError(f"cell {text!r}: {part!r} needs a number") from None
    return Selector.of(d)


def compare(root: Path, suite: str, a_text: str, b_text: str, allow_mismatch: bool = False) -> str:
    """The paired comparison B - A of two cells of ``suite`` under ``root``, as markdown."""
    from harness.analysis.paper_tables import main_K, select, suite_task_ids
    from harness.analysis.tables import check_fingerprints, collect, summarise
    from harness.protocol.stats import paired

    cells = collect(root, suite)
    if not cells:
        raise FileNotFoundError(f"no evaluations of suite {suite!r} under {root}: run `harness eval --suite {suite}` first")
    K = main_K(cells)
    chosen = []
    for text in (a_text, b_text):
        sel = parse_cell(text)
        cell, _ = select(cells, sel, K)
        if cell is None:
            raise FileNotFoundError(f"no evaluation of {sel.describe()} on {suite} under {root}: run `{sel.command(suite)}`")
        chosen.append(cell)
    a, b = chosen
    note = check_fingerprints([a, b], allow_mismatch)
    tasks = suite_task_ids(suite, cells)
    sa, sb = summarise(a, tasks), summarise(b, tasks)
    if not (sa.ok and sb.ok):
        raise TableError(f"cannot compare: {a.label if not sa.ok else b.label} is {sa.status if not sa.ok else sb.status} "
                         f"(finish it with the same `harness eval` command)")
    oa, ob = a.outcomes(tasks), b.outcomes(tasks)
    if oa.shape != ob.shape or np.isnan(oa).any() or np.isnan(ob).any():
        raise TableError(f"cannot pair {a.label} ({oa.shape[0]} seeds x {oa.shape[2]} episodes) with {b.label} "
                         f"({ob.shape[0]} x {ob.shape[2]}): evaluate both with the same --seeds and --episodes")
    res = paired(oa, ob)
    S, T, E = oa.shape
    lines = [f"### compare on {suite}: B = {b.label} vs A = {a.label}", "",
             f"{S} seed(s) x {T} tasks x {E} episodes per cell, paired on shared (seed, task, initial state).", "",
             "| | success % (mean over tasks) | 95 % CI | IQM |", "|---|---|---|---|",
             f"| A: {a.label} | {pct(sa.mean)} | [{pct(sa.lo)}, {pct(sa.hi)}] | {pct(sa.iqm)} |",
             f"| B: {b.label} | {pct(sb.mean)} | [{pct(sb.lo)}, {pct(sb.hi)}] | {pct(sb.iqm)} |", "",
             f"B - A = {100 * res['diff']:+.1f} points, 95 % CI [{100 * res['lo']:+.1f}, {100 * res['hi']:+.1f}] "
             f"(paired two-level stratified bootstrap: seeds within each task, then their episode pairs).",
             f"Episodes where only B succeeded: {pct(res['only_b'])} %; only A: {pct(res['only_a'])} %.",
             f"P(B > A) = {res['p_improve']:.2f} (probability of improvement on the per-(seed, task) scores, ties "
             f"count 1/2, averaged over tasks; 0.5 = no difference).",
             "The difference is " + ("resolved: the interval excludes 0." if res["lo"] > 0 or res["hi"] < 0 else
                                     "not resolved: the interval contains 0."), "",
             "| task | A % | B % | B - A |", "|---|---|---|---|"]
    for j, t in enumerate(tasks):
        ra, rb = float(oa[:, j].mean()), float(ob[:, j].mean())
        lines.append(f"| {t} | {pct(ra)} | {pct(rb)} | {100 * (rb - ra):+.1f} |")
    if note:
        lines += ["", f"Note: {note}"]
    return "\n".join(lines) + "\n"


def cmd_compare(args) -> None:
    from harness.protocol.store import results_root

    if not args.suite:
        raise ConfigError("harness compare needs --suite (the suite both cells were evaluated on)")
    print(compare(results_root(args.results), args.suite, args.a, args.b, args.allow_mismatch))


def measured_seed_sd(root: Path, suite: str) -> tuple[float | None, int]:
    """The median across cells with >= 2 seeds of the between-seed std of per-task success (pooled over
    tasks), and how many cells it came from."""
    from harness.analysis.paper_tables import suite_task_ids
    from harness.analysis.tables import collect

    cells = [c for c in collect(root, suite) if len(c.evals) >= 2 and c.complete]
    if not cells:
        return None, 0
    tasks = suite_task_ids(suite, cells)
    sds = []
    for c in cells:
        rates, n = c.scores(tasks)
        # between-seed variance of a task's rate, minus its binomial part, floored at 0
        var = np.nanvar(rates, axis=0, ddof=1) - np.nanmean(rates * (1 - rates) / np.maximum(n, 1), axis=0)
        sds.append(math.sqrt(max(0.0, float(np.nanmean(var)))))
    return float(np.median(sds)), len(cells)


def plan(root: Path, suite: str, detect: float, p: float = 0.5, seed_sd: float | None = None, methods: int = 2,
         max_seeds: int = 6) -> str:
    """The (seeds, episodes per task) designs that detect ``detect`` points between two cells of
    ``suite``, with their cost on this machine."""
    from harness.protocol.config import resolve
    from harness.protocol.registry import make_suite
    from harness.protocol.stats import plan_power
    from harness.scale.plans import fmt_duration, throughput

    if not 0 < detect < 100:
        raise ConfigError(f"--detect {detect}: give the difference to detect in points, between 0 and 100 (e.g. 10)")
    T = len(make_suite(suite).task_ids)
    source = "--seed-sd"
    if seed_sd is None:
        seed_sd, n_cells = measured_seed_sd(root, suite)
        source = f"measured on {n_cells} multi-seed cell(s) under {root}" if seed_sd is not None else \
            "assumed (no multi-seed cells under the results root; pass --seed-sd)"
        if seed_sd is None:
            seed_sd = 0.10
    tp = throughput(root, suite)
    cfg = resolve("cpu", suite=suite)
    per_train = {m: cfg.train.steps * s for m, s in tp["s_per_step"].items()}
    train_s = float(np.median([per_train[m] for m in ("vqactflow", "discrete_policy") if m in per_train]))
    rows = plan_power(detect / 100, T, p, seed_sd, max_seeds=max_seeds)
    lines = [f"### plan: detect {detect:g} points between two cells on {suite} ({T} tasks)", "",
             f"Two-sided test at the 5 % level with 80 % power, unpaired (a paired comparison on shared initial "
             f"states, `harness compare`, needs fewer). Success rate p = {p:g}"
             f"{' (the worst case)' if p == 0.5 else ''}; between-seed std of a task's success "
             f"{100 * seed_sd:.1f} points ({source}).", "",
             f"| seeds | episodes per task per seed | detectable difference | episodes per cell | "
             f"time here ({methods} methods, cpu preset) |", "|---|---|---|---|---|"]
    for S, E, mde in rows:
        eps = S * T * E
        secs = methods * S * train_s / 2 + methods * eps * tp["episode"] / 2
        lines.append(f"| {S} | {E} | {100 * mde:.1f} points | {eps} | {fmt_duration(secs)} |")
    if not rows:
        lines.append(f"| – | – | not reachable with {max_seeds} seeds: the between-seed spread alone is too large | – | – |")
    lines += ["", f"Time: {methods} x seeds trainings of {fmt_duration(train_s)} each and the episodes at "
                  f"{tp['episode']:.2f} s each, 2 processes at a time (throughput: "
                  f"{', '.join(sorted(set(tp['source'].values()))) or 'the defaults in harness/scale/plans.py'})."]
    return "\n".join(lines) + "\n"


def measured_discordance(root: Path, suite: str) -> tuple[float | None, int, str]:
    """The median share of discordant episode pairs (one cell succeeds, the other fails, on the same
    seed, task and initial state) over pairs of complete cells of ``suite`` under ``root``: pairs that
    share a trained policy (e.g. two CFG weights: what a CFG comparison pairs) where there are any, else
    every pair of equal shape. Returns (share or None, pairs measured, which pairs)."""
    from harness.analysis.paper_tables import suite_task_ids
    from harness.analysis.tables import collect

    cells = [c for c in collect(root, suite) if c.complete]
    if len(cells) < 2:
        return None, 0, ""
    tasks = suite_task_ids(suite, cells)
    outs = [(c, c.outcomes(tasks)) for c in cells]
    train = lambda c: tuple(sorted({r.get("train_key", "") for r in c.rows}))
    shared, other = [], []
    for i in range(len(outs)):
        for j in range(i + 1, len(outs)):
            (a, oa), (b, ob) = outs[i], outs[j]
            if oa.shape != ob.shape or np.isnan(oa).any() or np.isnan(ob).any():
                continue
            d = float((oa != ob).mean())
            (shared if train(a) == train(b) and train(a) != ("",) else other).append(d)
    if shared:
        return float(np.median(shared)), len(shared), "pair(s) of cells of one trained policy"
    if other:
        return float(np.median(other)), len(other), "pair(s) of cells of different policies (none share one)"
    return None, 0, ""


def paired_plan(root: Path, suite: str, detect: float, discordance: float | None = None, cells: int = 2) -> str:
    """Episodes per task for a paired comparison of two cells of one trained policy on shared starts
    (e.g. two CFG weights): the paired difference of n episode pairs has variance (d - delta^2) / n for
    a discordant share d, so n = (z_0.975 + z_0.8)^2 (d - delta^2) / delta^2. No seed term: both cells
    share the policy. ``discordance``: d (default: measured under ``root``, else 0.25)."""
    from harness.protocol.registry import make_suite
    from harness.protocol.stats import z
    from harness.scale.plans import fmt_duration, throughput

    delta = detect / 100
    if not 0 < delta < 1:
        raise ConfigError(f"--detect {detect}: give the difference to detect in points, between 0 and 100 (e.g. 8)")
    if discordance is not None and not delta <= discordance <= 1:
        raise ConfigError(f"--discordance {discordance}: the share of episode pairs that differ, between the "
                          f"difference to detect ({delta:g}) and 1 (e.g. 0.2)")
    T = len(make_suite(suite).task_ids)
    source = "--discordance"
    if discordance is None:
        discordance, n_pairs, which = measured_discordance(root, suite)
        source = f"measured: the median over {n_pairs} {which} under {root}" if discordance is not None else \
            "assumed (no two complete cells of equal shape under the results root; pass --discordance)"
        if discordance is None:
            discordance = 0.25
        discordance = max(discordance, delta)
    k = z(0.975) + z(0.8)
    tp = throughput(root, suite)
    lines = [f"### plan: detect {detect:g} points between two cells of one policy on {suite} ({T} tasks), paired",
             "", f"Two-sided test at the 5 % level with 80 % power on episode pairs that share their initial "
             f"state (`harness compare`, `harness claims`), one training seed (both cells are the same policy "
             f"under two inference settings, e.g. two CFG weights). Share of discordant pairs d = "
             f"{discordance:.3f} ({source}).", "",
             "| discordant share d | episodes per task | episodes per cell | detectable difference at 20 per task | "
             f"time here ({cells} cells' episodes) |", "|---|---|---|---|---|"]
    for d in sorted({round(x, 3) for x in (discordance, 0.1, 0.15, 0.2, 0.3) if x >= delta}):
        n = math.ceil(k * k * (d - delta * delta) / (delta * delta))
        E = max(1, math.ceil(n / T))
        mde20 = _paired_mde(d, 20 * T, k)
        mark = (" (given)" if source == "--discordance" else " (this root's)") if d == round(discordance, 3) else ""
        lines.append(f"| {d:.3f}{mark} | {E} | {E * T} | {100 * mde20:.1f} points | "
                     f"{fmt_duration(cells * E * T * tp['episode'] / 2)} |")
    lines += ["", f"Time: the episodes at {tp['episode']:.2f} s each, 2 processes at a time (throughput: "
                  f"{', '.join(sorted(set(tp['source'].values()))) or 'the defaults in harness/scale/plans.py'}); the "
                  f"policy's training is shared and not counted."]
    return "\n".join(lines) + "\n"


def _paired_mde(d: float, n: int, k: float) -> float:
    """The true difference delta detected with power 80 % by n pairs at discordant share d:
    k sqrt((d - delta^2) / n) = delta, solved for delta."""
    return math.sqrt(k * k * d / (n + k * k))


def cmd_plan(args) -> None:
    from harness.protocol.store import results_root

    suite = args.suite or "metaworld-goal"
    if args.paired:
        print(paired_plan(results_root(args.results), suite, args.detect, args.discordance))
        return
    if args.discordance is not None:
        raise ConfigError("--discordance sizes a paired design: add --paired")
    print(plan(results_root(args.results), suite, args.detect, args.p, args.seed_sd, args.methods, args.max_seeds))


def add_parsers(sub) -> None:
    p = sub.add_parser("compare", help="paired comparison of two cells: B - A with its interval and P(B > A)",
                       description="Compare two cells evaluated on the same initial states and seeds. A cell is "
                                   "METHOD[:w=..,lambda=..,step=..,K=..], e.g. vqactflow:w=2.")
    p.add_argument("a", help="cell A, e.g. vqactflow or vqactflow:w=1")
    p.add_argument("b", help="cell B, e.g. vqactflow:w=2")
    p.add_argument("--suite", help="the suite both were evaluated on")
    p.add_argument("--allow-mismatch", action="store_true", help="compare cells of different protocols, footnoted")
    p.add_argument("--results", help="results root")
    p.set_defaults(fn=cmd_compare)
    p = sub.add_parser("plan", help="episodes and seeds needed to detect a difference, and how long that takes here")
    p.add_argument("--detect", type=float, required=True, help="the difference to detect, in success points (e.g. 10)")
    p.add_argument("--suite", help="suite (default metaworld-goal)")
    p.add_argument("--p", type=float, default=0.5, help="assumed success rate (0.5 = worst case)")
    p.add_argument("--seed-sd", type=float, help="between-seed std of a task's success rate, as a fraction "
                                                  "(default: measured from the results root, else 0.10)")
    p.add_argument("--methods", type=int, default=2, help="methods to train and evaluate (default 2)")
    p.add_argument("--max-seeds", type=int, default=6)
    p.add_argument("--paired", action="store_true", help="size a paired comparison of two cells of one trained "
                                                         "policy on shared initial states (e.g. two CFG weights)")
    p.add_argument("--discordance", type=float, help="with --paired: the share of episode pairs whose outcomes "
                                                      "differ (default: measured from the results root, else 0.25)")
    p.add_argument("--results", help="results root")
    p.set_defaults(fn=cmd_plan)
