"""Recordings and videos (harness/stages/record.py): a recording opens with rerun's own reader and holds the
expected entities, with one row per Euler step of every plan; recording changes no episode row; a
video has the episode's frames and its name carries the outcome."""
from __future__ import annotations

import pytest

pytest.importorskip("rerun")
pytest.importorskip("imageio_ffmpeg")

from harness.cli import main  # noqa: E402
from harness.stages.evaluator import read_rows  # noqa: E402
from tests.conftest import tiny_args  # noqa: E402


def test_recordings_and_videos_through_the_cli(tiny_run, results_root):
    import imageio.v3 as iio

    from harness.stages.record import read_rrd

    args = ["eval", "--results", str(results_root), *tiny_args("eval.workers=1", "eval.episodes=3"), "--cfg-weight", "2.5"]
    assert main(args) == 0
    (ev,) = [p.parent for p in (tiny_run / "eval").glob("*/eval.json")
             if '"cfg_weight": 2.5' in p.read_text() and '"episodes": 3' in p.read_text()]
    before = (ev / "episodes.csv").read_bytes()
    assert main(args + ["--record", "1", "--video", "2"]) == 0
    assert (ev / "episodes.csv").read_bytes() == before  # recording changes no row (and checked each one)
    rows = {(r["task"], int(r["episode"])): r for r in read_rows(ev / "episodes.csv")}
    rrds = sorted((ev / "recordings").glob("*.rrd"))
    assert len(rrds) == 4  # one per task, episode 0
    for rrd in rrds:
        task = rrd.name.split("-ep0-")[0]
        row = rows[(task, 0)]
        assert rrd.name == f"{task}-ep0-{row['outcome']}.rrd"
        ents = read_rrd(rrd)
        plans = ents["/policy/code_probs"]
        steps = int(row["steps"])
        assert plans == -(-steps // 8)  # one plan per 8 executed actions (eval.n_exec)
        assert ents["/policy/scalars/entropy/pos0"] == plans * 10  # Euler steps x plans
        assert ents["/policy/cfg_change"] == plans  # w = 2.5: what CFG changed is recorded
        assert ents["/action/executed/a0"] == steps and ents["/env/camera"] == steps + 1
        assert ents["/episode/row"] == 1 and "/env/state" in ents
    videos = sorted((ev / "videos").glob("*.mp4"))
    assert len(videos) == 8  # episodes 0 and 1 of each task
    for v in videos:
        task, rest = v.stem.split("-ep")
        e, outcome = rest.split("-", 1)
        row = rows[(task, int(e))]
        assert outcome == row["outcome"] and iio.imread(v).shape[0] == int(row["steps"]) + 1
    assert (ev / "videos" / "contact-sheet.png").read_bytes()[:4] == b"\x89PNG"
    files = {p.name for p in (ev / "recordings").iterdir()}
    assert main(args + ["--record", "1"]) == 0  # existing recordings are kept, nothing rewritten
    assert {p.name for p in (ev / "recordings").iterdir()} == files
