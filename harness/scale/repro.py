"""``harness repro``: the reproducibility check (``.ci/repro``).

It runs the fixed plan ``harness/specs/reproduce/repro-ci.toml`` in a results root of its own and
compares every episode row it produced, the timing columns aside, with the reference rows committed
under ``reference/repro/<cpu family>/<suite>.csv``. Any difference fails with a readable diff: which
evaluation, task and episode, which column, the reference value and the value now. ``--update``
rewrites this CPU family's reference files instead (commit them with the reason in the message).

Bit-identity only holds within one software and kernel stack, so every reference row also records
the torch, numpy, mujoco and metaworld versions and the CPU kernel path (``cpu_kernels``); when they
differ from this machine's the diff says so first. ``.ci/repro`` pins the kernel path to AVX2
(ATEN_CPU_CAPABILITY, MKL_CBWR, ONEDNN_MAX_CPU_ISA) so that the reference does not depend on whether
the CI machine has AVX-512. Those pins give the same bits across Intel CPUs only (MKL's reproducibility
mode is documented for Intel processors; on others it falls back to its automatic branch), so there is
one reference per CPU family (``intel``, ``amd``), chosen from /proc/cpuinfo's vendor_id. Measured
2026-12-17: an AMD EPYC CI machine and another AMD EPYC machine both differed from the Intel reference
in all 184 rows, and the 40 differences CI's log prints were identical on both (docs/reliability.md).
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from harness.stages.evaluator import COLUMNS, TIMING_COLUMNS, read_rows

VERSION_COLUMNS = ("torch", "numpy", "mujoco", "metaworld", "cpu_kernels")
ROW_COLUMNS = [c for c in COLUMNS if c not in TIMING_COLUMNS and c != "instruction"] + list(VERSION_COLUMNS)
KEY = ("suite", "method", "cfg_weight", "critic_lambda", "K", "train_seed", "task", "episode")
PLAN = "repro-ci"


class ReproMismatch(AssertionError):
    """The rows differ from the reference: the message is the diff."""


def stack() -> dict:
    """The versions and kernel path that bit-identity depends on."""
    import torch

    from harness.protocol.store import _version

    kernels = torch.backends.cpu.get_cpu_capability()
    pins = ",".join(f"{k}={os.environ[k]}" for k in ("MKL_CBWR", "ONEDNN_MAX_CPU_ISA") if os.environ.get(k))
    return {"torch": torch.__version__, "numpy": _version("numpy"), "mujoco": _version("mujoco") or "",
            "metaworld": _version("metaworld") or "", "cpu_kernels": kernels + (f" ({pins})" if pins else "")}


def cpu_vendor() -> str:
    """The CPU vendor (``vendor_id`` of /proc/cpuinfo: GenuineIntel, AuthenticAMD, ...; "" if unknown)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("vendor_id"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


FAMILIES = {"GenuineIntel": "intel", "AuthenticAMD": "amd"}


def cpu_family(vendor: str) -> str:
    """The reference folder's name for a CPU vendor: intel, amd, else the vendor id in lower case."""
    return FAMILIES.get(vendor, vendor.lower() or "unknown")


def reference_folder(root: Path, family: str) -> Path:
    """The folder of reference CSVs to compare with: ``root`` itself when it holds CSVs (a folder given
    on purpose), else ``root/<family>``."""
    root = Path(root)
    return root if any(root.glob("*.csv")) else root / family


def missing_reference(folder: Path, family: str, root: Path) -> str:
    """The one-line error when this CPU family has no reference yet."""
    others = sorted(p.name for p in Path(root).iterdir() if p.is_dir()) if Path(root).is_dir() else []
    return (f"no reference rows for {family} CPUs in {folder} (there are for: {', '.join(others) or 'none'}); "
            f"bit-identity holds within one CPU family (docs/reliability.md), so make this family's "
            f"reference on such a machine at a commit whose rows are trusted: `.ci/repro --update`, then commit it")


def success_summary(rows: dict[str, list[dict]], root: Path, family: str) -> list[str]:
    """Per suite, the successes here next to those in the other families' references: the rows differ
    in their bits across families, and this says by how much the outcomes do."""
    out = []
    for other in sorted(p for p in Path(root).iterdir() if p.is_dir() and p.name != family) if Path(root).is_dir() else []:
        stale, _ = read_pending(other)  # rows awaiting regeneration there are not compared with
        for suite, rs in sorted(rows.items()):
            ref = other / f"{suite}.csv"
            if not ref.exists():
                continue
            with ref.open(newline="") as f:
                theirs = [r.get("success") == "1" for r in csv.DictReader(f) if (suite, r.get("method")) not in stale]
            rs = [r for r in rs if (suite, r.get("method")) not in stale]
            if not theirs or not rs:
                continue
            mine = sum(r.get("success") == "1" for r in rs)
            out.append(f"{suite}: {mine}/{len(rs)} successes here, {sum(theirs)}/{len(theirs)} in the {other.name} reference")
    return out


def run(root: Path, jobs: int | None = None, progress: bool = False, plan_name: str = PLAN) -> dict[str, list[dict]]:
    """Run the repro plan (``plan_name``: a shipped plan or a TOML file) under ``root``; returns {suite: rows}
    (reference columns, sorted)."""
    from harness.scale.plans import load_plan, plan_cells
    from harness.scale.sweeps import run_configs

    plan = load_plan(plan_name)
    planned = plan_cells(plan, plan["suite"])
    results = run_configs([pc.cell for pc in planned], [pc.cfg for pc in planned], root,
                          jobs=jobs or plan.get("jobs", 1), progress=progress)
    extra = stack()
    out: dict[str, list[dict]] = {}
    for _, ev in results:
        for r in read_rows(ev / "episodes.csv"):
            out.setdefault(r["suite"], []).append({c: r.get(c, "") for c in ROW_COLUMNS} | extra)
    for rows in out.values():
        rows.sort(key=lambda r: tuple(r[k] for k in KEY))
    return out


def _text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=ROW_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_reference(rows: dict[str, list[dict]], folder: Path) -> list[Path]:
    from harness.protocol import store

    folder = Path(folder)
    paths = []
    for suite, rs in sorted(rows.items()):
        paths.append(store.write_text(folder / f"{suite}.csv", _text(rs)))
    return paths


PENDING = "PENDING"  # in a family's folder: the (suite, method) rows awaiting regeneration on that family


def read_pending(folder: Path) -> tuple[set[tuple[str, str]], str]:
    """The (suite, method) pairs of ``folder/PENDING`` whose reference rows are out of date and are
    not compared, and the file's comment lines (why, and how to regenerate them). A change that alters
    results can be made on a machine of one CPU family only; the other family's rows of the methods it
    changed are listed here until someone runs ``.ci/repro --update`` on a machine of that family.
    The rest of that family's rows are still compared."""
    path = Path(folder) / PENDING
    if not path.exists():
        return set(), ""
    pairs, why = set(), []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            why.append(line.lstrip("# "))
            continue
        parts = line.split()
        if len(parts) != 2:
            raise SystemExit(f"harness repro: {path}:{n}: expected '<suite> <method>', got {line!r}")
        pairs.add((parts[0], parts[1]))
    return pairs, " ".join(why)


def diff(rows: dict[str, list[dict]], folder: Path, limit: int = 40,
         pending: set[tuple[str, str]] = frozenset()) -> tuple[list[str], int]:
    """Readable differences between ``rows`` and the reference files in ``folder``: (the first ``limit``
    lines, the total number of differences); ([], 0) when equal. Rows of the (suite, method) pairs in
    ``pending`` are left out on both sides."""
    folder = Path(folder)
    out: list[str] = []
    rows = {s: [r for r in rs if (s, r.get("method")) not in pending] for s, rs in rows.items()}
    refs = {p.stem: p for p in sorted(folder.glob("*.csv"))}
    for suite in sorted(set(rows) | set(refs)):
        if suite not in refs:
            out.append(f"{suite}: no reference file {folder / (suite + '.csv')} (run `harness repro --update`)")
            continue
        if suite not in rows:
            out.append(f"{suite}: the plan produced no rows, but {refs[suite]} has some")
            continue
        with refs[suite].open(newline="") as f:
            ref = [r for r in csv.DictReader(f) if (suite, r.get("method")) not in pending]
        now = rows[suite]
        if ref:
            mine = now[0] if now else {}
            changed = [c for c in VERSION_COLUMNS if ref[0].get(c) != mine.get(c)]
            if changed:
                out.append(f"{suite}: the reference was made with " + ", ".join(
                    f"{c} {ref[0].get(c)!r} (here {mine.get(c)!r})" for c in changed)
                    + "; bit-identity only holds within one stack")
        key = lambda r: tuple(r.get(k, "") for k in KEY)  # noqa: E731
        ref_by, now_by = {key(r): r for r in ref}, {key(r): r for r in now}
        for k in sorted(set(ref_by) - set(now_by)):
            out.append(f"{suite}: row {dict(zip(KEY, k))} is in the reference but was not produced")
        for k in sorted(set(now_by) - set(ref_by)):
            out.append(f"{suite}: row {dict(zip(KEY, k))} was produced but is not in the reference")
        for k in sorted(set(ref_by) & set(now_by)):
            a, b = ref_by[k], now_by[k]
            cols = [c for c in ROW_COLUMNS if c not in VERSION_COLUMNS and a.get(c) != b.get(c)]
            if cols:
                where = " ".join(f"{n}={v}" for n, v in zip(KEY, k) if v != "")
                out.append(f"{suite}: {where}: " + "; ".join(f"{c} {a.get(c)!r} -> {b.get(c)!r}" for c in cols))
    total = len(out)
    if total > limit:
        out = out[:limit] + [f"... and {total - limit} more differences"]
    return out, total


def cmd_repro(args) -> None:
    import tempfile

    from harness.stages.pipeline import log

    refs = Path(args.reference)
    family = cpu_family(cpu_vendor())
    reference = reference_folder(refs, family)
    if not args.update and not any(reference.glob("*.csv")):
        raise SystemExit(f"harness repro: {missing_reference(reference, family, refs)}")
    if args.results:
        root = Path(args.results)
        rows = run(root, args.jobs, progress=not args.quiet, plan_name=args.plan)
    else:
        with tempfile.TemporaryDirectory(prefix="harness-repro-") as tmp:
            rows = run(Path(tmp), args.jobs, progress=not args.quiet, plan_name=args.plan)
    n = sum(len(r) for r in rows.values())
    if args.update:
        paths = write_reference(rows, reference)
        if (reference / PENDING).exists():
            (reference / PENDING).unlink()
            paths.append(reference / PENDING)
            print(f"removed {reference / PENDING}: every row of this family's reference is current again")
        print(f"wrote {n} reference rows: {', '.join(map(str, paths))} (commit them with the reason for the change)")
        return
    pending, why = read_pending(reference)
    skipped = sum(1 for s, rs in rows.items() for r in rs if (s, r.get("method")) in pending)
    if pending:
        pairs = ", ".join(f"{m} on {s}" for s, m in sorted(pending))
        log(f"harness repro: NOT COMPARED on {family}: {skipped} rows of {pairs} ({reference / PENDING}: {why}); "
            f"regenerate them on a machine of this family: .ci/repro --update")
    problems, total = diff(rows, reference, pending=pending)
    if problems:
        log(f"harness repro: the episode rows differ from the {family} reference (timing columns aside):")
        for p in problems:
            log(f"  {p}")
        raise ReproMismatch(f"{total} difference(s) from {reference}; if the change is intended, run "
                            f"`harness repro --update` and commit the new reference with the reason")
    print(f"harness repro: all {n - skipped} episode rows equal the reference in {reference}"
          + (f" ({skipped} pending rows not compared)" if skipped else ""))
    for line in success_summary(rows, refs, family):
        print(f"  {line}")


def add_parser(sub) -> None:
    p = sub.add_parser("repro", help="the reproducibility check: run a fixed small plan, diff every episode row "
                                     "against reference/repro/<cpu family>/ (--update rewrites it)")
    p.add_argument("--reference", default="reference/repro",
                   help="the references' root, one folder per CPU family (intel, amd), or a folder of CSVs "
                        "(default reference/repro)")
    p.add_argument("--update", action="store_true",
                   help="write this CPU family's reference files from this run instead of comparing")
    p.add_argument("--results", help="results root to run in (default: a temporary folder, deleted afterwards)")
    p.add_argument("--jobs", type=int, help="processes (default: the plan's; rows do not depend on it)")
    p.add_argument("--plan", default=PLAN,
                   help=f"the plan whose rows are compared: a shipped plan or a TOML file (default {PLAN}, the "
                        "one the committed references were made with)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(fn=cmd_repro)
