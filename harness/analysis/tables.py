"""Tables computed only from episode rows (DESIGN.md §7): per task, then mean ± std across tasks, the
interquartile mean, and stratified-bootstrap intervals over tasks × seeds; missing or partial cells
show as such, never averaged away.

An *evaluation* is one eval directory: one trained policy (one training seed) at one guidance setting.
A *cell* is a setting across its training seeds: the evaluations that share a ``cell_key`` (the same
training, evaluation and critic settings but for the seeds; ``store.cell_key``). Cells are put side by
side only when their protocol fingerprints agree and they ran the same training seeds (DESIGN.md §5).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.protocol import store
from harness.protocol.stats import (
    bootstrap_se,
    cell_variance,
    detectable_difference,
    mean_std,
    stratified_bootstrap,
)
from suites.base import OUTCOMES


class TableError(ValueError):
    pass


@dataclass
class Evaluation:
    """One eval directory: ``episodes.csv`` rows of one trained policy at one guidance setting."""

    method: str
    cfg_weight: float
    critic_lambda: float
    critic_step: str
    K: str
    seed: int
    rows: list[dict]
    fingerprint: str
    fields: dict
    complete: bool
    expected: int  # episodes per task the evaluation asked for
    eval_dir: Path
    cell_key: str
    sequential: dict | None = None  # eval.until_ci > 0: the stopping record of the DONE marker
    starts: str = "eval"  # eval.starts: "train" / "val" = the start checks (kept out of the ordinary cells)
    parameters: int | None = None  # the policy's trainable parameters (its summary.json); None before they were recorded
    temperature: float = 1.0  # eval.temperature tau of the code logits (1 = the paper's sampler)


@dataclass
class Cell:
    """The evaluations of one setting at its training seeds (sorted by seed)."""

    evals: list[Evaluation]
    rows: list[dict] = field(init=False)

    def __post_init__(self):
        self.evals.sort(key=lambda e: e.seed)
        self.rows = [r for e in self.evals for r in e.rows]

    def _first(self, name):
        return getattr(self.evals[0], name)

    method = property(lambda self: self._first("method"))
    cfg_weight = property(lambda self: self._first("cfg_weight"))
    critic_lambda = property(lambda self: self._first("critic_lambda"))
    critic_step = property(lambda self: self._first("critic_step"))
    temperature = property(lambda self: self._first("temperature"))
    K = property(lambda self: self._first("K"))
    fingerprint = property(lambda self: self._first("fingerprint"))
    fields = property(lambda self: self._first("fields"))
    eval_dir = property(lambda self: self._first("eval_dir"))

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(e.seed for e in self.evals)

    @property
    def parameters(self) -> int | None:
        """The trainable parameters of the cell's policies (the same at every seed), None where a run's
        summary.json does not record them (trained before they were recorded) or the seeds disagree."""
        counts = {e.parameters for e in self.evals}
        return counts.pop() if len(counts) == 1 else None

    @property
    def complete(self) -> bool:
        return all(e.complete for e in self.evals)

    @property
    def expected(self) -> int:
        """Episodes per task expected over all seeds."""
        return sum(e.expected for e in self.evals)

    @property
    def label(self) -> str:
        from harness.protocol.registry import METHODS

        parts = [self.method]
        if self.method in METHODS and METHODS.entry(self.method).guidance:
            parts.append(f"w={self.cfg_weight:g}")
        if self.critic_lambda:
            parts.append(f"λ={self.critic_lambda:g}" + (f" ({self.critic_step})" if self.critic_step != "eq11" else ""))
        if self.temperature != 1.0:
            parts.append(f"τ={self.temperature:g}")
        return " ".join(parts)

    def task_success(self, task: str) -> tuple[int, int]:
        rs = [r for r in self.rows if r["task"] == task]
        return sum(int(r["success"]) for r in rs), len(rs)

    def scores(self, task_ids: tuple[str, ...], hit=None) -> tuple[np.ndarray, np.ndarray]:
        """rates (S, T) and episode counts n (S, T) per (training seed, task); rate NaN where n = 0.
        hit(row) -> 0/1 (default: success)."""
        hit = hit or (lambda r: int(r["success"]))
        col = {t: i for i, t in enumerate(task_ids)}
        s_, n = np.zeros((len(self.evals), len(task_ids))), np.zeros((len(self.evals), len(task_ids)), dtype=np.int64)
        for i, e in enumerate(self.evals):
            for r in e.rows:
                if r["task"] in col:
                    s_[i, col[r["task"]]] += hit(r)
                    n[i, col[r["task"]]] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, s_ / np.maximum(n, 1), np.nan), n

    def outcomes(self, task_ids: tuple[str, ...], hit=None) -> np.ndarray:
        """(S, T, E) success in {0, 1} by (seed, task, episode index), NaN where an episode is missing;
        hit(row) -> 0/1 counts something else (e.g. a wrong_task outcome). Pairs need equal episode counts."""
        hit = hit or (lambda r: int(r["success"]))
        E = min(e.expected for e in self.evals)
        out = np.full((len(self.evals), len(task_ids), E), np.nan)
        col = {t: i for i, t in enumerate(task_ids)}
        for i, e in enumerate(self.evals):
            for r in e.rows:
                ep = int(r["episode"])
                if r["task"] in col and ep < E:
                    out[i, col[r["task"]], ep] = int(hit(r))
        return out


_READ: dict = {}  # eval.json → (its, episodes.csv's and DONE's stat, Evaluation): a folder is read once per change


def _stat(path: Path) -> tuple | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def _evaluation(meta_path: Path) -> Evaluation:
    """The evaluation in ``meta_path``'s folder; read again only when a file of it changed."""
    folder = meta_path.parent
    key = (_stat(meta_path), _stat(folder / "episodes.csv"), _stat(folder / "DONE"))
    seen = _READ.get(str(meta_path))
    if seen is None or seen[0] != key:
        seen = _READ[str(meta_path)] = (key, _read_evaluation(meta_path))
    return seen[1]


def _read_evaluation(meta_path: Path) -> Evaluation:
    folder = meta_path.parent
    meta = store.read_json(meta_path)
    from harness.stages.evaluator import read_rows

    rows = read_rows(folder / "episodes.csv")
    e = meta["eval"]
    seed = int(rows[0]["train_seed"]) if rows and rows[0].get("train_seed", "") != "" else 0
    expected, sequential = int(e["episodes"]), None
    if e.get("until_ci", 0) and (folder / "DONE").exists():  # sequential: as many as the rule ran
        marker = store.read_json(folder / "DONE")
        expected, sequential = int(marker["episodes_per_task"]), marker["sequential"]
    return Evaluation(
        parameters=_parameters(folder.parents[1]), method=folder.parents[2].name, cfg_weight=float(e["cfg_weight"]), critic_lambda=float(e["critic_lambda"]),
        critic_step=e.get("critic_step", "eq11"), K=rows[0]["K"] if rows else "", seed=seed, rows=rows,
        fingerprint=meta["fingerprint"], fields=meta["fingerprint_fields"], complete=(folder / "DONE").exists(),
        expected=expected, eval_dir=folder, cell_key=_cell_key(meta, folder), sequential=sequential,
        starts=e.get("starts", "eval"), temperature=float(e.get("temperature", 1.0)),
    )


def _parameters(run: Path) -> int | None:
    """``trainable_parameters`` of the run's ``summary.json`` (``pipeline.ensure_policy`` writes it), read
    without loading the model; None when the file or the entry is absent (runs trained before it)."""
    try:
        n = store.read_json(run / "summary.json").get("trainable_parameters")
    except (OSError, ValueError, AttributeError):
        return None
    return int(n) if isinstance(n, (int, float)) else None


def parameters_text(n: int | None) -> str:
    """A parameter count as tables print it: 11.69 M, 45.3 k, 812; "–" when unknown."""
    if n is None:
        return "–"
    return f"{n / 1e6:.2f} M" if n >= 1e6 else f"{n / 1e3:.1f} k" if n >= 1e3 else str(n)


def _cell_key(meta: dict, folder: Path) -> str:
    """The evaluation's cell key. Evaluations with a critic written before the fix of ``store.cell_key``
    (it kept the per-seed critic key, so a critic cell's seeds never pooled) get it recomputed from the
    run's and the critic's config files."""
    key = meta.get("cell_key") or folder.name
    if "critic" not in meta:
        return key
    run = folder.parents[1]
    try:
        train_pre = store.read_json(run / "config.json")
        critic_pre = store.read_json(run / "critics" / meta["critic"] / "config.json")
    except (OSError, ValueError):
        return key
    train_pre.pop("resolved", None)
    pre = {k: v for k, v in meta.items() if k not in ("fingerprint", "fingerprint_fields", "cell_key")}
    return store.cell_key(train_pre, pre, critic_pre)


def evaluations(root: Path, suite: str, methods: list[str] | None = None) -> list[Evaluation]:
    """Every evaluation of ``suite`` under ``root`` (optionally only some methods)."""
    out = []
    for ev in sorted((Path(root) / "runs" / suite).glob("*/*/eval/*/eval.json")):
        if methods and ev.parents[3].name not in methods:
            continue
        out.append(_evaluation(ev))
    return out


def collect(root: Path, suite: str, methods: list[str] | None = None, starts: str = "eval") -> list[Cell]:
    """Every cell of ``suite`` under ``root``: its evaluations grouped by cell key (one per seed). Only
    the evaluations from ``starts`` (``eval.starts``): the training-start checks (``"train"``) are never
    mixed with the ordinary cells; ``per_task`` shows them as a row of the cell they check."""
    groups: dict[str, list[Evaluation]] = {}
    for e in evaluations(root, suite, methods):
        if e.starts != starts:
            continue
        groups.setdefault(e.cell_key, []).append(e)
    cells = []
    for evs in groups.values():
        by_seed: dict[int, Evaluation] = {}
        for e in evs:  # one evaluation per seed: a duplicate (same setting, same seed) keeps the fuller one
            if e.seed not in by_seed or (e.complete, len(e.rows)) > (by_seed[e.seed].complete, len(by_seed[e.seed].rows)):
                by_seed[e.seed] = e
        cells.append(Cell(list(by_seed.values())))
    return cells


def compared_fields(c: Cell) -> dict:
    """What must agree between cells of one table: the protocol fingerprint and the training seeds."""
    return dict(c.fields) | {"train_seeds": list(c.seeds)}


def check_fingerprints(cells: list[Cell], allow_mismatch: bool) -> str | None:
    """Raise TableError if cells were not run under one protocol (fingerprint and training seeds);
    with ``allow_mismatch`` return a footnote naming the fields that differ."""
    if len({(c.fingerprint, c.seeds) for c in cells}) <= 1:
        return None
    ref = compared_fields(cells[0])
    fields = [compared_fields(c) for c in cells]
    diff = sorted({k for f in fields for k in set(ref) | set(f) if f.get(k) != ref.get(k)})
    detail = "; ".join(f"{k}: " + ", ".join(sorted({store.canonical(f.get(k)) for f in fields})) for k in diff)
    if not allow_mismatch:
        raise TableError(
            f"cells were run under different protocols ({detail}); rerun them matched, "
            f"or pass --allow-mismatch to tabulate anyway with a footnote"
        )
    return f"Protocol mismatch allowed (--allow-mismatch): the cells differ in {detail}."


def pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f}"


@dataclass
class Summary:
    """One cell's numbers over ``task_ids``. status: ok | partial | missing; rates are fractions.

    mean ± std: the mean over tasks of the per-task rate (seeds pooled) and its spread across tasks
    (the paper's band); iqm: the interquartile mean of the (seed, task) scores; lo/hi and iqm_lo/iqm_hi:
    95 % two-level stratified-bootstrap intervals (``stats.stratified_bootstrap``); se: the bootstrap
    standard error of the mean."""

    status: str
    have: int  # episodes present (over the expected tasks)
    expected: int  # episodes expected: episodes per task x tasks x seeds
    task_rates: dict  # task -> success fraction (tasks with at least one episode), seeds pooled
    seeds: int = 0
    mean: float = float("nan")
    std: float = float("nan")
    lo: float = float("nan")
    hi: float = float("nan")
    iqm: float = float("nan")
    iqm_lo: float = float("nan")
    iqm_hi: float = float("nan")
    se: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def summarise(cell: Cell | None, task_ids: tuple[str, ...], outcomes: tuple[str, ...] = ("success",)) -> Summary:
    """Rate of ``outcomes`` per task, mean ± std across tasks, IQM, stratified-bootstrap intervals."""
    if cell is None:
        return Summary("missing", 0, 0, {})
    covered = (cell.fields or {}).get("eval_tasks")
    if covered:  # trained on recorded demos: only the tasks they cover were evaluated (docs/suites-libero.md)
        task_ids = tuple(t for t in task_ids if t in set(covered))
    expected = cell.expected * len(task_ids)
    rows = [r for r in cell.rows if r["task"] in task_ids]
    hit = (lambda r: int(r["success"]) == 1) if outcomes == ("success",) else (lambda r: r["outcome"] in outcomes)
    per: dict[str, list[int]] = {}
    for r in rows:
        per.setdefault(r["task"], []).append(int(hit(r)))
    rates = {t: sum(v) / len(v) for t, v in per.items()}
    rates_st, n_st = cell.scores(task_ids, lambda r: int(hit(r)))
    full = cell.complete and all(n_st[i, j] >= e.expected for i, e in enumerate(cell.evals) for j in range(len(task_ids)))
    s = Summary("ok" if full else "partial", len(rows), expected, rates, seeds=len(cell.evals))
    s.tasks = len(task_ids)  # the tasks this cell was evaluated on (fewer with recorded demos)
    if full:
        s.mean, s.std = mean_std(rates[t] for t in task_ids)
        _, s.lo, s.hi = stratified_bootstrap(rates_st, n_st, "mean")
        s.iqm, s.iqm_lo, s.iqm_hi = stratified_bootstrap(rates_st, n_st, "iqm")
        s.se = bootstrap_se(rates_st, n_st, "mean")
    return s


def power_note(summaries: list[Summary], tasks: int) -> str | None:
    """The detectable-difference footnote of a table: for its design (tasks x seeds x episodes) at the
    worst-case p = 0.5, and at the cells' measured bootstrap standard errors."""
    ok = [s for s in summaries if s.ok]
    if not ok:
        return None
    tasks = min((getattr(s, "tasks", 0) or tasks for s in ok), default=tasks)
    S = min(s.seeds for s in ok)
    E = min(s.expected // max(1, tasks * s.seeds) for s in ok)
    se_design = math.sqrt(cell_variance(tasks, S, E, p=0.5))
    worst = detectable_difference(se_design, se_design)
    se_obs = float(np.median([s.se for s in ok]))
    measured = detectable_difference(se_obs, se_obs)
    return (f"Power: {tasks} tasks × {S} seed(s) × {E} episodes per cell detect a difference of "
            f"{100 * worst:.1f} points between two cells with 80 % power at the 5 % level (two-sided, "
            f"unpaired, binomial worst case p = 0.5; {100 * measured:.1f} points at the cells' median bootstrap "
            f"standard error). Smaller differences in this table are not resolved.")


def _same_policies(a: Cell, b: Cell) -> bool:
    """The two cells evaluate the same trained policies (run folders) at the same guidance."""
    runs = lambda c: sorted(str(e.eval_dir.parents[1]) for e in c.evals)  # noqa: E731
    return runs(a) == runs(b) and (a.cfg_weight, a.critic_lambda, a.critic_step) == (b.cfg_weight, b.critic_lambda, b.critic_step)


START_CHECK_ROWS = {"train": "from its training demos' starts %", "val": "from its held-out demos' starts %"}


def per_task(cells: list[Cell], task_ids: tuple[str, ...], footnote: str | None = None,
             training: list[Cell] | None = None, held_out: list[Cell] | None = None) -> dict:
    """Rows = tasks + summary rows, columns = cells. Returns {"header", "rows", "notes"}. ``training``:
    training-start checks (``collect(..., starts="train")``); a cell with one gets the row "from its
    training demos' starts", the success of the same policies from the starts of their own training
    demos ("cannot reproduce what it was shown" against "does not generalise"). ``held_out``: the same
    from the held-out validation demos' starts (``starts="val"``: new starts drawn as the demos' were,
    against the suite's evaluation starts: "does not generalise" against "the evaluation starts differ")."""
    header = ["task"] + [c.label + ("" if c.complete else " (partial)") for c in cells]
    rows = []
    for task in task_ids:
        line = [task]
        for c in cells:
            s, n = c.task_success(task)
            if n == 0:
                line.append("missing")
                continue
            line.append(f"{pct(s / n)}" + ("" if n == c.expected else f" ({n}/{c.expected} ep)"))
        rows.append(line)
    sums = [summarise(c, task_ids) for c in cells]
    rows.append(["mean ± std (tasks)"] + [f"{pct(s.mean)} ± {pct(s.std)}" if s.ok else s.status for s in sums])
    rows.append(["95% CI of the mean"] + [f"[{pct(s.lo)}, {pct(s.hi)}]" if s.ok else "–" for s in sums])
    rows.append(["IQM [95% CI]"] + [f"{pct(s.iqm)} [{pct(s.iqm_lo)}, {pct(s.iqm_hi)}]" if s.ok else "–" for s in sums])
    rows.append(["seeds × episodes/task"] + [f"{len(c.evals)} × {c.evals[0].expected}" for c in cells])
    rows.append(["trainable parameters"] + [parameters_text(c.parameters) for c in cells])
    for which, found in (("train", training), ("val", held_out)):
        checks = [next((t for t in found or [] if _same_policies(c, t)), None) for c in cells]
        if any(checks):
            line = [START_CHECK_ROWS[which]]
            for t in checks:
                if t is None:
                    line.append("–")
                    continue
                s = summarise(t, task_ids)
                line.append(f"{pct(s.mean)} ({len(t.rows)} ep)" if s.ok else s.status)
            rows.append(line)
    for outcome in OUTCOMES:
        counts = [sum(r["outcome"] == outcome for r in c.rows) for c in cells]
        if any(counts):
            rows.append([f"outcome: {outcome} %"] + [pct(k / max(1, len(c.rows))) for k, c in zip(counts, cells)])
    notes = [footnote] if footnote else []
    notes.append("CI: 95 % stratified bootstrap over tasks × seeds (seeds resampled within each task, then each "
                 "seed's episodes); IQM: interquartile mean of the (seed, task) scores (Agarwal et al. 2021).")
    pn = power_note(sums, len(task_ids))
    if pn:
        notes.append(pn)
    notes += sequential_notes(cells)
    return {"header": header, "rows": rows, "notes": notes}


def sequential_notes(cells: list[Cell]) -> list[str]:
    """One note per sequentially evaluated (``eval.until_ci``) evaluation: where it stopped and why, and
    its anytime-valid interval (the one whose coverage survives the data-dependent stop)."""
    out = []
    for c in cells:
        for e in c.evals:
            q = e.sequential
            if q:
                why = "the interval reached the target" if q["stopped"] == "interval" else "the episode cap"
                out.append(f"{c.label} seed {e.seed}: sequential (± {100 * q['half_width_target']:g} points), stopped "
                           f"after {q['episodes_per_task']} episodes per task at {why}; anytime-valid 95 % interval "
                           f"[{pct(q['anytime_lo'])}, {pct(q['anytime_hi'])}] (Hoeffding, union bound over the looks).")
    return out


def markdown(table: dict, title: str | None = None) -> str:
    h = table["header"]
    lines = [f"### {title}", ""] if title else []
    lines.append("| " + " | ".join(h) + " |")
    lines.append("|" + "|".join(["---"] * len(h)) + "|")
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in table["rows"]]
    for n in table["notes"]:
        lines += ["", f"Note: {n}"]
    return "\n".join(lines) + "\n"


def write(table: dict, name: str, root: Path, title: str | None = None) -> tuple[Path, Path]:
    out = Path(root) / "tables"
    md, cs = out / f"{name}.md", out / f"{name}.csv"
    store.write_text(md, markdown(table, title))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(table["header"])
    w.writerows(table["rows"])
    store.write_text(cs, buf.getvalue())
    return md, cs


def summary_table(cells: list[Cell], labels: list[str] | None = None, task_ids: tuple[str, ...] | None = None) -> dict:
    """One row per cell: success mean ± std over tasks, 95 % CI, IQM, seeds, episodes, status."""
    header = ["cell", "success % (mean ± std over tasks)", "95% CI", "IQM", "seeds", "episodes", "status",
              "trainable parameters"]
    rows = []
    if labels is None:
        labels = [c.label for c in cells]
        if len({c.K for c in cells}) > 1:  # a codebook sweep: cells that differ only in K get it in the label
            labels = [f"{lab} K={c.K}" if c.K else lab for lab, c in zip(labels, cells)]
    for i, c in enumerate(cells):
        tasks = task_ids or tuple(sorted({r["task"] for r in c.rows}))
        s = summarise(c, tasks)
        rows.append([labels[i], f"{pct(s.mean)} ± {pct(s.std)}" if s.ok else s.status,
                     f"[{pct(s.lo)}, {pct(s.hi)}]" if s.ok else "–", pct(s.iqm) if s.ok else "–",
                     str(len(c.evals)), str(len(c.rows)), "done" if c.complete else "partial",
                     parameters_text(c.parameters)])
    return {"header": header, "rows": rows, "notes": []}


def cells_of(results: list[tuple], root: Path, suite: str) -> list[Cell]:
    """The table cells of a sweep's ``(cell, eval_dir)`` results (``Cell``, seeds pooled), in sweep order;
    a cell holds only these evaluations (not other seeds the results root may have of it)."""
    pos = {out: i for i, (_, out) in enumerate(results)}
    groups: dict[str, list] = {}
    for e in evaluations(root, suite):
        if e.eval_dir in pos:
            groups.setdefault(e.cell_key, []).append(e)
    cells = [Cell(evs) for evs in groups.values()]
    return sorted(cells, key=lambda c: min(pos[e.eval_dir] for e in c.evals))
