"""Tables computed only from episode rows (DESIGN.md §7): per task, then mean ± std across tasks and a
95 % interval; missing or partial cells show as such, never averaged away.

A *cell* is one evaluation (one eval directory): a method at one (w, lambda, K) on one suite. Cells
are put side by side only when their protocol fingerprints agree (DESIGN.md §5).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

from harness import store
from harness.evaluator import read_rows
from harness.stats import bootstrap_mean, mean_std, wilson
from suites.base import OUTCOMES


class TableError(ValueError):
    pass


@dataclass
class Cell:
    method: str
    cfg_weight: float
    critic_lambda: float
    K: str
    rows: list[dict]
    fingerprint: str
    fields: dict
    complete: bool
    expected: int  # episodes per task the evaluation asked for
    eval_dir: Path = field(default=None)

    @property
    def label(self) -> str:
        parts = [self.method]
        if self.method in ("vqactflow", "discrete_policy", "cfm"):
            parts.append(f"w={self.cfg_weight:g}")
        if self.critic_lambda:
            parts.append(f"λ={self.critic_lambda:g}")
        return " ".join(parts)

    def task_success(self, task: str) -> tuple[int, int]:
        rs = [r for r in self.rows if r["task"] == task]
        return sum(int(r["success"]) for r in rs), len(rs)


def collect(root: Path, suite: str, methods: list[str] | None = None) -> list[Cell]:
    """Every evaluation of ``suite`` under ``root`` (optionally only some methods)."""
    cells = []
    for ev in sorted((root / "runs" / suite).glob("*/*/eval/*/eval.json")):
        folder = ev.parent
        meta = store.read_json(ev)
        rows = read_rows(folder / "episodes.csv")
        method = folder.parents[2].name
        if methods and method not in methods:
            continue
        e = meta["eval"]
        cells.append(Cell(
            method=method, cfg_weight=float(e["cfg_weight"]), critic_lambda=float(e["critic_lambda"]),
            K=rows[0]["K"] if rows else "", rows=rows, fingerprint=meta["fingerprint"],
            fields=meta["fingerprint_fields"], complete=(folder / "DONE").exists(), expected=int(e["episodes"]),
            eval_dir=folder,
        ))
    return cells


def check_fingerprints(cells: list[Cell], allow_mismatch: bool) -> str | None:
    """Raise TableError if cells were not run under one protocol; with ``allow_mismatch`` return a footnote."""
    prints = {c.fingerprint for c in cells}
    if len(prints) <= 1:
        return None
    ref = cells[0].fields
    diff = sorted({k for c in cells for k in set(ref) | set(c.fields) if c.fields.get(k) != ref.get(k)})
    detail = "; ".join(f"{k}: " + ", ".join(sorted({str(c.fields.get(k)) for c in cells})) for k in diff)
    if not allow_mismatch:
        raise TableError(
            f"cells were run under different protocols ({detail}); rerun them matched, "
            f"or pass --allow-mismatch to tabulate anyway with a footnote"
        )
    return f"Protocol mismatch allowed (--allow-mismatch): the cells differ in {detail}."


def pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f}"


def per_task(cells: list[Cell], task_ids: tuple[str, ...], footnote: str | None = None) -> dict:
    """Rows = tasks + summary rows, columns = cells. Returns {"header", "rows", "notes"}."""
    header = ["task"] + [c.label + ("" if c.complete else " (partial)") for c in cells]
    rows = []
    rates: dict[int, list[float]] = {i: [] for i in range(len(cells))}
    for task in task_ids:
        line = [task]
        for i, c in enumerate(cells):
            s, n = c.task_success(task)
            if n == 0:
                line.append("missing")
                continue
            rates[i].append(s / n)
            line.append(f"{pct(s / n)}" + ("" if n == c.expected else f" ({n}/{c.expected} ep)"))
        rows.append(line)
    ms = ["mean ± std (tasks)"]
    boot = ["95% bootstrap (tasks)"]
    wil = ["95% Wilson (episodes)"]
    for i, c in enumerate(cells):
        complete_tasks = len(rates[i]) == len(task_ids)
        m, sd = mean_std(rates[i])
        ms.append(f"{pct(m)} ± {pct(sd)}" + ("" if complete_tasks else " (missing tasks)"))
        lo, hi = bootstrap_mean(rates[i])
        boot.append(f"[{pct(lo)}, {pct(hi)}]")
        s = sum(int(r["success"]) for r in c.rows)
        lo, hi = wilson(s, len(c.rows))
        wil.append(f"[{pct(lo)}, {pct(hi)}] n={len(c.rows)}")
    rows += [ms, boot, wil]
    for outcome in OUTCOMES:
        counts = [sum(r["outcome"] == outcome for r in c.rows) for c in cells]
        if any(counts):
            rows.append([f"outcome: {outcome} %"] + [pct(k / max(1, len(c.rows))) for k, c in zip(counts, cells)])
    notes = [footnote] if footnote else []
    return {"header": header, "rows": rows, "notes": notes}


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
    out = root / "tables"
    out.mkdir(parents=True, exist_ok=True)
    md, cs = out / f"{name}.md", out / f"{name}.csv"
    md.write_text(markdown(table, title))
    with cs.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(table["header"])
        w.writerows(table["rows"])
    return md, cs


def summary_table(cells: list[Cell], labels: list[str] | None = None) -> dict:
    """One row per cell: success mean ± std across tasks, Wilson 95 % over episodes, episodes, status."""
    header = ["cell", "success % (mean ± std over tasks)", "95% Wilson", "episodes", "status"]
    rows = []
    for i, c in enumerate(cells):
        tasks = sorted({r["task"] for r in c.rows})
        rates = [c.task_success(t)[0] / c.task_success(t)[1] for t in tasks]
        m, sd = mean_std(rates)
        s = sum(int(r["success"]) for r in c.rows)
        lo, hi = wilson(s, len(c.rows))
        rows.append([labels[i] if labels else c.label, f"{pct(m)} ± {pct(sd)}", f"[{pct(lo)}, {pct(hi)}]",
                     str(len(c.rows)), "done" if c.complete else "partial"])
    return {"header": header, "rows": rows, "notes": []}
