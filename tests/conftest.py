"""Shared fixtures: one tiny VQActFlow trained once per test session on pointmass-goal, through the CLI."""
from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

pytest_plugins = ["tests.ci_plugin"]  # CI's skip accounting (.ci/readme, .ci/extras)

# A tiny configuration that learns pointmass-goal (95-100 % of 40 episodes) in under a minute of one core.
# It is also VQActFlow's configuration in tests/test_all_methods.py's learning check (LEARN), so the
# tiny policy is trained once for both.
TINY = [
    "data.n_demos=20", "model.d_model=64", "model.layers=2", "model.heads=2",
    "tokenizer.codebook_size=32", "tokenizer.channels=32", "tokenizer.steps=300",
    "train.steps=500", "train.batch_size=64", "train.lr=1e-3", "train.warmup=50", "eval.episodes=10",
    "methods.vqbet.vq_steps=20",  # VQ-BeT's residual-VQ stage (its default 1000 is the cpu preset's); no other key moves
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
def tiny_run(results_root, tmp_path_factory) -> Path:
    """Train the tiny VQActFlow through the CLI once; returns its run directory.

    Under xdist it is trained once per test run, not once per worker: the first worker to take the lock
    trains it into a root shared by this run's workers (the parent of their temporary folders, new for
    every run), and each worker copies that root into its own, so no test sees another worker's writes."""
    from harness.cli import main
    from harness.protocol import store
    from harness.protocol.config import resolve
    from harness.stages.pipeline import method_class

    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # one process: train into its own root
        assert main(["train", "--results", str(results_root), *tiny_args()]) == 0
    else:
        shared = tmp_path_factory.getbasetemp().parent / "tiny-run-root"
        with open(shared.with_suffix(".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            if not (shared / "TRAINED").exists():
                assert main(["train", "--results", str(shared), *tiny_args()]) == 0
                (shared / "TRAINED").touch()
        shutil.copytree(shared, results_root, dirs_exist_ok=True, ignore=shutil.ignore_patterns("TRAINED"))
    run = store.run_dir(results_root, cfg, method_class(cfg))
    assert (run / "model.pt").exists()
    return run
