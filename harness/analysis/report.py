"""``harness report``: one static HTML page per results root (``<results>/report/index.html``).

Per suite with evaluations: the per-task table of every cell (with its intervals, outcome breakdown
and power footnote), every paper table that has cells on the suite, every paper figure that can be
drawn, links to the episode videos and rerun recordings the evaluations wrote, and the exact commands
that produced each evaluation (from its manifest). No server and no JavaScript framework: plain HTML
and CSS, images by relative links. One inline script only marks, for automated checks, how many
images failed to load (``<body data-broken-images>``); the page reads the same without it.
"""
from __future__ import annotations

import html
import re
import shlex
import time
from pathlib import Path

CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:80em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.85em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}
th{background:#f3f3f3}h2{border-bottom:2px solid #ddd;margin-top:2em}img{max-width:48em;display:block;margin:1em 0}
.note{color:#555;font-size:0.85em}code{background:#f6f6f6;padding:0 3px}.fp{color:#888;font-size:0.8em}"""

SCRIPT = """<script>window.addEventListener('load',function(){var b=0;document.querySelectorAll('img').forEach(
function(i){if(!i.complete||i.naturalWidth===0){b++;}});document.body.setAttribute('data-broken-images',b);
document.body.setAttribute('data-images',document.querySelectorAll('img').length);});</script>"""


def _inline(text: str) -> str:
    """Markdown inline code spans → <code>, everything else escaped."""
    parts = re.split(r"(`[^`]*`)", text)
    return "".join(f"<code>{html.escape(p[1:-1])}</code>" if p.startswith("`") and p.endswith("`") and len(p) > 1
                   else html.escape(p) for p in parts)


def md_to_html(md: str) -> str:
    """The markdown subset the harness writes (### headings, pipe tables, paragraphs) as HTML."""
    out, table = [], []

    def flush():
        if table:
            rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in table if not re.match(r"^\|[-| ]+\|$", r.strip())]
            out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in rows[0]) + "</tr>"
                       + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
                       + "</table>")
            table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("### "):
            out.append(f"<h3>{_inline(line[4:])}</h3>")
        elif line.strip():
            out.append(f"<p class='note'>{_inline(line)}</p>")
    flush()
    return "\n".join(out)


def _commands(cells) -> list[str]:
    """The command lines (from manifests) that produced the evaluations of ``cells``, deduplicated."""
    import json

    seen = []
    for c in cells:
        for e in c.evals:
            try:
                argv = json.loads((e.eval_dir / "manifest.json").read_text()).get("argv") or []
            except (OSError, ValueError):
                continue
            if argv:
                cmd = "harness " + " ".join(shlex.quote(a) for a in argv[1:]) if argv[0].endswith(("harness", "cli.py")) \
                    else " ".join(shlex.quote(a) for a in argv)
                if cmd not in seen:
                    seen.append(cmd)
    return seen


def build(root: Path) -> Path:
    """Write ``<root>/report/index.html`` (and the tables and figures it shows); returns its path."""
    from harness.analysis import figures, paper_tables
    from harness.analysis.paper_tables import suite_task_ids
    from harness.analysis.tables import TableError, collect, markdown, per_task
    from harness.protocol import store

    root = Path(root)
    out = root / "report"
    suites = sorted(p.name for p in (root / "runs").glob("*") if p.is_dir()) if (root / "runs").exists() else []
    body = [f"<h1>Results: {html.escape(str(root))}</h1>",
            f"<p class='note'>Written {time.strftime('%Y-%m-%d %H:%M:%S')} by <code>harness report</code>; harness "
            f"commit {html.escape(str(store.git_commit()))}. Every number below is computed from the episode rows under "
            f"this root; rerun <code>harness report --results {html.escape(str(root))}</code> to refresh it.</p>"]
    if not suites:
        body.append("<p>No evaluations under this results root yet: run <code>harness reproduce --preset cpu</code>.</p>")
    for suite in suites:
        cells = collect(root, suite)
        if not cells:
            continue
        body.append(f"<h2 id='{html.escape(suite)}'>{html.escape(suite)}</h2>")
        task_ids = suite_task_ids(suite, cells)
        by_fp: dict[str, list] = {}
        for c in cells:
            by_fp.setdefault(c.fingerprint, []).append(c)
        for fp, group in by_fp.items():
            group.sort(key=lambda c: (c.method, c.cfg_weight, c.critic_lambda, c.K))
            table = per_task(group, task_ids)
            body.append(f"<h3>Every cell, per task <span class='fp'>(protocol fingerprint {html.escape(fp)})</span></h3>")
            body.append(md_to_html(markdown(table)))
            cmds = _commands(group)
            if cmds:
                body.append("<p class='note'>Produced by:</p><ul class='note'>"
                            + "".join(f"<li><code>{html.escape(c)}</code></li>" for c in cmds) + "</ul>")
            media = []
            for c in group:
                for e in c.evals:
                    for f in sorted(e.eval_dir.glob("videos/*.mp4")) + sorted(e.eval_dir.glob("recordings/*.rrd")) \
                            + sorted(e.eval_dir.glob("videos/*.png")):
                        media.append(f"<li><a href='{html.escape(str(Path('..') / f.relative_to(root)))}'>"
                                     f"{html.escape(c.label)} seed {e.seed}: {html.escape(f.name)}</a></li>")
            if media:
                body.append("<p class='note'>Videos, contact sheets and rerun recordings:</p><ul>" + "".join(media) + "</ul>")
        fps = set(by_fp)
        for name, _ in paper_tables.list_tables():
            spec = paper_tables.load_spec("tables", name)
            if spec["kind"] == "latency":
                continue
            try:
                md, _, _ = paper_tables.render(name, root, suite=suite, fingerprints=fps, allow_mismatch=True)
            except (TableError, FileNotFoundError, ValueError):
                continue
            body.append(md_to_html(md))
        for name in figures.figure_names():
            try:
                paths = figures.render(name, root, suite=suite, allow_mismatch=True)
            except (TableError, FileNotFoundError, ValueError):
                continue
            png = next(p for p in paths if p.suffix == ".png")
            body.append(f"<h3>Figure: {html.escape(name)}</h3><img src='{html.escape(str(Path('..') / png.relative_to(root)))}' "
                        f"alt='{html.escape(name)} on {html.escape(suite)}'>")
            for p in paths:
                if p.suffix == ".md":
                    body.append(md_to_html(p.read_text()))
    bench = sorted((root / "bench").glob("latency-*.csv")) if (root / "bench").exists() else []
    if bench:
        try:
            md, _, _ = paper_tables.render("latency", root)
            body.append("<h2 id='latency'>Latency</h2>" + md_to_html(md))
        except (TableError, FileNotFoundError):
            pass
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>harness report</title><style>{CSS}</style>"
            f"{SCRIPT}</head><body>" + "\n".join(body) + "</body></html>\n")
    return store.write_text(out / "index.html", page)


def cmd_report(args) -> None:
    from harness.protocol.store import results_root

    print(f"written: {build(results_root(args.results))}")


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="a static HTML page of every table, figure and recording under a results root")
    p.add_argument("--results", help="results root")
    p.set_defaults(fn=cmd_report, writes=True)
