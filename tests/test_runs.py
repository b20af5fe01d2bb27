"""`harness runs`: what a results root holds, with status and size; --prune-stale."""
from __future__ import annotations

import json

from harness.cli import main


def test_runs_lists_stages_with_status_and_prunes_stale(tiny_run, results_root, capsys, tmp_path):
    import shutil

    root = tmp_path / "r"
    shutil.copytree(results_root, root)
    stale = root / "runs" / "pointmass-goal" / "vqactflow" / "0123456789abcdef"
    (stale / "eval" / "fedcba9876543210").mkdir(parents=True)
    (stale / "config.json").write_text(json.dumps({"protocol": "1", "train": {"seed": 0, "steps": 10}}))
    (stale / "model.pt").write_bytes(b"x" * 2048)
    assert main(["runs", "--results", str(root)]) == 0
    out = capsys.readouterr().out
    assert f"| training | pointmass-goal | {tiny_run.name} | vqactflow seed=0 steps=500 | done |" in out
    assert "| tokenizer | pointmass-goal |" in out and "| evaluation | pointmass-goal |" in out
    assert "| training | pointmass-goal | 0123456789abcdef | vqactflow seed=0 steps=10 | stale | 2.1 KB |" in out
    assert main(["runs", "--results", str(root), "--status", "stale", "--prune-stale"]) == 0
    out = capsys.readouterr().out
    assert "pruned 1 stale folder(s)" in out and not stale.exists() and (root / "runs" / "pointmass-goal" / "vqactflow" / tiny_run.name).exists()
    assert main(["runs", "--results", str(tmp_path / "empty")]) == 0
    assert "nothing under" in capsys.readouterr().out
