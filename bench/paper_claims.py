"""Moved into the harness: ``harness claims`` (harness/analysis/claims.py, docs/statistics.md). This wrapper is
kept so that older notes still run; it passes its arguments through (``--suite`` defaults to
metaworld-goal, as this script's did):

    .venv/bin/python bench/paper_claims.py --suite metaworld-goal [--results results] [--json FILE]
"""
from __future__ import annotations

import sys

from harness.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if not any(a == "--suite" or a.startswith("--suite=") for a in args):
        args = ["--suite", "metaworld-goal", *args]
    sys.exit(main(["claims", *args]))
