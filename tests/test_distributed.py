"""Distributed training with torchrun (gloo on the CPU, 2 processes): the same run directory as one
process (the process count is in no key), a loss curve that tracks the one-process run at the same
effective batch, a checkpoint the ordinary evaluator loads, rank-0 writes, and an exact resume."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SETS = ["data.n_demos=10", "model.d_model=64", "model.layers=1", "model.heads=2", "tokenizer.codebook_size=32",
        "tokenizer.channels=32", "tokenizer.steps=60", "train.steps=80", "train.batch_size=64", "train.lr=1e-3",
        "train.warmup=10", "train.log_every=10", "train.ckpt_every=40", "train.keep_ckpt=true"]


def _args(root: Path) -> list[str]:
    out = ["train", "--suite", "pointmass-goal", "--quiet", "--results", str(root)]
    for s in SETS:
        out += ["--set", s]
    return out


def _run(root: Path, procs: int, **env) -> subprocess.CompletedProcess:
    e = dict(os.environ, MUJOCO_GL="egl", **env)
    if procs == 1:
        cmd = [sys.executable, "-m", "harness", *_args(root)]
    else:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={procs}",
               "-m", "harness", *_args(root)]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=e, timeout=600)


def _losses(run: Path) -> list[float]:
    with (run / "train.csv").open() as f:
        return [float(r["loss"]) for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def tokenized(tmp_path_factory):
    """A results root with the demos and the tokenizer made by one process, so the comparisons isolate
    the policy's distributed training."""
    from harness.protocol.config import resolve
    from harness.stages.pipeline import ensure_tokenizer

    root = tmp_path_factory.mktemp("ddp") / "base"
    ensure_tokenizer(resolve("cpu", suite="pointmass-goal", overrides=SETS), root, progress=False)
    return root


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="gloo on Linux")
def test_two_processes_match_one_and_resume_exactly(tokenized, tmp_path):
    from harness.stages.pipeline import load_policy

    one, two = _copy(tokenized, tmp_path / "one"), _copy(tokenized, tmp_path / "two")
    r1, r2 = _run(one, 1), _run(two, 2)
    assert r1.returncode == 0, r1.stderr[-2000:]
    assert r2.returncode == 0, r2.stderr[-2000:]
    (run1,) = (one / "runs" / "pointmass-goal" / "vqactflow").iterdir()
    (run2,) = (two / "runs" / "pointmass-goal" / "vqactflow").iterdir()
    assert run1.name == run2.name  # the effective batch is in the key, the process count is not
    l1, l2 = _losses(run1), _losses(run2)
    assert len(l1) == len(l2) == 8
    # Same initial weights and the same global batches; only the noise (x0, t, dropout) of the second
    # process's half differs, so the curves agree up to minibatch noise: within 20 % on the last half.
    tail1, tail2 = sum(l1[4:]) / 4, sum(l2[4:]) / 4
    assert abs(tail2 - tail1) / tail1 < 0.20, (l1, l2)
    assert l2[-1] < 0.6 * l2[0]  # and it learned
    policy = load_policy(run2)  # the ordinary loader reads the distributed checkpoint
    assert policy.step == 80
    # killed after step 60 (checkpoint at 40), the distributed run resumes to the same bytes
    three = _copy(tokenized, tmp_path / "three")
    stopped = _run(three, 2, HARNESS_FAULT_STOP_STEP="60")
    assert stopped.returncode != 0 and not list((three / "runs").rglob("model.pt"))
    resumed = _run(three, 2)  # once in three loaded full runs (2026-12-17) a worker died of SIGABRT here
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    (run3,) = (three / "runs" / "pointmass-goal" / "vqactflow").iterdir()
    a = torch.load(run3 / "model.pt", weights_only=True)["model"]
    b = torch.load(run2 / "model.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # the same weights, bit for bit
    assert _losses(run3) == l2
