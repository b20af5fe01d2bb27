"""Task subsets (``<suite>@covered``, ``<suite>@id+id``): a suite restricted to some of its tasks, with the
full suite's starts and random draws, its own results, and a coverage line in the paper tables."""
from __future__ import annotations

import csv

import pytest

from harness.protocol.config import ConfigError, resolve
from harness.protocol.registry import make_suite

FULL = make_suite("pointmass-goal")


def test_a_subset_keeps_the_suites_order_starts_and_draws():
    sub = make_suite("pointmass-goal@bottom-right,top-left")
    assert sub.name == "pointmass-goal@top-left+bottom-right" and sub.task_ids == ("top-left", "bottom-right")
    assert sub.seed_name == "pointmass-goal" and sub.version == FULL.version
    for t in sub.task_ids:
        assert [sub.eval_init(t, i) for i in range(5)] == [FULL.eval_init(t, i) for i in range(5)]
        assert sub.demo_init(t, 2, 0) == FULL.demo_init(t, 2, 0)
    assert sub.coverage() == "2 of 4 tasks of pointmass-goal (pointmass-goal@top-left+bottom-right)"
    assert FULL.coverage() is None and len(sub.all_tasks) == 4
    assert make_suite("pointmass-goal@covered").task_ids == FULL.task_ids  # every task has its expert
    assert make_suite(sub.name).task_ids == sub.task_ids  # the canonical name names the same subset


def test_libero_covered_is_the_scripted_coverage():
    from suites.libero_demos import COVERED

    sub = make_suite("libero-90@covered")
    assert sub.task_ids == tuple(t for t in make_suite("libero-90").task_ids if t in COVERED["libero-90"])
    assert sub.coverage().startswith(f"{len(COVERED['libero-90'])} of 90 tasks of libero-90")
    with pytest.raises(ValueError, match="no tasks"):
        make_suite("libero-10@covered")  # no LIBERO-10 scripts


@pytest.mark.parametrize("name", ["pointmass-goal@nope", "pointmass-goal@", "pointmass-goal@top-left+nope"])
def test_a_bad_subset_is_a_one_line_config_error(name):
    if name.endswith("@"):
        assert make_suite(name).task_ids == FULL.task_ids  # an empty selector is the full suite
        return
    with pytest.raises(ConfigError) as exc:
        resolve("cpu", suite=name)
    msg = str(exc.value)
    assert "\n" not in msg and "nope" in msg and "@covered" in msg


def test_train_and_evaluate_a_subset_through_the_cli(tmp_path):
    from harness.analysis import paper_tables as pt
    from harness.cli import main

    name = "pointmass-goal@top-left+bottom-right"
    args = ["--suite", name, "--quiet", "--results", str(tmp_path), "--set", "data.n_demos=4",
            "--set", "train.steps=30", "--set", "tokenizer.steps=30", "--set", "eval.episodes=2",
            "--set", "model.d_model=64", "--set", "model.layers=1", "--set", "model.heads=2"]
    assert main(["eval", "--method", "cfm", *args]) == 0
    (episodes,) = (tmp_path / "runs" / name).glob("cfm/*/eval/*/episodes.csv")
    with episodes.open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({r["task"] for r in rows}) == ["bottom-right", "top-left"] and len(rows) == 4
    for r in rows:  # the full suite's starts
        assert (int(r["env_seed"]), int(r["init_index"])) == FULL.eval_init(r["task"], int(r["episode"]))
    md, _, _ = pt.render("libero90", tmp_path, suite=name)
    assert "Coverage: 2 of 4 tasks of pointmass-goal" in md
    # a hand-picked subset is not a coverage gap: the line says which it is (regression: it said "no scripted
    # demonstrator" for two hand-picked LIBERO-90 tasks that have one)
    assert "the other tasks are not in this task subset" in md and "no scripted demonstrator" not in md
