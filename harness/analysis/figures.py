"""The paper's figures from episode rows (matplotlib Agg; png + pdf under ``<results>/figures/``).

    cfg-sweep  Fig. 2  success vs CFG weight w per method, mean over tasks, ±1 std band across tasks
    radar      Fig. 3  per-task success at three w (default: lowest, nearest the middle, highest evaluated)
    outcomes   Fig. 6  stacked bars per method setting: success / missed grasp (+ failed) / wrong task
    jerk       Fig. 9  per-episode peak jerk per method (unguided cells), box plot with the episodes, log y

Each figure's spec is ``harness/specs/figures/<name>.toml`` (title, the paper's suite and its label,
the default stand-in suite, methods, and the command that produces the data). Cells are chosen as
in ``harness.analysis.paper_tables`` (w = 1 and lambda = 0 unless the figure varies them; the suite's main K),
and must share one protocol fingerprint unless ``allow_mismatch``, which prints the footnote on the
figure. An evaluation that is unfinished is drawn but marked (hollow markers, hatched bars,
"(partial n/N)" labels). Every figure is titled with the suite it shows and, on a stand-in suite,
says which of the paper's suites it stands in for. Files: ``<name>-<suite>.png`` and ``.pdf``.
"""
from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

# harness.analysis.paper_tables / harness.analysis.tables are imported inside the functions: they pull in the evaluator
# (torch), and `add_parser` runs at every CLI start.
from harness.protocol.registry import (
    METHODS,  # light: listing the registry imports no method
)

_TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#8c564b", "#9467bd", "#d62728", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
def label(method: str) -> str:
    """A method's display name, from the registry (plugins: their class's ``label``)."""
    return METHODS.entry(method).display if method in METHODS else method


def color(method: str, default: str = "k") -> str:
    """A fixed colour per method, by its position in the registry."""
    names = METHODS.names()
    return _TAB10[names.index(method) % len(_TAB10)] if method in names else default


def _order(method: str):
    names = METHODS.names()
    return (names.index(method) if method in names else len(names), method)


def figure_names() -> list[str]:
    folder = resources.files("harness.specs").joinpath("figures")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def list_figures() -> list[tuple[str, str]]:
    """(name, title) of every paper figure spec."""
    from harness.analysis.paper_tables import load_spec

    return [(n, f"{s['paper_ref']}: {s['title']}") for n in figure_names() for s in [load_spec("figures", n)]]


def render(name: str, root: Path, suite: str | None = None, allow_mismatch: bool = False,
           fingerprints: set[str] | None = None) -> list[Path]:
    """Draw paper figure ``name`` from the evaluations under results root ``root``; returns [png, pdf].

    An unknown name is a one-line ``TableError`` (a ValueError) listing the figures; missing data is a
    one-line ``FileNotFoundError`` naming the command that produces it."""
    from harness.analysis.paper_tables import load_spec, main_K, suite_task_ids
    from harness.analysis.tables import collect

    spec = load_spec("figures", name)
    suite = suite or spec["default_suite"]
    root = Path(root)
    cells = [c for c in collect(root, suite) if fingerprints is None or c.fingerprint in fingerprints]
    if not cells:
        raise FileNotFoundError(f"no evaluations of suite {suite!r} under {root}: run "
                                f"`{spec['command'].format(suite=suite)}` first")
    key = _inputs_key(name, spec, suite, cells, allow_mismatch)
    cached = _cached(root, name, suite, key)
    if cached is not None:
        return cached
    ctx = _Context(spec, suite, root, cells, suite_task_ids(suite, cells), main_K(cells), allow_mismatch)
    fig = _DRAW[name](ctx)
    paths = ctx.save(fig, name)
    from harness.protocol import store

    store.write_text(_key_path(root, name, suite), key + "\n")  # written last: the figure files are complete
    return paths


def _key_path(root: Path, name: str, suite: str) -> Path:
    return Path(root) / "figures" / f"{name}-{suite}.key"


def _inputs_key(name: str, spec: dict, suite: str, cells, allow_mismatch: bool) -> str:
    """What a figure is drawn from: its spec, this module's code, and every evaluation it reads (folder,
    size and modification time of its ``episodes.csv``). The same key means the same picture."""
    import hashlib

    from harness.protocol import store

    evals = []
    for c in cells:
        for e in c.evals:
            st = (Path(e.eval_dir) / "episodes.csv").stat()
            evals.append([str(e.eval_dir), st.st_size, st.st_mtime_ns])
    code = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    return store.key_of({"figure": name, "spec": spec, "suite": suite, "allow_mismatch": allow_mismatch,
                         "code": code, "evals": sorted(evals)})


def _cached(root: Path, name: str, suite: str, key: str) -> list[Path] | None:
    """The figure's files when they were drawn from the same inputs (a reproduce rerun draws nothing)."""
    out = Path(root) / "figures"
    marker = _key_path(root, name, suite)
    paths = [out / f"{name}-{suite}.png", out / f"{name}-{suite}.pdf"]
    if not (marker.exists() and all(p.exists() for p in paths)) or marker.read_text().strip() != key:
        return None
    md = out / f"{name}-{suite}.md"
    return paths + ([md] if md.exists() else [])


class _Context:
    def __init__(self, spec, suite, root, cells, task_ids, suite_K, allow_mismatch):
        self.spec, self.suite, self.root, self.cells = spec, suite, root, cells
        self.task_ids, self.suite_K, self.allow_mismatch = task_ids, suite_K, allow_mismatch
        self.notes: list[str] = []
        self.summary: list[str] = []  # the numbers a figure shows, as text (printed, and saved beside it)

    @property
    def own(self) -> bool:
        return self.suite == self.spec["paper_suite"]

    def missing(self, what: str) -> FileNotFoundError:
        return FileNotFoundError(f"{what} on suite {self.suite!r} under {self.root}: run "
                                 f"`{self.spec['command'].format(suite=self.suite)}` first")

    def methods(self) -> list[str]:
        present = sorted({c.method for c in self.cells}, key=_order)
        return [m for m in (self.spec.get("methods") or present) if m in present]

    def pick(self, method: str, w: float = 1.0, lam: float = 0.0):
        from harness.analysis.paper_tables import Selector, select

        cell, note = select(self.cells, Selector(method, w, lam), self.suite_K)
        if note:
            self.notes.append(note)
        return cell

    def weights(self, method: str, lam: float = 0.0) -> list[float]:
        return sorted({c.cfg_weight for c in self.cells if c.method == method and math.isclose(c.critic_lambda, lam)})

    def check(self, cells: list) -> None:
        from harness.analysis.tables import check_fingerprints

        note = check_fingerprints(cells, self.allow_mismatch)
        if note:
            self.notes.append(note)

    def title(self, ax_or_fig) -> None:
        where = (f"{self.suite}" if self.own else
                 f"ours on {self.suite} (CPU stand-in for the paper's {self.spec['paper_suite_label']})")
        ax_or_fig.suptitle(f"{self.spec['paper_ref']}: {self.spec['title']}\n{where}", fontsize=10)

    def save(self, fig, name: str) -> list[Path]:
        if self.notes:  # below the axes, in a strip the layout keeps free
            import textwrap

            w_in, h_in = fig.get_size_inches()
            lines = [ln for n in dict.fromkeys(self.notes) for ln in textwrap.wrap(n, int(w_in * 21))]
            strip = min(0.4, (len(lines) * 6 * 1.35 / 72 + 0.05) / h_in)
            fig.get_layout_engine().set(rect=(0, strip, 1, 1 - strip))
            fig.text(0.01, 0.005, "\n".join(lines), fontsize=6, va="bottom", ha="left")
        from harness.protocol import store

        out = self.root / "figures"
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{name}-{self.suite}.png", out / f"{name}-{self.suite}.pdf"]
        for p in paths:
            store.atomic_write(p, lambda tmp, p=p: fig.savefig(tmp, dpi=150, format=p.suffix[1:]))
        if self.summary:
            paths.append(store.write_text(out / f"{name}-{self.suite}.md", "\n".join(self.summary) + "\n"))
        return paths


def _figure(w: float, h: float, polar: bool = False):
    from matplotlib.figure import (
        Figure,  # Agg through Figure.savefig; no pyplot global state
    )

    fig = Figure(figsize=(w, h), layout="constrained")
    return fig, fig.add_subplot(projection="polar" if polar else None)


def _rates(cell, task_ids, outcomes=("success",)) -> tuple[dict, bool, str]:
    """Per-task rates of ``outcomes`` over the episodes present, whether complete, and a partial tag."""
    from harness.analysis.tables import summarise

    s = summarise(cell, task_ids, tuple(outcomes))
    if s.ok:
        return s.task_rates, True, ""
    return s.task_rates, False, f" (partial {s.have}/{s.expected})"


# ---- Fig. 2 ------------------------------------------------------------------------------------------
def _cfg_sweep(ctx: _Context):
    import numpy as np

    fig, ax = _figure(6.0, 4.2)
    drawn = []
    for m in ctx.methods():
        cells = [c for c in (ctx.pick(m, w) for w in ctx.weights(m)) if c is not None]
        if not cells:
            continue
        drawn += cells
        xs, mean, std, hollow = [], [], [], []
        for c in cells:
            rates, ok, _ = _rates(c, ctx.task_ids)
            if not rates:
                continue
            v = np.array([rates[t] for t in ctx.task_ids if t in rates]) * 100
            xs.append(c.cfg_weight), mean.append(v.mean()), std.append(v.std()), hollow.append(not ok)
        xs, mean, std = map(np.asarray, (xs, mean, std))
        line, = ax.plot(xs, mean, "-o", color=color(m, None), label=label(m))
        ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.18, linewidth=0)
        for x, y, h in zip(xs, mean, hollow):
            if h:
                ax.plot([x], [y], "o", mfc="white", mec=line.get_color(), zorder=3)
        if any(hollow):
            ctx.notes.append(f"{label(m)}: hollow markers are unfinished evaluations (means of the episodes present)")
    if not drawn:
        raise ctx.missing(f"no evaluations of {', '.join(ctx.spec['methods'])} at lambda = 0")
    ctx.check(drawn)
    paper_label = "paper" if ctx.own else f"paper ({ctx.spec['paper_suite_label']})"
    shown = {c.method for c in drawn}
    pts = [p for p in ctx.spec.get("paper_points", []) if p["method"] in shown]
    for i, p in enumerate(pts):
        ax.plot([p["cfg_weight"]], [p["success"]], marker="x", ls="none", color=color(p["method"]),
                alpha=0.7, label=f"{paper_label}, published points" if i == 0 else None)
    ax.set_xlabel("CFG weight w")
    ax.set_ylabel("success (%), mean over tasks ± 1 std")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ctx.title(fig)
    return fig


# ---- Fig. 3 ------------------------------------------------------------------------------------------
RADAR_LABEL_WIDTH = 20  # characters per line of a task's label round the radar


def task_label(task_id: str, width: int = RADAR_LABEL_WIDTH) -> str:
    """A task id as words wrapped to ``width`` characters a line: libero-goal's ids run to 44 characters
    ("open_the_top_drawer_and_put_the_bowl_inside") and, on one line, overprint their neighbours."""
    import textwrap

    return "\n".join(textwrap.wrap(task_id.replace("_", " "), width)) or task_id


def _radar(ctx: _Context):
    import numpy as np

    m = (ctx.spec.get("methods") or ["vqactflow"])[0]
    ws = ctx.spec.get("cfg_weights") or ctx.weights(m)
    if not ws:
        raise ctx.missing(f"no evaluations of {m} at lambda = 0")
    if not ctx.spec.get("cfg_weights"):
        mid = min(ws, key=lambda w: (abs(w - (ws[0] + ws[-1]) / 2), w))  # w = 4 for 1..8 (the paper's three)
        ws = sorted({ws[0], mid, ws[-1]})
    fig, ax = _figure(6.0, 6.0, polar=True)
    tasks = list(ctx.task_ids)
    angles = np.linspace(0, 2 * np.pi, len(tasks), endpoint=False)
    drawn = []
    for w in ws:
        c = ctx.pick(m, float(w))
        if c is None:
            raise ctx.missing(f"no evaluation of {m} at w = {w:g}")
        drawn.append(c)
        rates, ok, tag = _rates(c, ctx.task_ids)
        v = np.array([100 * rates.get(t, float("nan")) for t in tasks])
        a, v = np.append(angles, angles[0]), np.append(v, v[0])
        line, = ax.plot(a, v, marker="o", ms=3, ls="-" if ok else "--", label=f"{label(m)} w={w:g}{tag}")
        ax.fill(a, np.nan_to_num(v), alpha=0.1, color=line.get_color())
    ctx.check(drawn)
    ax.set_xticks(angles)
    ax.set_xticklabels([task_label(t) for t in tasks], fontsize=7)
    ax.tick_params(axis="x", pad=9)  # the wrapped labels clear the outer circle
    ax.set_ylim(0, 100)
    ax.set_yticks([25, 50, 75, 100])
    ax.tick_params(axis="y", labelsize=6)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)  # below: clear of the labels
    ctx.title(fig)
    return fig


# ---- Fig. 6 ------------------------------------------------------------------------------------------
def _outcomes(ctx: _Context):
    import numpy as np

    cells = [c for c in ctx.cells if c.method in ctx.methods() and c.rows]
    # one bar per (method, w, lambda) setting, the chosen cell of each
    settings = sorted({(c.method, c.cfg_weight, c.critic_lambda) for c in cells},
                      key=lambda s: (ctx.methods().index(s[0]), s[1], s[2]))
    chosen = [c for c in (ctx.pick(*s) for s in settings) if c is not None]
    if not chosen:
        raise ctx.missing("no evaluations")
    ctx.check(chosen)
    fig, ax = _figure(max(5.0, 0.45 * len(chosen) + 2.5), 4.5)
    x = np.arange(len(chosen))
    bottom = np.zeros(len(chosen))
    partial = []
    for cat in ctx.spec["categories"]:
        vals = []
        for c in chosen:
            rates, ok, _ = _rates(c, ctx.task_ids, cat["outcomes"])
            vals.append(100 * float(np.mean(list(rates.values()))) if rates else 0.0)
        ax.bar(x, vals, bottom=bottom, color=cat["color"], label=cat["label"], width=0.75)
        bottom += np.array(vals)
    labels = []
    for i, c in enumerate(chosen):
        _, ok, tag = _rates(c, ctx.task_ids)
        labels.append(c.label.replace(c.method, label(c.method), 1) + tag)
        if not ok:
            partial.append(i)
            ax.bar([i], [bottom[i]], fill=False, hatch="//", edgecolor="k", width=0.75)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("episodes (%)  [mean over tasks]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    if partial:
        ctx.notes.append("hatched: unfinished evaluations (rates over the episodes present)")
    ctx.title(fig)
    return fig


# ---- Fig. 9 ------------------------------------------------------------------------------------------
def _jerk(ctx: _Context):
    import numpy as np

    data, names, drawn = [], [], []
    for m in ctx.methods():
        c = ctx.pick(m)
        if c is None:
            continue
        v = np.array([float(r["peak_jerk"]) for r in c.rows if r.get("peak_jerk", "") not in ("", "nan")])
        v = v[np.isfinite(v) & (v > 0)]
        if len(v) == 0:
            continue
        _, ok, tag = _rates(c, ctx.task_ids)
        data.append(v), names.append(f"{label(m)}{tag}\n(n={len(v)})"), drawn.append(c)
        ctx.summary.append(f"{label(m)}: peak jerk per episode median {np.median(v):.3g}, p90 "
                           f"{np.percentile(v, 90):.3g}, max {v.max():.3g} (n = {len(v)} episodes)")
    if not data:
        raise ctx.missing("no unguided (w = 1, lambda = 0) evaluations with peak-jerk values")
    ctx.check(drawn)
    fig, ax = _figure(max(7.0, 1.2 * len(data) + 2), 4.5)  # wide enough for the two-line title
    ax.boxplot(data, showfliers=False, widths=0.5)
    ax.set_xticks(np.arange(1, len(data) + 1), names, fontsize=8)
    rng = np.random.default_rng(0)
    for i, (v, c) in enumerate(zip(data, drawn), start=1):
        ax.scatter(i + rng.uniform(-0.15, 0.15, len(v)), v, s=6, alpha=0.5, color=color(c.method))
    ax.set_yscale("log")
    # suites record joint positions where they have them (Metaworld: the 7 arm joints, rad), else the
    # end effector (m); the metric is the norm of the third finite difference at the control rate
    ax.set_ylabel("peak jerk per episode (rad/s³ for joints, m/s³ for the end effector; log)")
    ax.grid(alpha=0.3, axis="y", which="both")
    ctx.title(fig)
    return fig


_DRAW = {"cfg-sweep": _cfg_sweep, "radar": _radar, "outcomes": _outcomes, "jerk": _jerk}


# ---- CLI -------------------------------------------------------------------------------------------------
def add_parser(subparsers):
    """Add ``harness figure NAME [--suite S] [--results R] [--allow-mismatch]``."""
    p = subparsers.add_parser("figure", help="draw a paper figure (png + pdf) from episode rows",
                              description="Figures: " + ", ".join(figure_names()))
    p.add_argument("name", nargs="?", help="figure name (omit to list them)")
    p.add_argument("--suite", help="suite to draw (default: the figure's CPU stand-in suite)")
    p.add_argument("--results", help="results root (default ./results or $HARNESS_RESULTS)")
    p.add_argument("--allow-mismatch", action="store_true", help="draw cells of different protocols, footnoted")
    p.set_defaults(fn=cmd_figure, writes=True)
    return p


def cmd_figure(args) -> None:
    from harness.protocol.store import results_root

    if not args.name:
        for n, t in list_figures():
            print(f"{n:12s} {t}")
        return
    paths = render(args.name, results_root(args.results), args.suite, getattr(args, "allow_mismatch", False))
    for p in paths:
        if p.suffix == ".md":
            print(p.read_text(), end="")
    print("written: " + ", ".join(map(str, paths)))
