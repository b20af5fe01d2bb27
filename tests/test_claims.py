"""`harness claims` (harness/analysis/claims.py): one verdict per paper claim from fixture episode rows, no simulator."""
from __future__ import annotations

import json
import math
import re

import pytest

from harness.analysis.claims import claims, language_tasks, verdict
from harness.cli import main
from harness.protocol.config import ConfigError
from harness.protocol.registry import make_suite
from tests.fixtures.rows import write_eval

SUITE = "pointmass-goal"
TASKS = make_suite(SUITE).task_ids
E = 10


def _vq(root, w, success, outcome=None, suite=SUITE, tasks=TASKS, episodes=E, **kw):
    """VQActFlow at CFG weight w; episode e of every task starts from the same state at every w."""
    return write_eval(root, suite, "vqactflow", tasks, cfg_weight=w, K=32, episodes=episodes,
                      success=lambda t, e: success(e), outcome=outcome, **kw)


def _first(n):
    """Episodes 0..n-1 of every task succeed (nested sets: a larger n wins every pair it differs on)."""
    return lambda t, e: e < n


def _record(records, claim, comparison):
    hits = [r for r in records if r.claim == claim and r.comparison == comparison]
    assert len(hits) == 1, [r.comparison for r in records]
    return hits[0]


# ---- the verdict rule ------------------------------------------------------------------------------
def test_verdict_needs_the_interval_to_exclude_zero_in_the_papers_direction():
    up, down, across = {"lo": 0.01, "hi": 0.2}, {"lo": -0.2, "hi": -0.01}, {"lo": -0.1, "hi": 0.1}
    assert verdict(up, 1) == "reproduced" and verdict(up, -1) == "opposite"  # a sign-blind rule fails here
    assert verdict(down, 1) == "opposite" and verdict(down, -1) == "reproduced"
    assert verdict(across, 1) == verdict(across, -1) == "not resolved"
    assert verdict({"lo": 0.0, "hi": 0.2}, 1) == "not resolved"  # touching 0 does not exclude it (>= would fail)
    assert verdict({"lo": math.nan, "hi": math.nan}, 1) == "not resolved"
    with pytest.raises(ValueError):
        verdict(up, 0)


# ---- verdicts from episode rows ----------------------------------------------------------------------
def test_cfg_that_helps_on_shared_starts_is_reproduced(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5)
    _vq(tmp_path, 4.0, lambda e: e < 8)  # every start that w = 1 solves, and 3 more of 10
    text, records = claims(tmp_path, SUITE)
    r = _record(records, "a", "w = 4 - w = 1, all tasks")
    assert r.verdict == "reproduced" and r.lo > 0 and r.diff == pytest.approx(30.0) and r.n_pairs == len(TASKS) * E
    assert "w = 4 - w = 1, all tasks: B - A = +30.0 [" in text and "-> reproduced" in text


def test_cfg_that_hurts_is_opposite_not_reproduced(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5)
    _vq(tmp_path, 4.0, lambda e: e < 2)
    _, records = claims(tmp_path, SUITE)
    r = _record(records, "a", "w = 4 - w = 1, all tasks")
    assert r.hi < 0 and r.verdict == "opposite"  # a verdict that ignored the sign would say reproduced


def test_a_difference_straddling_zero_is_not_resolved_and_names_what_could_be(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5)
    _vq(tmp_path, 4.0, lambda e: 1 <= e < 6)  # one start lost, one gained per task: no net change
    text, records = claims(tmp_path, SUITE)
    r = _record(records, "a", "w = 4 - w = 1, all tasks")
    assert r.lo < 0 < r.hi and r.verdict == "not resolved"
    assert r.half_width == pytest.approx((r.hi - r.lo) / 2) and r.half_width > 0
    assert r.detectable > r.half_width  # 80 % power needs more than the half-width (2.80 se against 1.96 se)
    line = next(ln for ln in text.splitlines() if "w = 4 - w = 1, all tasks" in ln)
    shown = float(re.search(r"resolvable here: ([\d.]+) points, the interval's half-width", line).group(1))
    assert shown == pytest.approx(r.half_width, abs=0.05)


def test_identical_cells_name_the_designs_resolvable_difference(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5)
    _vq(tmp_path, 2.0, lambda e: e < 5)  # every pair equal: a zero-width interval at 0
    text, _ = claims(tmp_path, SUITE)
    assert "no episode pair differs" in text and re.search(r"this design resolves [\d.]+ points at worst", text)


def test_wrong_task_share_per_w_and_its_paired_change_to_the_best_w(tmp_path):
    # w = 1: every failure is wrong_task (50 %); w = 2 and 8 are worse than w = 4; w = 4: failures are
    # mostly on the right target (missed_grasp or failed, both "missed grasp") and one wrong_task
    _vq(tmp_path, 1.0, lambda e: e < 5, outcome=lambda t, e, ok: "success" if ok else "wrong_task")
    _vq(tmp_path, 2.0, lambda e: e < 6, outcome=lambda t, e, ok: "success" if ok else "timeout")
    _vq(tmp_path, 8.0, lambda e: e < 3, outcome=lambda t, e, ok: "success" if ok else "timeout")
    fail4 = {7: "missed_grasp", 8: "failed", 9: "wrong_task"}
    _vq(tmp_path, 4.0, lambda e: e < 7, outcome=lambda t, e, ok: "success" if ok else fail4[e])
    text, records = claims(tmp_path, SUITE)
    assert "| 1 | 50.0 | 50.0 | 0.0 | 0.0 |" in text  # success, wrong task, missed grasp, timeout
    assert "| 2 | 60.0 | 0.0 | 0.0 | 40.0 |" in text
    assert "| 4 | 70.0 | 10.0 | 20.0 | 0.0 |" in text and "| 8 | 30.0 | 0.0 | 0.0 | 70.0 |" in text
    r = [x for x in records if x.comparison.startswith("wrong-task share")]
    assert len(r) == 1 and "w = 4 (the best w > 1" in r[0].comparison  # the highest success, not the largest w
    assert r[0].diff == pytest.approx(-40.0) and r[0].hi < 0 and r[0].claimed == -1
    assert r[0].verdict == "reproduced"  # the paper says CFG cuts wrong-task outcomes: a drop reproduces it


def test_codebook_interior_optimum(tmp_path):
    for k, n in ((128, 3), (512, 8), (1024, 4)):
        write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=k, episodes=E, success=_first(n))
    text, records = claims(tmp_path, SUITE)
    assert "best K = 512 (interior) -> reproduced" in text
    assert _record(records, "e", "K = 512 (the paper's) - K = 128").verdict == "reproduced"
    assert len([r for r in records if r.comparison == "K = 512 (the paper's) - K = 1024"]) == 1  # printed once


def test_codebook_optimum_at_an_end_that_beats_the_interior_is_opposite(tmp_path):
    for k, n in ((128, 2), (512, 5), (1024, 9)):
        write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=k, episodes=E, success=_first(n))
    text, records = claims(tmp_path, SUITE)
    assert "best K = 1024 (at an end) -> opposite" in text
    assert [r.verdict for r in records if r.comparison.startswith("interior optimum")] == ["opposite"]


# ---- missing, partial and unpaired cells never crash -------------------------------------------------
def test_missing_and_partial_cells_print_the_command_that_produces_them(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5, episodes=4)
    _vq(tmp_path, 4.0, lambda e: e < 5, episodes=4, done=False)  # unfinished
    text, records = claims(tmp_path, SUITE)
    assert "vqactflow w=4 λ=0 is partial" in text
    assert f"finish it with `harness eval --suite {SUITE} --method vqactflow --cfg-weight 4 --set eval.episodes=4`" in text
    assert f"run `harness eval --suite {SUITE} --method discrete_policy --set eval.episodes=4`" in text
    assert f"run `harness eval --suite {SUITE} --method cfm --set eval.episodes=4`" in text
    assert f"run `harness sweep critic --suite {SUITE} --set eval.episodes=4`" in text
    assert f"run `harness sweep codebook --suite {SUITE} --sizes 128,256,512,1024 --set eval.episodes=4`" in text
    assert records == []


def test_cells_of_different_protocols_are_not_compared(tmp_path):
    _vq(tmp_path, 1.0, lambda e: e < 5)
    _vq(tmp_path, 4.0, lambda e: e < 8, fields={"train_steps": 500})
    text, records = claims(tmp_path, SUITE)
    assert "w = 4 - w = 1, all tasks: not comparable" in text and "train_steps" in text
    assert not [r for r in records if r.claim == "a"]


# ---- language-needed tasks ---------------------------------------------------------------------------
def test_language_tasks_come_from_the_suite_or_the_option():
    mw = make_suite("metaworld-goal").task_ids
    assert language_tasks("metaworld-goal", mw) == ("pick-place", "plate-slide", "plate-slide-side",
                                                    "faucet-open", "faucet-close")
    lg = make_suite("libero-goal").task_ids
    assert len(lg) == 10 and language_tasks("libero-goal", lg) == lg  # one scene: every task needs the instruction
    assert language_tasks("metaworld-goal", mw, "reach, faucet-open") == ("reach", "faucet-open")
    with pytest.raises(ConfigError, match="'nope' is not a task of metaworld-goal"):
        language_tasks("metaworld-goal", mw, "nope")


def test_a_task_subset_without_language_needed_tasks_uses_every_task(tmp_path):
    sub, name = ("reach", "button-press-topdown"), "metaworld-goal@reach+button-press-topdown"
    for w, n in ((1.0, 2), (4.0, 3)):
        _vq(tmp_path, w, lambda e, n=n: e < n, suite=name, tasks=sub, episodes=4)
    text, records = claims(tmp_path, name)
    assert "language-needed tasks: none among these tasks" in text
    assert next(r.comparison for r in records if r.claim == "a") == "w = 4 - w = 1, all tasks"


# ---- the command -------------------------------------------------------------------------------------
def test_cli_on_libero_goal_prints_the_claims_and_writes_json(tmp_path, capsys):
    lg = make_suite("libero-goal").task_ids
    _vq(tmp_path, 1.0, lambda e: e < 2, suite="libero-goal", tasks=lg, episodes=4)
    _vq(tmp_path, 4.0, lambda e: e < 4, suite="libero-goal", tasks=lg, episodes=4)
    out_json = tmp_path / "out" / "verdicts.json"
    assert main(["claims", "--suite", "libero-goal", "--results", str(tmp_path), "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "language-needed tasks: all 10" in out and "language-needed tasks:" not in out.split("\n", 1)[1]
    for claim in ("(a)", "(b)", "(c)", "(d)", "(e)"):
        assert f"\n{claim} " in out
    assert "run `harness eval --suite libero-goal --method discrete_policy --set eval.episodes=4`" in out
    rows = json.loads(out_json.read_text())
    assert rows and all({"claim", "comparison", "diff", "lo", "hi", "verdict"} <= set(r) for r in rows)
    a = next(r for r in rows if r["comparison"] == "w = 4 - w = 1, all tasks")
    assert a["claim"] == "a" and a["verdict"] == "reproduced" and a["diff"] == pytest.approx(50.0) and a["lo"] > 0


def test_cli_on_an_empty_root_is_one_line_naming_the_root_and_the_fix(tmp_path, capsys):
    assert main(["claims", "--suite", "libero-goal", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(tmp_path) in err
    assert "harness sweep cfg --suite libero-goal" in err and "--results" in err
