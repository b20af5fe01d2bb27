"""Shared fixtures: one tiny VQActFlow trained once per test session on pointmass-goal, through the CLI."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# A tiny configuration that learns pointmass-goal in about a minute on 2 cores.
TINY = [
    "data.n_demos=20", "model.d_model=96", "model.layers=2", "model.heads=2",
    "tokenizer.codebook_size=32", "tokenizer.channels=32", "tokenizer.steps=400",
    "train.steps=1200", "train.batch_size=64", "train.lr=1e-3", "eval.episodes=10",
]


def tiny_args(*extra: str) -> list[str]:
    args = ["--suite", "pointmass-goal", "--quiet"]
    for item in TINY + list(extra):
        args += ["--set", item]
    return args


@pytest.fixture(scope="session")
def results_root(tmp_path_factory) -> Path:
    """A results root shared by the session (demos, text cache, the tiny policy)."""
    return tmp_path_factory.mktemp("results")


@pytest.fixture(scope="session")
def tiny_run(results_root) -> Path:
    """Train the tiny VQActFlow through the CLI once; returns its run directory."""
    from harness import store
    from harness.cli import main
    from harness.config import resolve
    from harness.pipeline import method_class

    assert main(["train", "--results", str(results_root), *tiny_args()]) == 0
    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
    run = store.run_dir(results_root, cfg, method_class(cfg))
    assert (run / "model.pt").exists()
    return run
