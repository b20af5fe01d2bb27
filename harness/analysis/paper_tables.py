"""The paper's tables (Tables I-V and the sweep behind Fig. 2) as TOML specs over episode rows.

Each spec in ``harness/specs/tables/<name>.toml`` names the paper's suite, a default CPU stand-in
suite, and its rows as cell selectors with the paper's number beside each where the paper gives one::

    title = "Success rate (%) for different policies (Table I)"
    paper_ref = "Table I"
    paper_suite = "libero-90"            # the suite the paper's numbers come from
    paper_suite_label = "LIBERO-90"      # how the paper column is labelled on any other suite
    default_suite = "metaworld-goal"     # the suite tabulated when none is named
    kind = "success"                     # success | outcomes | per_task | latency
    label_columns = ["Method", "CFG w"]  # the descriptive columns; each row gives one label per column
    rows = [
      {label = ["VQActFlow", "2"], select = {method = "vqactflow", cfg_weight = 2.0}, paper = 77.6},
    ]

A selector matches an evaluation (``tables.Cell``) by ``method``, ``cfg_weight`` (default 1, i.e.
unguided), ``critic_lambda`` (default 0) and ``K`` (default: any; when evaluations at several K
match, the suite's main K, the one most evaluations used, is taken). ``kind = "outcomes"`` adds
``metrics = [{name, label, outcomes = [...]}]`` and a table ``paper = {name = number}`` per row;
``kind = "per_task"`` adds ``paper_tasks`` (the paper's task names) and a list ``paper_tasks`` per row.

Per cell (its training seeds pooled): success % = mean over tasks of the per-task success rate, ± std
across tasks, the interquartile mean (IQM) of the (seed, task) scores, and 95 % stratified-bootstrap
intervals of both (seeds resampled within each task, then their episodes; ``harness.protocol.stats``), and, as
the last column, the trainable parameters of the cell's policy stage (``trainable_parameters`` of its
run's summary.json; "–" for runs trained before it was recorded). Every
table ends with the detectable-difference (power) footnote. A selector with no evaluation shows ``missing`` (with the command
that produces it in a note); an evaluation that is unfinished, or has fewer tasks or episodes than
asked for, shows ``partial (n/N)`` with n episodes present of N expected, never a mean of what is
there. Cells run under different protocols are refused (``tables.check_fingerprints``) unless
``allow_mismatch``, which footnotes the differing fields. The paper column is headed ``paper`` only
on the paper's own suite, else ``paper (<paper_suite_label>)``: a CPU stand-in is not the paper's
benchmark, and the numbers beside it are the paper's, not a target for that suite.

Latency (``kind = "latency"``, Table V) reads ``<results>/bench/latency-<preset>.csv`` as written by
``harness bench latency --preset <preset>``, one row per configuration::

    config,median_ms,p10_ms,p90_ms,ratio
    unguided,12.1,11.8,12.9,1.00
    cfg,21.7,21.0,23.2,1.79
    critic,17.5,17.0,18.8,1.45
    cfg+critic,27.9,27.0,29.6,2.31

``config`` is one of ``unguided``, ``cfg``, ``critic``, ``cfg+critic``; the ms columns are per action
chunk (B = 1) and ``ratio`` is median_ms / median_ms of ``unguided``; further columns (device, w,
lambda, trials, ...) are allowed and ignored. Absent files show as missing with the command.

Outputs: ``<results>/tables/<name>-<suite>.md`` and ``.csv`` (``latency[-<preset>]`` for Table V);
the CSV holds the numbers (percentages 0-100, blank where missing) and a status column, not the strings.
"""
from __future__ import annotations

import csv
import math
import tomllib
from collections import Counter
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from harness.analysis.tables import (
    Cell,
    Summary,
    TableError,
    check_fingerprints,
    collect,
    parameters_text,
    power_note,
    summarise,
)

KINDS = ("success", "outcomes", "per_task", "latency")
LATENCY_CONFIGS = ("unguided", "cfg", "critic", "cfg+critic")
_SPEC_KEYS = {"title", "paper_ref", "paper_suite", "paper_suite_label", "default_suite", "kind",
              "label_columns", "rows", "metrics", "paper_tasks"}
_ROW_KEYS = {"label", "select", "paper", "paper_tasks", "config"}
_SELECT_KEYS = {"method", "cfg_weight", "critic_lambda", "critic_step", "K"}


# ---- specs ---------------------------------------------------------------------------------------
def spec_names(group: str) -> list[str]:
    """Names of the specs in ``harness/specs/<group>/`` (group: tables or figures)."""
    folder = resources.files("harness.specs").joinpath(group)
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_spec(group: str, name: str) -> dict:
    """The parsed TOML spec ``name`` of ``group``; an unknown name is a one-line error listing the names."""
    names = spec_names(group)
    if name not in names:
        what = "table" if group == "tables" else "figure"
        raise TableError(f"unknown paper {what} {name!r}; {group}: {', '.join(names)}")
    spec = tomllib.loads(resources.files("harness.specs").joinpath(group, f"{name}.toml").read_text())
    spec["name"] = name
    return spec


def _check_table_spec(spec: dict) -> dict:
    name = spec["name"]
    bad = set(spec) - _SPEC_KEYS - {"name"}
    if bad:
        raise TableError(f"table spec {name}: unknown keys {sorted(bad)}; valid: {sorted(_SPEC_KEYS)}")
    for key in ("title", "paper_ref", "paper_suite", "paper_suite_label", "kind", "label_columns", "rows"):
        if key not in spec:
            raise TableError(f"table spec {name}: missing key {key!r}")
    if spec["kind"] not in KINDS:
        raise TableError(f"table spec {name}: kind {spec['kind']!r} is not one of {', '.join(KINDS)}")
    for i, row in enumerate(spec["rows"]):
        bad = set(row) - _ROW_KEYS
        if bad:
            raise TableError(f"table spec {name}, row {i}: unknown keys {sorted(bad)}")
        if len(row["label"]) != len(spec["label_columns"]):
            raise TableError(f"table spec {name}, row {i}: {len(row['label'])} labels for "
                             f"{len(spec['label_columns'])} label columns")
        if spec["kind"] == "latency":
            if row.get("config") not in LATENCY_CONFIGS:
                raise TableError(f"table spec {name}, row {i}: config must be one of {LATENCY_CONFIGS}")
            continue
        sel = row.get("select", {})
        if "method" not in sel or set(sel) - _SELECT_KEYS:
            raise TableError(f"table spec {name}, row {i}: select needs 'method' and only {sorted(_SELECT_KEYS)}")
        if spec["kind"] == "per_task" and "paper_tasks" in row and len(row["paper_tasks"]) != len(spec["paper_tasks"]):
            raise TableError(f"table spec {name}, row {i}: paper_tasks has the wrong length")
    return spec


def list_tables() -> list[tuple[str, str]]:
    """(name, title) of every paper table spec."""
    return [(n, f"{s['paper_ref']}: {s['title']}") for n in spec_names("tables") for s in [load_spec("tables", n)]]


def is_table(name: str) -> bool:
    return name in spec_names("tables")


# ---- selecting and summarising cells ---------------------------------------------------------------
@dataclass(frozen=True)
class Selector:
    method: str
    cfg_weight: float = 1.0
    critic_lambda: float = 0.0
    K: int | None = None
    critic_step: str = "eq11"
    temperature: float = 1.0  # eval.temperature (1 = the paper's sampler)

    @classmethod
    def of(cls, d: dict) -> "Selector":
        return cls(d["method"], float(d.get("cfg_weight", 1.0)), float(d.get("critic_lambda", 0.0)),
                   None if d.get("K") is None else int(d["K"]), d.get("critic_step", "eq11"),
                   float(d.get("temperature", 1.0)))

    def describe(self) -> str:
        parts = [self.method, f"w={self.cfg_weight:g}", f"λ={self.critic_lambda:g}"]
        if self.critic_step != "eq11":
            parts.append(f"step={self.critic_step}")
        if self.K is not None:
            parts.append(f"K={self.K}")
        if self.temperature != 1.0:
            parts.append(f"τ={self.temperature:g}")
        return " ".join(parts)

    def command(self, suite: str) -> str:
        """The CLI command that produces this cell."""
        sets = f" --set tokenizer.codebook_size={self.K}" if self.K is not None else ""
        cmd = f"harness eval --suite {suite} --method {self.method}{sets}"
        if self.cfg_weight != 1.0:
            cmd += f" --cfg-weight {self.cfg_weight:g}"
        if self.critic_lambda:
            step = f" --set eval.critic_step={self.critic_step}" if self.critic_step != "eq11" else ""
            cmd = f"{cmd} --critic-lambda {self.critic_lambda:g}{step} --train-critic"
        if self.temperature != 1.0:
            cmd += f" --set eval.temperature={self.temperature:g}"
        return cmd


def main_K(cells: list[Cell]) -> str:
    """The codebook size most evaluations of the suite used ('' when no cell has a tokenizer)."""
    counts = Counter(c.K for c in cells if c.K != "")
    if not counts:
        return ""
    return max(counts, key=lambda k: (counts[k], int(k)))


def select(cells: list[Cell], sel: Selector, suite_K: str) -> tuple[Cell | None, str | None]:
    """The evaluation a selector names, and a note when several evaluations matched."""
    hits = [c for c in cells if c.method == sel.method and math.isclose(c.cfg_weight, sel.cfg_weight)
            and math.isclose(c.critic_lambda, sel.critic_lambda) and (sel.K is None or c.K == str(sel.K))
            and (sel.critic_lambda == 0 or c.critic_step == sel.critic_step)
            and math.isclose(c.temperature, sel.temperature)]
    if sel.K is None and len({c.K for c in hits}) > 1:
        hits = [c for c in hits if c.K == suite_K] or hits
    if not hits:
        return None, None
    hits.sort(key=lambda c: (c.complete, len(c.evals), len(c.rows)), reverse=True)
    note = None
    if len(hits) > 1:
        note = (f"{len(hits)} evaluations match {sel.describe()}; shown: {_where(hits[0])}; "
                f"not shown: {', '.join(_where(c) for c in hits[1:])}")
    return hits[0], note


def _where(c: Cell) -> str:
    d = c.eval_dir
    return f"{d.parents[1].name}/eval/{d.name}" if d is not None else "?"


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f}"


def _shown(s: Summary, with_std: bool = True) -> str:
    if s.status == "missing":
        return "missing"
    if s.status == "partial":
        return f"partial ({s.have}/{s.expected})"
    return f"{_pct(s.mean)} ± {_pct(s.std)}" if with_std else _pct(s.mean)


def _num(x: float | None) -> str:
    return "" if x is None or x != x else f"{x:.6g}"


def _paper(x) -> str:
    return "–" if x is None else f"{x:.1f}"


PARAMS_HEAD = "trainable params"  # the policy stage's, from the run's summary.json ("–" for runs from before)


def _params(cell: Cell | None) -> str:
    return parameters_text(cell.parameters if cell is not None else None)


def _params_num(cell: Cell | None) -> str:
    return "" if cell is None or cell.parameters is None else str(cell.parameters)


# ---- rendering -------------------------------------------------------------------------------------
def suite_task_ids(suite: str, cells: list[Cell]) -> tuple[str, ...]:
    from harness.protocol.registry import UnknownName, make_suite

    try:
        return make_suite(suite).task_ids
    except UnknownName:  # a suite not registered here (e.g. the paper's hardware): the tasks in its rows
        return tuple(sorted({r["task"] for c in cells for r in c.rows}))


def _suite_version(suite: str) -> str:
    from harness.protocol.registry import UnknownName, make_suite

    try:
        return f" v{make_suite(suite).version}"
    except UnknownName:
        return ""


def _suite_coverage(suite: str) -> str | None:
    """"n of N tasks of <suite>" when ``suite`` names a task subset (``libero-90@covered``)."""
    from harness.protocol.registry import UnknownName, make_suite

    try:
        return make_suite(suite).coverage()
    except (UnknownName, ValueError):
        return None


def render(name: str, root: Path, suite: str | None = None, allow_mismatch: bool = False,
           preset: str | None = None, fingerprints: set[str] | None = None) -> tuple[str, Path, Path]:
    """Render paper table ``name`` from the evaluations under results root ``root``.

    suite: the suite tabulated (default: the spec's stand-in); preset: for ``latency`` only, the bench
    preset to read (default: every ``bench/latency-*.csv`` found); fingerprints: only evaluations run
    under one of these protocols (``reproduce`` passes its own). Returns (markdown, md path, csv path)."""
    spec = _check_table_spec(load_spec("tables", name))
    root = Path(root)
    if spec["kind"] == "latency":
        return _render_latency(spec, root, preset)
    suite = suite or spec["default_suite"]
    cells = [c for c in collect(root, suite) if fingerprints is None or c.fingerprint in fingerprints]
    if not cells:
        raise TableError(f"nothing to tabulate: no evaluations of suite {suite!r} under {root}; run "
                         f"`{Selector.of(spec['rows'][0]['select']).command(suite)}` (or a sweep) first")
    suite_K = main_K(cells)
    task_ids = suite_task_ids(suite, cells)
    own = suite == spec["paper_suite"]
    paper_head = "paper" if own else f"paper ({spec['paper_suite_label']})"
    chosen, notes, missing = [], [], []
    # Where a results root holds several protocols (say a 5-episode quick-start beside a 3-episode
    # reproduction), each row takes its cell from the protocol that fills the most rows; a row only
    # another protocol fills still shows, and the fingerprint check below then refuses or footnotes it.
    sels = [Selector.of(row["select"]) for row in spec["rows"]]
    by_fp: dict[str, list] = {}
    for c in cells:
        by_fp.setdefault(c.fingerprint, []).append(c)
    main_fp = max(by_fp, key=lambda fp: sum(select(by_fp[fp], s, suite_K)[0] is not None for s in sels),
                  default=None)
    if len(by_fp) > 1:
        notes.append(f"rows are taken from protocol {main_fp} where it has them "
                     f"({len(cells) - len(by_fp[main_fp])} evaluations of other protocols are not shown)")
    for sel in sels:
        cell, note = select(by_fp.get(main_fp, []), sel, suite_K)
        if cell is None:
            cell, note = select(cells, sel, suite_K)
        chosen.append(cell)
        if note:
            notes.append(note)
        if cell is None:
            missing.append(sel.command(suite))
    footnote = check_fingerprints([c for c in chosen if c is not None], allow_mismatch)
    # recorded demos (data.demos): the cells were evaluated on the tasks their files cover (eval_tasks)
    covered = {tuple(c.fields.get("eval_tasks") or ()) for c in chosen if c is not None}
    recorded = None
    if len(covered) == 1 and next(iter(covered)):
        recorded = f"{len(next(iter(covered)))} of {len(task_ids)} tasks of {suite}"
        task_ids = tuple(t for t in task_ids if t in set(next(iter(covered))))
    header, lines, csv_header, csv_rows = _KIND_RENDER[spec["kind"]](spec, chosen, task_ids, paper_head)

    title = (f"{spec['paper_ref']} ({spec['paper_suite_label']} in the paper): {spec['title']}; "
             f"ours on {suite}{_suite_version(suite)}")
    out = [f"### {title}", ""]
    out.append("| " + " | ".join(header) + " |")
    out.append("|" + "|".join(["---"] * len(header)) + "|")
    out += ["| " + " | ".join(map(str, r)) + " |" for r in lines]
    out.append("")
    if own:
        out.append(f"Ours and the paper are on the same suite ({suite}).")
    else:
        out.append(f"Ours: {suite} (stand-in for the paper's {spec['paper_suite_label']}); the "
                   f"\"{paper_head}\" column is the paper's number on {spec['paper_suite_label']}, not a result on {suite}.")
    cover = _suite_coverage(suite)
    if recorded:
        out.append(f"Coverage: {recorded}; the recorded demos (data.demos) cover only these, and only these "
                   f"were trained and evaluated.")
    elif len(covered) > 1:
        out.append("Coverage differs between rows: some cells were trained on recorded demos (data.demos) and "
                   "evaluated on the tasks their files cover, others on every task; each row's mean is over its "
                   "own tasks, so the rows do not compare task for task.")
    if cover and not recorded:
        why = ("the other tasks have no scripted demonstrator (recorded demos: data.demos)" if suite.endswith("@covered")
               else "the other tasks are not in this task subset")
        out.append(f"Coverage: {cover}; {why}.")
    out.append(f"Success: mean over the {len(task_ids)} tasks of per-task success (training seeds pooled), ± std "
               f"across tasks; IQM: interquartile mean of the (seed, task) scores; 95 % CI: stratified bootstrap over "
               f"tasks × seeds (seeds resampled within each task, then their episodes); \"partial (n/N)\": n of N "
               f"expected episodes present.")
    pn = power_note([summarise(c, task_ids) for c in chosen if c is not None], len(task_ids))
    if pn:
        out.append(pn)
    if suite_K and any(c is not None and c.K == suite_K for c in chosen) and spec["name"] != "codebook":
        out.append(f"Tokenizer methods at K = {suite_K} where the row does not fix K.")
    for n in ([footnote] if footnote else []) + notes:
        out.append(f"Note: {n}")
    if missing:
        out.append("Missing cells come from: " + "; ".join(f"`{m}`" for m in dict.fromkeys(missing)))
    if spec["kind"] == "per_task" and spec.get("paper_tasks"):
        out += ["", *_paper_task_table(spec, paper_head)]
    md = "\n".join(out) + "\n"
    return md, *_write(root, f"{name}-{suite}", md, csv_header, csv_rows)


def _render_success(spec, chosen, task_ids, paper_head):
    header = spec["label_columns"] + ["success % (mean ± std)", "95 % CI", "IQM [95 % CI]", "seeds × episodes",
                                      paper_head, PARAMS_HEAD]
    lines, rows = [], []
    for row, cell in zip(spec["rows"], chosen):
        s = summarise(cell, task_ids)
        ci = f"[{_pct(s.lo)}, {_pct(s.hi)}]" if s.ok else "–"
        iq = f"{_pct(s.iqm)} [{_pct(s.iqm_lo)}, {_pct(s.iqm_hi)}]" if s.ok else "–"
        design = f"{s.seeds} × {s.have // max(1, s.seeds * len(task_ids))}" if cell else "–"
        if cell and not s.ok:
            design = f"{s.have}/{s.expected} episodes"
        lines.append(row["label"] + [_shown(s), ci, iq, design, _paper(row.get("paper")), _params(cell)])
        rows.append(row["label"] + [s.status, s.seeds, s.have, s.expected, _num(100 * s.mean), _num(100 * s.std),
                                    _num(100 * s.lo), _num(100 * s.hi), _num(100 * s.iqm), _num(100 * s.iqm_lo),
                                    _num(100 * s.iqm_hi), _num(row.get("paper")), _params_num(cell)])
    csv_header = spec["label_columns"] + ["status", "seeds", "episodes", "expected", "success_pct", "std_pct",
                                          "ci_lo_pct", "ci_hi_pct", "iqm_pct", "iqm_lo_pct", "iqm_hi_pct", "paper_pct",
                                          "trainable_params"]
    return header, lines, csv_header, rows


def _render_outcomes(spec, chosen, task_ids, paper_head):
    metrics = spec["metrics"]
    header = list(spec["label_columns"])
    for m in metrics:
        header.append(f"{m['label']} %")
        if any(m["name"] in row.get("paper", {}) for row in spec["rows"]):
            header.append(f"{m['label']}, {paper_head}")
    header += ["episodes", PARAMS_HEAD]
    csv_header = spec["label_columns"] + ["status", "episodes", "expected"]
    for m in metrics:
        csv_header += [f"{m['name']}_pct", f"{m['name']}_std_pct", f"{m['name']}_paper_pct"]
    csv_header.append("trainable_params")
    lines, rows = [], []
    for row, cell in zip(spec["rows"], chosen):
        line, rec = list(row["label"]), list(row["label"])
        summaries = [summarise(cell, task_ids, tuple(m["outcomes"])) for m in metrics]
        rec += [summaries[0].status, summaries[0].have, summaries[0].expected]
        for m, s in zip(metrics, summaries):
            line.append(_shown(s))
            paper = row.get("paper", {}).get(m["name"])
            if any(m["name"] in r.get("paper", {}) for r in spec["rows"]):
                line.append(_paper(paper))
            rec += [_num(100 * s.mean), _num(100 * s.std), _num(paper)]
        line += [f"{summaries[0].have}/{summaries[0].expected}" if cell else "–", _params(cell)]
        lines.append(line)
        rows.append(rec + [_params_num(cell)])
    return header, lines, csv_header, rows


def _render_per_task(spec, chosen, task_ids, paper_head):
    header = spec["label_columns"] + list(task_ids) + ["avg (mean ± std)", "95 % CI", f"avg, {paper_head}", PARAMS_HEAD]
    csv_header = spec["label_columns"] + ["status", "episodes", "expected"] + [f"{t}_pct" for t in task_ids] + \
        ["avg_pct", "std_pct", "ci_lo_pct", "ci_hi_pct", "paper_avg_pct", "trainable_params"]
    lines, rows = [], []
    for row, cell in zip(spec["rows"], chosen):
        s = summarise(cell, task_ids)
        per = []
        for t in task_ids:
            n = sum(r["task"] == t for r in cell.rows) if cell else 0  # over the cell's seeds
            if t not in s.task_rates:
                per.append("missing")
            elif n < cell.expected:
                per.append(f"partial ({n}/{cell.expected})")
            else:
                per.append(_pct(s.task_rates[t]))
        ci = f"[{_pct(s.lo)}, {_pct(s.hi)}]" if s.ok else "–"
        lines.append(row["label"] + per + [_shown(s), ci, _paper(row.get("paper")), _params(cell)])
        rows.append(row["label"] + [s.status, s.have, s.expected]
                    + [_num(100 * s.task_rates[t]) if t in s.task_rates else "" for t in task_ids]
                    + [_num(100 * s.mean), _num(100 * s.std), _num(100 * s.lo), _num(100 * s.hi), _num(row.get("paper")),
                       _params_num(cell)])
    return header, lines, csv_header, rows


def _paper_task_table(spec, paper_head) -> list[str]:
    tasks = spec["paper_tasks"]
    h = spec["label_columns"] + tasks + ["avg"]
    out = [f"{paper_head}, per task ({spec['paper_suite_label']} tasks):", "",
           "| " + " | ".join(h) + " |", "|" + "|".join(["---"] * len(h)) + "|"]
    for row in spec["rows"]:
        per = row.get("paper_tasks") or [None] * len(tasks)
        out.append("| " + " | ".join(row["label"] + [_paper(x) for x in per] + [_paper(row.get("paper"))]) + " |")
    return out


_KIND_RENDER = {"success": _render_success, "outcomes": _render_outcomes, "per_task": _render_per_task}


# ---- latency (Table V) ---------------------------------------------------------------------------------
def read_latency(path: Path) -> dict[str, dict]:
    """{config: {"median_ms", "p10_ms", "p90_ms", "ratio"}} from a ``harness bench latency`` CSV."""
    with Path(path).open(newline="") as f:
        reader = csv.DictReader(f)
        need = {"config", "median_ms", "p10_ms", "p90_ms", "ratio"}
        if not need <= set(reader.fieldnames or ()):
            raise TableError(f"{path}: expected columns {', '.join(sorted(need))}, got {reader.fieldnames}")
        return {r["config"]: {k: float(r[k]) for k in need - {"config"}} for r in reader}


def _render_latency(spec, root: Path, preset: str | None):
    bench = root / "bench"
    if preset:
        files = {preset: bench / f"latency-{preset}.csv"}
    else:
        files = {p.name[len("latency-"):-len(".csv")]: p for p in sorted(bench.glob("latency-*.csv"))}
    data = {p: read_latency(f) for p, f in files.items() if f.exists()}
    if not data:
        raise TableError(f"nothing to tabulate: no latency benchmark under {bench}; run "
                         f"`harness bench latency --preset {preset or 'cpu'}` first")
    paper_head = f"paper ({spec['paper_suite_label']})"
    unguided = next((r["paper"] for r in spec["rows"] if r["config"] == "unguided"), None)
    header = spec["label_columns"] + [f"{paper_head} ms", "paper × unguided"]
    csv_header = spec["label_columns"] + ["config", "paper_ms", "paper_ratio"]
    shown = list(data) or [preset or "cpu"]
    for p in shown:
        header += [f"{p}: median ms [p10, p90]", f"{p}: × unguided"]
        csv_header += [f"{p}_median_ms", f"{p}_p10_ms", f"{p}_p90_ms", f"{p}_ratio"]
    lines, rows = [], []
    for row in spec["rows"]:
        paper = row.get("paper")
        ratio = paper / unguided if paper and unguided else None
        line = row["label"] + [_paper(paper), "–" if ratio is None else f"{ratio:.2f}"]
        rec = row["label"] + [row["config"], _num(paper), _num(ratio)]
        for p in shown:
            r = data.get(p, {}).get(row["config"])
            if r is None:
                line += ["missing", "–"]
                rec += ["", "", "", ""]
            else:
                line += [f"{r['median_ms']:.1f} [{r['p10_ms']:.1f}, {r['p90_ms']:.1f}]", f"{r['ratio']:.2f}"]
                rec += [_num(r["median_ms"]), _num(r["p10_ms"]), _num(r["p90_ms"]), _num(r["ratio"])]
        lines.append(line)
        rows.append(rec)
    out = [f"### {spec['paper_ref']}: {spec['title']}; ours from {', '.join(f'bench/latency-{p}.csv' for p in shown)}", "",
           "| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in lines]
    out += ["", "The paper's ms are on an RTX 5090 (bimanual policy, mean of 50 trials); ours are medians on "
                "this machine at the named preset, so compare the × unguided ratios, not the ms."]
    lacking = [p for p in shown if p not in data or any(r["config"] not in data[p] for r in spec["rows"])]
    for p in lacking:
        out.append(f"Missing cells come from: `harness bench latency --preset {p}` "
                   f"(writes {bench / f'latency-{p}.csv'})")
    md = "\n".join(out) + "\n"
    stem = f"latency-{preset}" if preset else "latency"
    return md, *_write(root, stem, md, csv_header, rows)


def _write(root: Path, stem: str, md: str, csv_header: list, csv_rows: list) -> tuple[Path, Path]:
    import io

    from harness.protocol import store

    out = root / "tables"
    md_path, csv_path = out / f"{stem}.md", out / f"{stem}.csv"
    store.write_text(md_path, md)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(csv_header)
    w.writerows(csv_rows)
    store.write_text(csv_path, buf.getvalue())
    return md_path, csv_path


# ---- CLI -------------------------------------------------------------------------------------------------
def cmd_table(args) -> None:
    """``harness table NAME`` for a paper table (args: name, suite, allow_mismatch, results)."""
    from harness.protocol.store import results_root

    md, md_path, csv_path = render(args.name, results_root(getattr(args, "results", None)),
                                   getattr(args, "suite", None), getattr(args, "allow_mismatch", False),
                                   getattr(args, "preset", None))
    print(md)
    print(f"written: {md_path}, {csv_path}")
