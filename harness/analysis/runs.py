"""``harness runs``: what a results root holds, so a user can find and clean up runs without reading
directory names. Tokenizers, trainings (with their critics) and evaluations, each with its key,
protocol version, status and size on disk:

* ``done``: the stage's completion marker exists (``report.json``, ``summary.json``, ``DONE``);
* ``partial``: started but unfinished (a rerun of the same command resumes it);
* ``stale``: made under another protocol version, or an evaluation of a suite whose version changed
  since; no current command reads it, and ``--prune-stale`` deletes it.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from harness.protocol.config import PROTOCOL_VERSION


@dataclass
class Item:
    kind: str  # tokenizer | training | critic | evaluation
    suite: str
    path: Path
    key: str
    what: str  # a short description (method, settings)
    status: str  # done | partial | stale
    bytes: int


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else 0


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _suite_version(suite: str) -> str | None:
    from harness.protocol.registry import SUITES

    try:
        base = suite.partition("@")[0]  # a task subset has its suite's version
        return SUITES.load(base).version if base in SUITES else None
    except ImportError:
        return None


def scan(root: Path, suite: str | None = None) -> list[Item]:
    root = Path(root)
    items: list[Item] = []
    versions: dict[str, str | None] = {}
    for tok in sorted(root.glob("tokenizers/*/*/")):
        s = tok.parent.name
        if suite and s != suite:
            continue
        pre = _json(tok / "config.json")
        stale = pre.get("protocol") != PROTOCOL_VERSION
        status = "stale" if stale else ("done" if (tok / "report.json").exists() else "partial")
        t = pre.get("tokenizer", {})
        items.append(Item("tokenizer", s, tok, tok.name, f"K={t.get('codebook_size')} seed={t.get('seed')}", status,
                          _size(tok)))
    for run in sorted(root.glob("runs/*/*/*/")):
        s, method = run.parents[1].name, run.parent.name
        if suite and s != suite:
            continue
        pre = _json(run / "config.json")
        stale = pre.get("protocol") != PROTOCOL_VERSION
        tr = pre.get("train", {})
        status = "stale" if stale else ("done" if (run / "summary.json").exists() else "partial")
        own = sum(p.stat().st_size for p in run.iterdir() if p.is_file()) + _size(run / "ckpt")
        items.append(Item("training", s, run, run.name, f"{method} seed={tr.get('seed')} steps={tr.get('steps')}",
                          status, own))
        for crit in sorted(run.glob("critics/*/")):
            cpre = _json(crit / "config.json")
            cstatus = "stale" if stale else ("done" if (crit / "summary.json").exists() else "partial")
            items.append(Item("critic", s, crit, crit.name, f"{method} critic {cpre.get('critic', {}).get('steps')} steps",
                              cstatus, _size(crit)))
        if s not in versions:
            versions[s] = _suite_version(s)
        for ev in sorted(run.glob("eval/*/")):
            meta = _json(ev / "eval.json")
            e = meta.get("eval", {})
            stale_ev = stale or meta.get("protocol") != PROTOCOL_VERSION or (
                versions[s] is not None and meta.get("suite_version") not in (None, versions[s]))
            rows = max(0, len((ev / "episodes.csv").read_text().splitlines()) - 1) if (ev / "episodes.csv").exists() else 0
            status = "stale" if stale_ev else ("done" if (ev / "DONE").exists() else "partial")
            what = f"{method} seed={tr.get('seed')} w={e.get('cfg_weight')} λ={e.get('critic_lambda')} ({rows} episodes)"
            items.append(Item("evaluation", s, ev, ev.name, what, status, _size(ev)))
    return items


def human(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GB"


def cmd_runs(args) -> None:
    from harness.protocol.store import results_root

    root = results_root(args.results)
    items = scan(root, args.suite)
    if not items:
        print(f"nothing under {root}" + (f" for suite {args.suite}" if args.suite else ""))
        return
    if args.status:
        items = [i for i in items if i.status == args.status]
    print("| kind | suite | key | what | status | size |\n|---|---|---|---|---|---|")
    for i in items:
        print(f"| {i.kind} | {i.suite} | {i.key} | {i.what} | {i.status} | {human(i.bytes)} |")
    total = sum(i.bytes for i in items)
    counts = {s: sum(i.status == s for i in items) for s in ("done", "partial", "stale")}
    print(f"\n{len(items)} items, {human(total)}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
    if args.prune_stale:
        stale = [i for i in items if i.status == "stale"]
        # a stale training takes its critics and evaluations with it; remove the outermost folders only
        outer = [i for i in stale if not any(o is not i and o.path in i.path.parents for o in stale)]
        for i in outer:
            shutil.rmtree(i.path, ignore_errors=True)
        print(f"pruned {len(outer)} stale folder(s), {human(sum(i.bytes for i in outer))}")


def add_parser(sub) -> None:
    p = sub.add_parser("runs", help="list the tokenizers, trainings, critics and evaluations of a results root")
    p.add_argument("--suite", help="only this suite")
    p.add_argument("--status", choices=["done", "partial", "stale"], help="only items with this status")
    p.add_argument("--prune-stale", action="store_true", help="delete the stale items (other protocol / suite version)")
    p.add_argument("--results", help="results root")
    p.set_defaults(fn=cmd_runs)
