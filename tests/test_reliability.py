"""Bad input and damaged files (docs/reliability.md): every case gives its exit code and ONE line that
names the problem, without a traceback, and loses or alters nothing already computed."""
from __future__ import annotations

import errno
import hashlib
import os
import shutil
from pathlib import Path

import pytest

from harness.cli import main
from harness.protocol import store
from harness.protocol.config import resolve
from harness.stages.evaluator import read_rows
from harness.stages.pipeline import method_class
from tests.conftest import TINY

FAST = TINY + ["train.steps=60", "tokenizer.steps=30", "train.ckpt_every=20", "eval.episodes=2", "eval.workers=1"]


def _args(*extra):
    args = ["--suite", "pointmass-goal", "--quiet"]
    for item in FAST + list(extra):
        args += ["--set", item]
    return args


def _one_line_error(capsys, *needles) -> str:
    err = capsys.readouterr().err.strip()
    last = err.splitlines()[-1] if err else ""
    assert "Traceback" not in err, err
    assert last.startswith("harness: error: "), err
    for n in needles:
        assert n in last, (n, last)
    return last


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _run_dir(root, *extra):
    cfg = resolve("cpu", suite="pointmass-goal", overrides=FAST + list(extra))
    return store.run_dir(root, cfg, method_class(cfg))


@pytest.fixture(scope="module")
def evaluated_root(tmp_path_factory):
    """One root where the FAST policy is trained and evaluated, made once for the module; a test that
    damages files works on its own copy (``_copy``), so the battery trains it once instead of per case."""
    root = tmp_path_factory.mktemp("evaluated")
    assert main(["eval", "--results", str(root), *_args()]) == 0
    return root


def _copy(evaluated_root, dst):
    shutil.copytree(evaluated_root, dst)
    return dst


def _inputs(evaluated_root, dst):
    """A root with the module's demos, text embeddings and tokenizer but no policy: a training there
    trains only the policy (the artefacts under test), not its inputs again."""
    shutil.copytree(evaluated_root, dst, ignore=lambda d, names: ["runs"] if Path(d) == evaluated_root else [])
    return dst


def _same_content(a, b) -> bool:
    """Checkpoints equal in every tensor (bit for bit) and value. Their bytes may differ between
    processes (torch.save's storage layout), so a checkpoint written by another process is compared so."""
    import torch

    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_content(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same_content(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    return a == b


# ---- 1. a broken artefact is never a cache hit ---------------------------------------------------------
def test_a_training_killed_at_the_artefact_rename_rebuilds_to_the_same_bytes(tmp_path, monkeypatch, capsys,
                                                                             evaluated_root):
    want = _sha(_run_dir(evaluated_root) / "model.pt")

    real = os.replace

    def killed_at_rename(src, dst):
        if str(dst).endswith("model.pt"):
            raise KeyboardInterrupt  # the process dies between writing the temporary file and renaming it
        return real(src, dst)

    monkeypatch.setattr(store.os, "replace", killed_at_rename)
    _inputs(evaluated_root, tmp_path / "b")
    assert main(["train", "--results", str(tmp_path / "b"), *_args()]) == 130
    run = _run_dir(tmp_path / "b")
    assert not (run / "model.pt").exists() and not (run / "summary.json").exists()
    assert not [p for p in run.iterdir() if p.name.endswith(".tmp")]  # no temporary file left behind
    monkeypatch.undo()
    assert main(["train", "--results", str(tmp_path / "b"), *_args()]) == 0  # resumes from its checkpoint
    assert _sha(run / "model.pt") == want
    assert not (run / "ckpt").exists()  # after training, the resumable checkpoint (optimizer state) goes


@pytest.mark.parametrize("damage", ["zero bytes", "truncated", "garbage"])
def test_a_damaged_checkpoint_is_moved_aside_and_rebuilt(tmp_path, capsys, damage, evaluated_root):
    root = _copy(evaluated_root, tmp_path / "r")
    run = _run_dir(root)
    good = _sha(run / "model.pt")
    data = (run / "model.pt").read_bytes()
    (run / "model.pt").write_bytes({"zero bytes": b"", "truncated": data[: len(data) // 3], "garbage": b"PK\x03\x04junk"}[damage])
    assert main(["eval", "--results", str(root), *_args(), "--no-rebuild"]) == 2
    _one_line_error(capsys, str(run / "model.pt"), "unreadable", "--no-rebuild")
    assert main(["train", "--results", str(root), *_args()]) == 0
    err = capsys.readouterr().err
    assert f"policy checkpoint {run / 'model.pt'} is unreadable" in err and "moved to model.pt.corrupt" in err
    assert (run / "model.pt.corrupt").exists() and _sha(run / "model.pt") == good


def test_a_corrupt_tokenizer_and_training_checkpoint_are_rebuilt(tmp_path, capsys, evaluated_root):
    root = _inputs(evaluated_root, tmp_path / "r")
    assert main(["train", "--results", str(root), *_args("train.keep_ckpt=true")]) == 0
    run = _run_dir(root, "train.keep_ckpt=true")
    cfg = resolve("cpu", suite="pointmass-goal", overrides=FAST)
    tok = store.tokenizer_dir(root, cfg) / "tokenizer.pt"
    tok_sha = _sha(tok)
    tok.write_bytes(b"\x00" * 10)
    (run / "ckpt" / "last.pt").write_bytes(b"")
    (run / "model.pt").unlink()  # as if the training had died: resume reads ckpt/last.pt, which is empty
    assert main(["train", "--results", str(root), *_args("train.keep_ckpt=true")]) == 0
    err = capsys.readouterr().err
    assert f"training checkpoint {run / 'ckpt' / 'last.pt'} is unreadable" in err
    assert f"tokenizer {tok} is unreadable" in err and _sha(tok) == tok_sha


@pytest.mark.parametrize("damage", ["truncated", "garbage", "missing arrays"])
def test_a_corrupt_demo_cache_names_the_file_and_is_regenerated(tmp_path, capsys, damage):
    import numpy as np

    root = tmp_path / "r"
    assert main(["demos", "--results", str(root), *_args()]) == 0
    (npz,) = (root / "cache" / "demos").glob("*.npz")
    good = _sha(npz)
    if damage == "truncated":
        npz.write_bytes(npz.read_bytes()[:200])
    elif damage == "garbage":
        npz.write_bytes(b"not a zip file at all")
    else:
        with open(npz, "wb") as f:
            np.savez(f, obs=np.zeros((3, 4)))
    assert main(["demos", "--results", str(root), *_args(), "--no-rebuild"]) == 2
    _one_line_error(capsys, f"demo cache {npz} is unreadable")
    assert main(["demos", "--results", str(root), *_args()]) == 0
    assert f"demo cache {npz} is unreadable" in capsys.readouterr().err and _sha(npz) == good


# ---- 3, 4. settings are validated before any work -------------------------------------------------------
BAD_SETTINGS = [
    (["--cfg-weight", "nan"], "eval.cfg_weight=nan: must be a finite number >= 0"),
    (["--set", "eval.cfg_weight=inf"], "eval.cfg_weight=inf: must be a finite number >= 0"),
    (["--cfg-weight", "-1"], "eval.cfg_weight=-1.0: must be >= 0"),
    (["--critic-lambda", "-1"], "eval.critic_lambda=-1.0: must be >= 0"),
    (["--set", "eval.critic_lambda=nan"], "eval.critic_lambda=nan: must be a finite number"),
    (["--set", "model.heads=0"], "model.heads=0: must be >= 1"),
    (["--set", "train.batch_size=0"], "train.batch_size=0: must be >= 1"),
    (["--set", "train.lr=-1"], "train.lr=-1.0: must be > 0"),
    (["--set", "tokenizer.codebook_size=0"], "tokenizer.codebook_size=0: must be >= 2"),
    (["--set", "tokenizer.batch_size=0"], "tokenizer.batch_size=0: must be >= 1"),
    (["--set", "train.ckpt_every=0"], "train.ckpt_every=0: must be >= 1"),
    (["--set", "train.log_every=0"], "train.log_every=0: must be >= 1"),
    (["--set", "tokenizer.steps=0"], "tokenizer.steps=0: must be >= 1"),
    (["--set", "train.cond_drop=2"], "train.cond_drop=2.0: must be in [0, 1]"),
    (["--set", "data.val_every=-1"], "data.val_every=-1: must be >= 0"),
    (["--set", "model.d_model=100", "--set", "model.heads=3"], "not divisible by model.heads=3"),
]


@pytest.mark.parametrize("extra, message", BAD_SETTINGS, ids=[m.split(":")[0] for _, m in BAD_SETTINGS])
def test_bad_settings_are_one_line_errors_before_any_work(tmp_path, capsys, extra, message):
    for cmd in (["eval"], ["config"]) if extra[0] == "--set" else (["eval"],):  # `config` has no eval flags
        assert main([*cmd, "--results", str(tmp_path), "--suite", "pointmass-goal", *extra]) == 2
        _one_line_error(capsys, message)
    assert not (tmp_path / "runs").exists() and not (tmp_path / "cache").exists()  # nothing was started


# ---- 5. a torn last row of episodes.csv ---------------------------------------------------------------
def _eval_dir(root):
    (ev,) = (root / "runs" / "pointmass-goal" / "vqactflow").glob("*/eval/*")
    return ev


@pytest.mark.parametrize("cut", ["within the first fields", "near the end"])
def test_a_torn_last_row_is_dropped_with_a_warning_and_resume_completes(tmp_path, capsys, cut, evaluated_root):
    root = _copy(evaluated_root, tmp_path / "r")
    ev = _eval_dir(root)
    full = [{k: v for k, v in r.items() if k not in ("policy_ms", "wall_s")} for r in read_rows(ev / "episodes.csv")]
    lines = (ev / "episodes.csv").read_text().splitlines(keepends=True)
    last = lines[4]
    torn = last[:12] if cut == "within the first fields" else last[: last.rfind(",") - 3]
    (ev / "episodes.csv").write_text("".join(lines[:4]) + torn)
    (ev / "DONE").unlink()
    assert main(["eval", "--results", str(root), *_args()]) == 0
    err = capsys.readouterr().err
    assert f"{ev / 'episodes.csv'}: dropped a torn last row (line 5); 3 rows kept" in err
    resumed = [{k: v for k, v in r.items() if k not in ("policy_ms", "wall_s")} for r in read_rows(ev / "episodes.csv")]
    assert resumed == full and all(r["task"] and r["episode"] != "" for r in resumed)


def test_a_malformed_row_before_the_last_is_an_error_naming_the_line(tmp_path, capsys, evaluated_root):
    root = _copy(evaluated_root, tmp_path / "r")
    ev = _eval_dir(root)
    lines = (ev / "episodes.csv").read_text().splitlines(keepends=True)
    lines[2] = ",".join(["x"] * 3) + "\n"
    (ev / "episodes.csv").write_text("".join(lines))
    (ev / "DONE").unlink()
    before = (ev / "episodes.csv").read_bytes()
    assert main(["eval", "--results", str(root), *_args()]) == 2
    _one_line_error(capsys, f"{ev / 'episodes.csv'}: line 3 is malformed")
    assert (ev / "episodes.csv").read_bytes() == before  # nothing rewritten


# ---- 6. the results root ------------------------------------------------------------------------------
def test_an_unwritable_results_root_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the results root should be")
    assert main(["train", "--results", str(blocker / "results"), *_args()]) == 2
    _one_line_error(capsys, f"results root {blocker / 'results'} is not writable", "--results")


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_a_full_or_read_only_disk_during_a_write_is_one_line_and_leaves_no_partial_file(tmp_path, monkeypatch,
                                                                                        capsys, code, evaluated_root):
    import torch

    real = torch.save

    def full_disk(obj, f, *a, **k):
        if str(f).endswith(".tmp") and "model.pt" in str(f):
            with open(f, "wb") as fh:
                fh.write(b"partial")
            raise OSError(code, os.strerror(code))
        return real(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", full_disk)
    root = _inputs(evaluated_root, tmp_path / "r")
    assert main(["train", "--results", str(root), *_args()]) == 2
    run = _run_dir(root)
    _one_line_error(capsys, f"cannot write {run / 'model.pt'}: {os.strerror(code)}")
    assert not (run / "model.pt").exists() and not list(run.glob(".model.pt*"))
    monkeypatch.undo()
    assert main(["train", "--results", str(root), *_args()]) == 0 and (run / "model.pt").exists()


# ---- 7. smaller ones ------------------------------------------------------------------------------------
def test_empty_root_tables_missing_spec_files_and_the_checkpoint_after_training(tmp_path, capsys):
    for name in ("libero-goal", "pointmass-goal", "latency"):
        assert main(["table", name, "--results", str(tmp_path)]) == 2
        _one_line_error(capsys, "nothing to tabulate")
    assert main(["sweep", "--spec", str(tmp_path / "missing.toml"), "--results", str(tmp_path)]) == 2
    _one_line_error(capsys, f"--spec {tmp_path / 'missing.toml'}: no such file")
    assert main(["sweep", "nosuch", "--results", str(tmp_path)]) == 2
    _one_line_error(capsys, "unknown sweep 'nosuch'")
    assert main(["train", "--results", str(tmp_path), *_args()]) == 0
    assert not (_run_dir(tmp_path) / "ckpt").exists()
    assert main(["train", "--results", str(tmp_path), *_args("train.keep_ckpt=true")]) == 0
    assert _run_dir(tmp_path) == _run_dir(tmp_path, "train.keep_ckpt=true")  # not part of the key: a cache hit


def test_a_training_killed_by_sigkill_resumes_to_the_same_weights(tmp_path, evaluated_root):
    """A real kill -9 of the training process, right after its first resumable checkpoint: the rerun
    resumes from the checkpoint (not from step 0), deletes what a kill mid-write leaves (a temporary file
    of a dead process, planted here), and its final weights and train.csv rows equal the uninterrupted
    run's (no row past the checkpoint survives twice)."""
    import signal
    import subprocess
    import sys
    import time

    import torch

    root = _inputs(evaluated_root, tmp_path / "r")
    run = _run_dir(root)
    cmd = [sys.executable, "-m", "harness", "train", "--results", str(root), *_args()]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not (run / "ckpt" / "last.pt").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert not (run / "model.pt").exists()  # killed before the end (ckpt_every=20 of 60 steps)
    resumed_from = torch.load(run / "ckpt" / "last.pt", weights_only=True)["step"]
    assert resumed_from in (20, 40)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = run / "ckpt" / f".last.pt.{int(dead.stdout)}.tmp"
    stale.write_bytes(b"half a checkpoint")  # as a kill during the checkpoint's write leaves it
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"resuming at step {resumed_from} of 60" in done.stderr  # from the checkpoint, not from step 0
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]
    assert _same_content(torch.load(run / "model.pt", weights_only=True),
                         torch.load(_run_dir(evaluated_root) / "model.pt", weights_only=True))

    def logged(path):
        import csv

        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(path.open())]
    assert logged(run / "train.csv") == logged(_run_dir(evaluated_root) / "train.csv")
