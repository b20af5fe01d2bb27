"""`harness compare` (paired comparisons) and `harness plan` (power) through the CLI, on fixture rows."""
from __future__ import annotations

import re

from harness.cli import main
from harness.registry import make_suite
from tests.fixtures.rows import write_eval

TASKS = make_suite("pointmass-goal").task_ids


def _two_cells(root, seeds=(0, 1), b_seeds=None):
    for s in seeds:  # A: episodes 0-4 of 10 succeed; B: episodes 0-6 (a superset, so B >= A on every pair)
        write_eval(root, "pointmass-goal", "vqactflow", TASKS, K=32, episodes=10, seed=s, success=lambda t, e: e < 5)
    for s in b_seeds or seeds:
        write_eval(root, "pointmass-goal", "vqactflow", TASKS, K=32, cfg_weight=2.0, episodes=10, seed=s,
                   success=lambda t, e: e < 7)


def test_compare_gives_the_paired_difference_and_probability_of_improvement(tmp_path, capsys):
    _two_cells(tmp_path)
    assert main(["compare", "vqactflow", "vqactflow:w=2", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "B = vqactflow w=2 vs A = vqactflow w=1" in out and "2 seed(s) x 4 tasks x 10 episodes" in out
    assert "B - A = +20.0 points" in out
    lo, hi = map(float, re.search(r"95 % CI \[([-+\d.]+), ([-+\d.]+)\]", out).groups())
    assert 0 < lo < 20 < hi  # paired: the pairs where only B succeeded (2 of 10 in every task) carry it
    assert "only B succeeded: 20.0 %; only A: 0.0 %" in out and "P(B > A) = 1.00" in out
    assert "resolved: the interval excludes 0" in out


def test_compare_refuses_unpaired_cells_and_names_bad_input(tmp_path, capsys):
    _two_cells(tmp_path, seeds=(0, 1), b_seeds=(0,))
    assert main(["compare", "vqactflow", "vqactflow:w=2", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "train_seeds" in capsys.readouterr().err
    assert main(["compare", "vqactflow:w=two", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs a number" in err
    assert main(["compare", "vqactflow:x=1", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "key one of w, lambda, step, K" in capsys.readouterr().err
    assert main(["compare", "vqactflow:w=5", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "no evaluation of vqactflow w=5" in capsys.readouterr().err


def test_plan_prints_designs_that_reach_the_target(tmp_path, capsys):
    assert main(["plan", "--detect", "10", "--suite", "pointmass-goal", "--seed-sd", "0", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if re.match(r"\| \d+ \| \d+ \|", ln)]
    assert rows and all(float(r.split("|")[3].split()[0]) <= 10.0 for r in rows)
    # 4 tasks, 1 seed, no seed spread: 2.8 sqrt(2 * 0.25 / (4 E)) <= 0.1 first at E = 99
    assert rows[0].startswith("| 1 | 99 |")
    _two_cells(tmp_path, seeds=(0, 1, 2))
    assert main(["plan", "--detect", "10", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 0
    assert "measured on 2 multi-seed cell(s)" in capsys.readouterr().out
    assert main(["plan", "--detect", "150", "--results", str(tmp_path)]) == 2
