"""Paper figures from episode-row fixtures: each renders png + pdf, missing data is a one-line error
naming the command, unfinished evaluations are drawn marked, and the CLI parser works."""
from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from harness.analysis import figures
from harness.protocol.registry import make_suite
from tests.fixtures.rows import write_eval, write_paper_grid

SUITE = "metaworld-goal"
TASKS = make_suite(SUITE).task_ids


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("grid")
    write_paper_grid(root, SUITE, TASKS, episodes=3)
    return root


@pytest.mark.parametrize("name", ["cfg-sweep", "radar", "outcomes", "jerk"])
def test_every_figure_renders_png_and_pdf(grid, name):
    paths = figures.render(name, grid)
    assert [p.name for p in paths][:2] == [f"{name}-{SUITE}.png", f"{name}-{SUITE}.pdf"]
    if name == "jerk":  # the numbers it draws, as text beside it
        assert paths[2].name == f"jerk-{SUITE}.md" and "peak jerk per episode median" in paths[2].read_text()
    assert all(p.parent == grid / "figures" for p in paths)
    assert paths[0].stat().st_size > 5000 and paths[1].stat().st_size > 1000
    assert paths[0].read_bytes()[:4] == b"\x89PNG" and paths[1].read_bytes()[:4] == b"%PDF"


def test_list_figures():
    assert {n for n, _ in figures.list_figures()} == {"cfg-sweep", "radar", "outcomes", "jerk"}


def test_missing_data_is_one_line_naming_the_command(tmp_path):
    with pytest.raises(FileNotFoundError) as e:
        figures.render("cfg-sweep", tmp_path)
    assert "`harness sweep cfg --suite metaworld-goal`" in str(e.value) and "\n" not in str(e.value)
    write_eval(tmp_path, SUITE, "mtact", TASKS, episodes=2, peak_jerk=float("nan"))
    with pytest.raises(FileNotFoundError, match="harness sweep cfg --suite metaworld-goal"):
        figures.render("cfg-sweep", tmp_path)  # evaluations exist, but none of the swept methods
    with pytest.raises(FileNotFoundError, match="harness eval --suite metaworld-goal --method cfm"):
        figures.render("jerk", tmp_path)  # no finite peak-jerk values


def test_unknown_figure_is_one_line_listing_the_figures(tmp_path):
    with pytest.raises(ValueError) as e:
        figures.render("fig2", tmp_path)
    assert "cfg-sweep" in str(e.value) and "jerk" in str(e.value) and "\n" not in str(e.value)


def test_partial_evaluations_are_drawn_and_mismatch_refused(tmp_path):
    for w in (1.0, 2.0, 3.0):
        write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=w, K=128, episodes=2, success=0.5, done=w != 3.0)
    for name in ("cfg-sweep", "radar", "outcomes", "jerk"):
        assert figures.render(name, tmp_path)[0].stat().st_size > 5000
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=4.0, K=128, episodes=2, fields={"n_exec": 4})
    with pytest.raises(ValueError, match="n_exec"):
        figures.render("cfg-sweep", tmp_path)
    assert figures.render("cfg-sweep", tmp_path, allow_mismatch=True)[0].exists()


def test_figure_cli(grid, capsys):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    figures.add_parser(sub)
    args = parser.parse_args(["figure", "jerk", "--suite", SUITE, "--results", str(grid)])
    args.fn(args)
    assert f"jerk-{SUITE}.png" in capsys.readouterr().out
    args = parser.parse_args(["figure"])
    args.fn(args)
    assert "cfg-sweep" in capsys.readouterr().out


def test_radar_takes_lowest_middle_highest_w(tmp_path, monkeypatch):
    for w in (1.0, 2.0, 4.0, 6.0):
        write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=w, K=128, episodes=2)
    picked = []
    real = figures._Context.pick
    monkeypatch.setattr(figures._Context, "pick", lambda self, m, w=1.0, lam=0.0: picked.append(w) or real(self, m, w, lam))
    figures.render("radar", tmp_path)
    assert picked == [1.0, 4.0, 6.0]


def test_a_figure_of_unchanged_evaluations_is_not_redrawn(tmp_path, monkeypatch):
    """Performance goal 3 (a cached reproduce draws nothing); new rows redraw it."""
    for w in (1.0, 2.0):
        write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=w, K=128, episodes=2, success=0.5)
    first = figures.render("cfg-sweep", tmp_path)
    png = first[0].read_bytes()
    draw = dict(figures._DRAW)
    monkeypatch.setitem(figures._DRAW, "cfg-sweep", lambda ctx: pytest.fail("redrawn from unchanged rows"))
    assert figures.render("cfg-sweep", tmp_path) == first
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=4.0, K=128, episodes=2, success=0.5)
    with pytest.raises(pytest.fail.Exception, match="redrawn"):
        figures.render("cfg-sweep", tmp_path)
    monkeypatch.setitem(figures._DRAW, "cfg-sweep", draw["cfg-sweep"])
    assert figures.render("cfg-sweep", tmp_path)[0].read_bytes() != png


def test_radar_labels_are_wrapped_words_for_long_task_ids(tmp_path, monkeypatch):
    """libero-goal's task ids (up to 44 characters) overprinted each other round the radar on one line:
    the labels are words of at most RADAR_LABEL_WIDTH characters a line, every word kept."""
    suite = make_suite("libero-goal")
    write_eval(tmp_path, "libero-goal", "vqactflow", suite.task_ids, cfg_weight=1.0, K=512, episodes=2)
    seen = []
    real = figures._radar
    monkeypatch.setitem(figures._DRAW, "radar", lambda ctx: seen.append(real(ctx)) or seen[-1])
    figures.render("radar", tmp_path, suite="libero-goal")
    labels = [t.get_text() for t in seen[0].axes[0].get_xticklabels()]
    assert len(labels) == len(suite.task_ids)
    for tid, lab in zip(suite.task_ids, labels):
        assert lab.split() == tid.split("_")
        assert max(len(line) for line in lab.splitlines()) <= figures.RADAR_LABEL_WIDTH, lab
    assert max(len(t) for t in suite.task_ids) > figures.RADAR_LABEL_WIDTH  # the case the wrap is for
