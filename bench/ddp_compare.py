"""1 vs 2 torchrun processes (gloo, CPU) at the same effective batch: the loss curves side by side
(numbers in docs/scale.md). The same setting as tests/test_distributed.py, printed.

    .venv/bin/python bench/ddp_compare.py [--work /tmp/ddp-compare]
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from harness.protocol.config import resolve
    from harness.stages.pipeline import ensure_tokenizer
    from tests.test_distributed import SETS, _losses, _run

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", default="/tmp/ddp-compare")
    args = ap.parse_args()
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    base = work / "base"
    ensure_tokenizer(resolve("cpu", suite="pointmass-goal", overrides=SETS), base, progress=False)
    curves = {}
    for procs in (1, 2):
        root = work / f"p{procs}"
        shutil.copytree(base, root)
        out = _run(root, procs)
        if out.returncode:
            raise SystemExit(out.stderr[-2000:])
        (run,) = (root / "runs" / "pointmass-goal" / "vqactflow").iterdir()
        curves[procs] = _losses(run)
    a, b = curves[1], curves[2]
    print("| step | 1 process | 2 processes |\n|---|---:|---:|")
    for i, (x, y) in enumerate(zip(a, b)):
        print(f"| {10 * (i + 1)} | {x:.4g} | {y:.4g} |")
    t1, t2 = sum(a[4:]) / 4, sum(b[4:]) / 4
    print(f"\nlast-half mean: {t1:.3f} vs {t2:.3f} ({100 * abs(t2 - t1) / t1:.1f} % apart); largest per-step "
          f"difference {max(abs(x - y) for x, y in zip(a, b)):.2f}")


if __name__ == "__main__":
    main()
