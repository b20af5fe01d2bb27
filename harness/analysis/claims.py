"""``harness claims``: one verdict per claim of the paper, (a)-(e), from the episode rows of a suite.

    harness claims --suite libero-goal [--results DIR] [--language-tasks a,b,...] [--json FILE]

The claims (the paper's Section V; docs/results.md gives the verdicts found so far):

(a) CFG on logits lifts VQActFlow (73 -> 81 % at w = 4 on LIBERO-Goal), mostly by cutting wrong-task
    outcomes (the outcome mechanism: per w, the shares of wrong-task, missed-grasp and timeout
    outcomes, and the paired change in the wrong-task share from w = 1 to the best w);
(b) VQActFlow >= Discrete Policy at matched w;
(c) the critic adds on top of CFG;
(d) the VQ decoders are smoother than CFM (peak jerk, about 50x);
(e) the codebook size has an interior optimum (K = 512 in the paper's Table II).

Every comparison is B - A on episodes paired by (training seed, task, initial state)
(``stats.paired``, the statistic of ``harness compare``), and gets a verdict in the paper's direction
(``verdict``): "reproduced" only when the paired 95 % interval excludes 0 in that direction,
"opposite" when it excludes 0 the other way, else "not resolved", printed with the smallest difference
the comparison could have resolved: the interval's half-width (an observed difference smaller than it
cannot exclude 0 with these episodes) and the true difference it detects with 80 % power,
(z_0.975 + z_0.8) se of the paired bootstrap (``stats.detectable_difference``).

Claims about language are about the tasks where only the instruction decides success:
``Suite.language_tasks`` (metaworld-goal: five of its eight tasks, docs/suites-metaworld.md; None, as
on libero-goal, whose ten tasks share one scene: every task), or ``--language-tasks``.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from harness.analysis.tables import TableError
from harness.protocol.config import ConfigError

# what each outcome column of the mechanism counts (the g1 table's convention: ``failed``, the right
# target engaged but not achieved, is a missed grasp)
MECHANISM = (("wrong_task", ("wrong_task",)), ("missed_grasp", ("missed_grasp", "failed")), ("timeout", ("timeout",)))
PAPER_K = 512  # the paper's best codebook size (Table II)
# the registered methods the paper's claims are about (as the table specs name them): the one proposed,
# the discrete baseline that shares its tokenizer, and continuous flow matching
OURS, DISCRETE, CONTINUOUS = "vqactflow", "discrete_policy", "cfm"


def verdict(res: dict, claimed: int = 1) -> str:
    """The verdict of a comparison B - A with interval ``res["lo"]``..``res["hi"]``; ``claimed`` = +1 when
    the paper says B > A, -1 when it says B < A. A NaN interval is "not resolved"."""
    if claimed not in (1, -1):
        raise ValueError(f"claimed must be +1 or -1, got {claimed!r}")
    lo, hi = res["lo"], res["hi"]
    if lo > 0:
        return "reproduced" if claimed > 0 else "opposite"
    if hi < 0:
        return "opposite" if claimed > 0 else "reproduced"
    return "not resolved"


def resolvable(res: dict) -> tuple[float, float]:
    """(half-width of the paired interval, difference detected with 80 % power at its bootstrap se)."""
    from harness.protocol.stats import detectable_difference

    half = (res["hi"] - res["lo"]) / 2
    se = res.get("se", float("nan"))
    return half, float("nan") if math.isnan(se) else detectable_difference(se, 0.0)


@dataclass
class Comparison:
    """One verdict: B - A (in points of success or of an outcome share, or a ratio) and its interval."""

    claim: str  # "a".."e"
    comparison: str  # what B and A are, on which tasks
    diff: float
    lo: float
    hi: float
    verdict: str
    claimed: int  # the paper's direction of B - A: +1 or -1
    unit: str = "points"  # "points" (percentage points) or "ratio" (claim (d))
    half_width: float = float("nan")  # the smallest observed difference that excludes 0 here
    detectable: float = float("nan")  # the true difference detected with 80 % power (nan for a ratio)
    p_improve: float | None = None  # P(B > A) on the per-(seed, task) success rates
    n_pairs: int = 0


def language_tasks(suite: str, tasks: tuple[str, ...], override: str | None = None) -> tuple[str, ...]:
    """The language-needed tasks of ``suite`` among ``tasks``: ``override`` (comma-separated ids), else the
    suite's ``language_tasks``, where None means every task."""
    from harness.protocol.registry import UnknownName, make_suite

    if override:
        names = [n.strip() for n in override.split(",") if n.strip()]
        bad = [n for n in names if n not in tasks]
        if bad:
            raise ConfigError(f"--language-tasks: {bad[0]!r} is not a task of {suite}; tasks: {', '.join(tasks)}")
    else:
        try:
            declared = make_suite(suite).language_tasks
        except (UnknownName, ImportError, ValueError):
            declared = None
        names = tasks if declared is None else declared
    return tuple(t for t in tasks if t in set(names))


def _pts(x: float) -> str:
    return f"{100 * x:+.1f}"


class _Claims:
    """The cells of one suite and the lines and verdicts written so far."""

    def __init__(self, root: Path, suite: str, override: str | None):
        from harness.analysis.paper_tables import main_K, suite_task_ids
        from harness.analysis.tables import collect

        self.root, self.suite = Path(root), suite
        self.cells = collect(self.root, suite)
        if not self.cells:
            raise TableError(f"no evaluations of suite {suite!r} under results root {self.root}: run "
                             f"`harness reproduce --plan <plan> --suite {suite}` or `harness sweep cfg --suite {suite}` "
                             f"first, or point --results at the root that holds them")
        self.K = main_K(self.cells)
        self.tasks = suite_task_ids(suite, self.cells)
        self.lang = language_tasks(suite, self.tasks, override)
        self.no_lang = not self.lang  # e.g. a task subset without a language-needed task: use every task
        self.lang = self.lang or self.tasks
        self.lines: list[str] = []
        self.records: list[Comparison] = []
        from harness.analysis.paper_tables import Selector, select

        ref = select(self.cells, Selector(OURS), self.K)[0] or max(self.cells, key=lambda c: (c.complete, len(c.rows)))
        self.ref = ref
        self.seeds = ref.seeds
        self.episodes = ref.evals[0].expected

    # ---- cells ---------------------------------------------------------------------------------
    def find(self, method: str, w: float = 1.0, lam: float = 0.0, step: str = "eq11", k: int | None = None):
        """(cell, None) for a complete cell, else (None or the partial cell, what is wrong and the command)."""
        from harness.analysis.paper_tables import Selector, select
        from harness.analysis.tables import summarise

        sel = Selector(method, w, lam, k, step)
        cell, _ = select(self.cells, sel, self.K)
        if cell is None:
            return None, f"missing {sel.describe()}: run `{self.command(sel)}`"
        s = summarise(cell, self.tasks)
        if not s.ok:
            return cell, f"{sel.describe()} is partial ({s.have}/{s.expected} episodes): finish it with `{self.command(sel)}`"
        return cell, None

    def _protocol(self) -> str:
        seeds = f" --seeds {','.join(map(str, self.seeds))}" if self.seeds != (0,) else ""
        return f"{seeds} --set eval.episodes={self.episodes}"

    def command(self, sel) -> str:
        """The command that produces a cell at the protocol of the suite's other cells (its seeds and
        episodes; add the --preset/--config/--set options they were run with)."""
        return sel.command(self.suite) + self._protocol()

    def sweep_command(self, name: str, extra: str = "") -> str:
        return f"harness sweep {name} --suite {self.suite}{extra}{self._protocol()}"

    # ---- comparisons ---------------------------------------------------------------------------
    def paired(self, a, b, on: tuple[str, ...], hit=None):
        """stats.paired of B - A on tasks ``on`` (hit(row) -> 0/1, default success), or why they cannot be paired."""
        from harness.analysis.tables import check_fingerprints
        from harness.protocol.stats import paired

        try:
            check_fingerprints([a, b], allow_mismatch=False)
        except TableError as exc:
            return f"not comparable: {exc}"
        oa, ob = a.outcomes(on, hit), b.outcomes(on, hit)
        if oa.shape != ob.shape or np.isnan(oa).any() or np.isnan(ob).any():
            return (f"not comparable: {a.label} has {oa.shape[0]} seed(s) x {oa.shape[2]} episodes, {b.label} "
                    f"{ob.shape[0]} x {ob.shape[2]}; evaluate both with the same --seeds and --episodes")
        return paired(oa, ob)

    def add(self, claim: str, name: str, res, claimed: int = 1, what: str = "B - A", improve: bool = True) -> None:
        """Print one comparison line and keep its verdict (``res``: a stats.paired dict or why not)."""
        if isinstance(res, str):
            self.lines.append(f"  {name}: {res}")
            return
        v = verdict(res, claimed)
        half, mde = resolvable(res)
        text = f"  {name}: {what} = {_pts(res['diff'])} [{_pts(res['lo'])}, {_pts(res['hi'])}] points"
        if improve:
            text += f", P(B > A) = {res['p_improve']:.2f}"
        text += f" -> {v}"
        if v == "not resolved":
            text += f" ({self.resolvable_text(res, half, mde)})"
        self.lines.append(text)
        self.records.append(Comparison(claim, name, 100 * res["diff"], 100 * res["lo"], 100 * res["hi"], v, claimed,
                                       half_width=100 * half, detectable=100 * mde,
                                       p_improve=res["p_improve"] if improve else None, n_pairs=res["n_pairs"]))

    def resolvable_text(self, res: dict, half: float, mde: float) -> str:
        """The smallest difference this comparison could have resolved, in words."""
        if half > 0:
            return (f"resolvable here: {100 * half:.1f} points, the interval's half-width; {100 * mde:.1f} points "
                    f"with 80 % power")
        from harness.protocol.stats import cell_variance, detectable_difference

        se = math.sqrt(cell_variance(len(self.tasks), len(self.seeds), self.episodes, p=0.5))
        return (f"no episode pair differs, so the interval is a point; this design resolves "
                f"{100 * detectable_difference(se, se):.1f} points at worst (unpaired, p = 0.5, 80 % power)")

    def missing(self, why: str) -> None:
        self.lines.append(f"  {why}")


def share(cell, outcomes: tuple[str, ...], on: tuple[str, ...]) -> float:
    """The share of ``cell``'s episodes on tasks ``on`` whose outcome is one of ``outcomes``."""
    rows = [r for r in cell.rows if r["task"] in on]
    return sum(r["outcome"] in outcomes for r in rows) / len(rows) if rows else float("nan")


def _claim_a(c: _Claims) -> None:
    from harness.analysis.tables import pct, summarise

    c.lines.append("(a) CFG lifts VQActFlow and cuts wrong-task outcomes (B = VQActFlow at w, A = VQActFlow at w = 1)")
    base, why = c.find(OURS)
    ws = sorted({x.cfg_weight for x in c.cells if x.method == OURS and x.critic_lambda == 0 and x.cfg_weight > 1})
    if why:
        c.missing(why)
    if not ws:
        sweep = c.sweep_command("cfg", f" --methods {OURS},{DISCRETE} --weights 1,2,4,8")
        c.missing(f"missing: VQActFlow at any w > 1: run `{sweep}`")
    guided = {}
    for w in ws:
        b, why_b = c.find(OURS, w)
        if why_b:
            c.missing(why_b)
            continue
        guided[w] = b
        if base is None or why:
            continue
        c.add("a", f"w = {w:g} - w = 1, all tasks", c.paired(base, b, c.tasks))
        if c.lang != c.tasks:
            c.add("a", f"w = {w:g} - w = 1, language-needed tasks", c.paired(base, b, c.lang))
    # the outcome mechanism
    shown = ([(1.0, base)] if base is not None and not why else []) + sorted(guided.items())
    if not shown:
        return
    on = "all tasks" if c.lang == c.tasks else "the language-needed tasks"
    c.lines += ["", f"  Outcome mechanism (VQActFlow, share of episodes on {on}; missed grasp counts `failed` too):", "",
                "  | w | success % | wrong task % | missed grasp % | timeout % |", "  |---|---|---|---|---|"]
    for w, cell in shown:
        parts = [pct(share(cell, ("success",), c.lang))] + [pct(share(cell, oc, c.lang)) for _, oc in MECHANISM]
        c.lines.append(f"  | {w:g} | " + " | ".join(parts) + " |")
    if base is None or why or not guided:
        return
    best = max(guided, key=lambda w: summarise(guided[w], c.tasks).mean)

    def wrong(r: dict) -> int:
        return int(r["outcome"] == "wrong_task")

    c.lines.append("")
    c.add("a", f"wrong-task share, w = {best:g} (the best w > 1 by success on all tasks) - w = 1, {on}",
          c.paired(base, guided[best], c.lang, wrong), claimed=-1, what="change", improve=False)
    c.lines.append("    (the best w is chosen on these rows, so its interval does not allow for the choice)")


def _claim_b(c: _Claims) -> None:
    c.lines.append("(b) VQActFlow >= Discrete Policy at matched w (B = VQActFlow, A = Discrete Policy)")
    ws = sorted({x.cfg_weight for x in c.cells if x.method in (OURS, DISCRETE) and x.critic_lambda == 0})
    for w in ws or [1.0]:
        (a, why_a), (b, why_b) = c.find(DISCRETE, w), c.find(OURS, w)
        if why_a or why_b:
            c.missing(f"w = {w:g}: " + "; ".join(x for x in (why_a, why_b) if x))
            continue
        c.add("b", f"w = {w:g}", c.paired(a, b, c.tasks))


def _claim_c(c: _Claims) -> None:
    c.lines.append("(c) the critic adds on top of CFG (B = with the critic, A = the same w without)")
    critics = sorted((x for x in c.cells if x.method == OURS and x.critic_lambda > 0),
                     key=lambda x: (x.cfg_weight, x.critic_step, x.critic_lambda))
    if not critics:
        c.missing(f"missing: no critic cells: run `{c.sweep_command('critic')}`")
    for x in critics:
        name = f"w = {x.cfg_weight:g}, λ = {x.critic_lambda:g} ({x.critic_step})"
        b, why_b = c.find(OURS, x.cfg_weight, x.critic_lambda, x.critic_step, int(x.K) if x.K else None)
        a, why_a = c.find(OURS, x.cfg_weight, k=int(x.K) if x.K else None)
        if why_a or why_b:
            c.missing(f"{name}: " + "; ".join(y for y in (why_a, why_b) if y))
            continue
        c.add("c", name, c.paired(a, b, c.tasks))


def _jerks(cell) -> np.ndarray:
    vals = []
    for r in cell.rows:
        try:
            v = float(r.get("peak_jerk", ""))
        except ValueError:
            continue
        if math.isfinite(v):
            vals.append(v)
    return np.array(vals)


def _claim_d(c: _Claims) -> None:
    c.lines.append("(d) VQ decoders are smoother than CFM (peak jerk per episode, unguided; the paper: ~50x)")
    cfm, why_cfm = c.find(CONTINUOUS)
    if why_cfm:
        c.missing(why_cfm)
    for m in (OURS, DISCRETE):
        cell, why = c.find(m)
        if why:
            c.missing(why)
        if why or why_cfm:
            continue
        ja, jb = _jerks(cfm), _jerks(cell)
        if len(ja) == 0 or len(jb) == 0:
            c.missing(f"CFM / {m}: no finite peak-jerk values in the rows")
            continue
        rng = np.random.default_rng(0)
        ratios = [np.median(rng.choice(ja, len(ja))) / np.median(rng.choice(jb, len(jb))) for _ in range(2000)]
        lo, hi = (float(q) for q in np.quantile(ratios, [0.025, 0.975]))
        r = float(np.median(ja) / np.median(jb))
        v = verdict({"lo": lo - 1, "hi": hi - 1}, 1)
        text = (f"  median peak jerk: CFM {np.median(ja):.3g}, {m} {np.median(jb):.3g}; CFM / {m} = {r:.2f} "
                f"[{lo:.2f}, {hi:.2f}] (bootstrap of the medians, unpaired) -> {v}")
        if v == "not resolved":
            text += f" (resolvable here: a ratio {1 + (hi - lo) / 2:.2f}x, the interval's half-width)"
        c.lines.append(text)
        c.records.append(Comparison("d", f"CFM / {m}, median peak jerk", r, lo, hi, v, 1, unit="ratio",
                                    half_width=(hi - lo) / 2, n_pairs=0))


def _claim_e(c: _Claims) -> None:
    from harness.analysis.tables import pct, summarise

    c.lines.append("(e) the codebook size has an interior optimum, K = 512 in the paper (VQActFlow, w = 1)")
    ks = sorted({int(x.K) for x in c.cells if x.method == OURS and x.K and x.cfg_weight == 1 and x.critic_lambda == 0})
    cells = {}
    for k in ks:
        cell, why = c.find(OURS, k=k)
        if why:
            c.missing(why)
        else:
            cells[k] = cell
    if len(ks) < 3:
        c.missing(f"an interior optimum needs >= 3 codebook sizes (have {', '.join(map(str, ks)) or 'none'}): run "
                  f"`{c.sweep_command('codebook', ' --sizes 128,256,512,1024')}`")
    sums = {k: summarise(cell, c.tasks) for k, cell in cells.items()}
    for k, s in sums.items():
        c.lines.append(f"  K = {k}: {pct(s.mean)} [{pct(s.lo)}, {pct(s.hi)}]")
    done: dict = {}  # (A's K, B's K) -> paired result, each pair printed once

    def pair(a: int, b: int):
        if (a, b) not in done:
            done[(a, b)] = c.paired(cells[a], cells[b], c.tasks)
            paper = " (the paper's)" if b == PAPER_K else ""
            c.add("e", f"K = {b}{paper} - K = {a}", done[(a, b)])
        return done[(a, b)]

    if PAPER_K in cells:
        for k in cells:
            if k != PAPER_K:
                pair(k, PAPER_K)
    if len(cells) < 3:
        return
    best = max(sums, key=lambda k: sums[k].mean)
    ends, inner = (min(cells), max(cells)), [k for k in cells if k not in (min(cells), max(cells))]
    if best in inner:  # the best interior K must beat both ends
        pairs = [(k, best) for k in ends]
    else:  # the best is at an end: does the best interior K lose to it?
        pairs = [(best, max(inner, key=lambda k: sums[k].mean))]
    found = [pair(a, b) for a, b in pairs]
    if any(isinstance(r, str) for r in found):
        return
    vs = [verdict(r) for r in found]
    v = "opposite" if "opposite" in vs else ("reproduced" if all(x == "reproduced" for x in vs) else "not resolved")
    weakest = min(found, key=lambda r: r["lo"])
    where = "interior" if best in inner else "at an end"
    c.lines.append(f"  best K = {best} ({where}) -> {v} (interior optimum: reproduced when the best interior K beats "
                   f"both ends, opposite when an end beats every interior K)")
    half, mde = resolvable(weakest)
    c.records.append(Comparison("e", f"interior optimum (best K = {best}, {where}; the weakest pair)",
                                100 * weakest["diff"], 100 * weakest["lo"], 100 * weakest["hi"], v, 1,
                                half_width=100 * half, detectable=100 * mde, p_improve=weakest["p_improve"],
                                n_pairs=weakest["n_pairs"]))


CLAIMS = {"a": _claim_a, "b": _claim_b, "c": _claim_c, "d": _claim_d, "e": _claim_e}


def claims(root: Path, suite: str, language: str | None = None) -> tuple[str, list[Comparison]]:
    """The claims report of ``suite`` under results root ``root`` (markdown-ish text) and its verdicts."""
    # the command lines recorded in the evaluations' manifests
    from harness.analysis.report import _commands

    c = _Claims(root, suite, language)
    lang = f"all {len(c.tasks)}" if c.lang == c.tasks else ", ".join(c.lang)
    if c.no_lang:
        lang = "none among these tasks, so every task stands in for them"
    c.lines += [(f"## Paper claims on {suite} (results root {c.root}; K = {c.K or '–'}; "
                 f"{len(c.seeds)} seed(s) x {c.episodes} episodes per task; language-needed tasks: {lang})"), "",
                ("Paired 95 % intervals of B - A on shared (seed, task, initial state); a verdict is \"reproduced\" "
                 "only when the interval excludes 0 in the paper's direction.")]
    made = _commands([c.ref])
    c.lines.append(f"A missing cell's command below carries the seeds and episodes of {c.ref.label}"
                   + (f", which was made by `{made[0]}`: add its other options" if made else "") + ".")
    c.lines.append("")
    for i, fn in enumerate(CLAIMS.values()):
        if i:
            c.lines.append("")
        fn(c)
    return "\n".join(c.lines) + "\n", c.records


def cmd_claims(args) -> None:
    from harness.protocol.store import results_root

    text, records = claims(results_root(args.results), args.suite, args.language_tasks)
    print(text, end="")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        rows = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(r).items()} for r in records]
        out.write_text(json.dumps(rows, indent=2) + "\n")  # NaN (not computed) as null
        print(f"verdicts: {out}")


def add_parser(sub) -> None:
    p = sub.add_parser("claims", help="one verdict per paper claim (a)-(e), with its paired interval",
                       description="Read the cells of a suite and print, per claim of the paper, the paired "
                                   "comparisons that decide it and their verdicts (reproduced / opposite / not "
                                   "resolved); a missing cell prints the command that produces it.")
    p.add_argument("--suite", required=True, help="the suite whose cells to read (e.g. libero-goal, metaworld-goal)")
    p.add_argument("--results", help="results root (default ./results or $HARNESS_RESULTS)")
    p.add_argument("--language-tasks", help="comma-separated task ids where the instruction decides success "
                                            "(default: the suite's language_tasks; every task on libero-goal)")
    p.add_argument("--json", metavar="FILE", help="also write the verdicts as a JSON list of dicts (claim, "
                                                  "comparison, diff, lo, hi, verdict, ...)")
    p.set_defaults(fn=cmd_claims)
