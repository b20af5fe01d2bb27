"""How far a suite's instruction vectors lie from each other (issue 21): per suite, the rms per entry of
its tasks' text embeddings minus their mean (what tells the tasks apart; ``text.scale = "standard"``
divides by it), their raw rms per entry, and the mean and largest cosine between two tasks' vectors.
MiniLM ships in its wheel, so this needs no download and no simulator.

Usage: experiments/instruction_spread.py SUITE [SUITE ...] [--encoder minilm]
"""
from __future__ import annotations

import argparse
import tempfile

import numpy as np

from harness.protocol.registry import make_suite
from harness.stages.text import embed


def spread(vecs: np.ndarray) -> tuple[float, float, float, float]:
    """(centred rms per entry, raw rms per entry, mean cosine, largest cosine) of (n, Dt) vectors."""
    centred = vecs - vecs.mean(0, keepdims=True)
    unit = vecs / np.linalg.norm(vecs, axis=1, keepdims=True)
    cos = (unit @ unit.T)[~np.eye(len(vecs), dtype=bool)]
    return (float(np.sqrt((centred ** 2).mean())), float(np.sqrt((vecs ** 2).mean())),
            float(cos.mean()), float(cos.max()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("suites", nargs="+")
    ap.add_argument("--encoder", default="minilm")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        print("| suite | tasks | centred rms per entry | raw rms per entry | mean cosine | largest cosine |")
        print("|---|---|---|---|---|---|")
        for name in args.suites:
            suite = make_suite(name)
            c, r, m, x = spread(embed([t.instruction for t in suite.tasks], args.encoder, "", cache_dir=cache))
            print(f"| {name} | {len(suite.tasks)} | {c:.4f} | {r:.4f} | {m:.2f} | {x:.2f} |")


if __name__ == "__main__":
    main()
