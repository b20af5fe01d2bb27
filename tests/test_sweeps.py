"""Sweep expansion, cache hits on re-run, and resume after an interrupted sweep."""
import pytest

from harness.protocol.config import ConfigError
from harness.scale.sweeps import expand, load_spec, parse_grid, run_sweep, spec_names
from harness.stages.evaluator import TIMING_COLUMNS, read_rows
from tests.conftest import TINY


def labels(cells):
    return [c.label for c in cells]


def test_shipped_specs_expand():
    assert {"cfg", "critic", "codebook", "table1"} <= set(spec_names())
    assert len(expand(load_spec("cfg"))) == 16
    assert labels(expand(load_spec("critic"))) == ["vqactflow w=1 λ=0", "vqactflow w=1 λ=1",
                                                   "vqactflow w=2 λ=0", "vqactflow w=2 λ=1"]
    assert len(expand(load_spec("table1"))) == 9


def test_product_zip_and_collapse_of_guidance_for_methods_without_it():
    spec = {"methods": ["cfm", "vqbet"], "grid": {"eval.cfg_weight": [1.0, 2.0]},
            "zip": [{"model.layers": [2, 4], "model.d_model": [64, 128]}]}
    cells = expand(spec)
    assert labels(cells) == [
        "cfm w=1 model.layers=2 model.d_model=64", "cfm w=1 model.layers=4 model.d_model=128",
        "cfm w=2 model.layers=2 model.d_model=64", "cfm w=2 model.layers=4 model.d_model=128",
        "vqbet w=1 model.layers=2 model.d_model=64", "vqbet w=1 model.layers=4 model.d_model=128",
    ]  # VQ-BeT has no CFG: its w collapses to 1 and the duplicates go
    assert parse_grid(["train.lr=1e-3,3e-4"]) == {"train.lr": [1e-3, 3e-4]}


def test_bad_specs_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown sweep 'cgf'"):
        load_spec("cgf")
    with pytest.raises(ConfigError, match="equal lengths"):
        expand({"methods": ["cfm"], "zip": [{"a.b": [1, 2], "c.d": [1]}]})
    with pytest.raises(ConfigError, match="unknown key 'grids'"):
        expand({"methods": ["cfm"], "grids": {}})


def _rows(out):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_rows(out / "episodes.csv")]


def test_guidance_sweep_trains_nothing_hits_cache_and_resumes(tiny_run, results_root, monkeypatch):
    cells = expand({"methods": ["vqactflow"], "grid": {"eval.cfg_weight": [1.0, 2.0]}})
    base = TINY + ["eval.episodes=2", "eval.workers=1"]
    import harness.stages.pipeline as pipeline

    monkeypatch.setattr(pipeline, "train", lambda *a, **k: pytest.fail("a guidance sweep must not train"))
    first = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, progress=False)
    assert len(first) == 2 and all(out.parent.parent == tiny_run for _, out in first)
    done = {out: (out / "DONE").stat().st_mtime_ns for _, out in first}
    rows = {out: _rows(out) for _, out in first}
    # re-run: every cell is a cache hit (no evaluation happens)
    import harness.stages.evaluator as evaluator

    monkeypatch.setattr(evaluator, "run_episode", lambda *a, **k: pytest.fail("cached cell re-evaluated"))
    run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, progress=False)
    assert {out: (out / "DONE").stat().st_mtime_ns for _, out in first} == done
    monkeypatch.undo()
    # interrupt the second cell after 5 of its 8 episodes, then resume the sweep
    _, out = first[1]
    (out / "DONE").unlink()
    lines = (out / "episodes.csv").read_text().splitlines(keepends=True)
    (out / "episodes.csv").write_text("".join(lines[:6]))
    run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, progress=False)
    assert _rows(out) == rows[out]  # no lost, no duplicated rows


def test_a_cached_parallel_sweep_starts_no_worker_and_loads_no_model(tiny_run, results_root, monkeypatch):
    """Performance goal 3: a cache hit reads small files only (no pool, no checkpoint, no simulator)."""
    cells = expand({"methods": ["vqactflow"], "grid": {"eval.cfg_weight": [1.0, 2.0]}})
    base = TINY + ["eval.episodes=1", "eval.workers=1"]
    first = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, progress=False)
    import concurrent.futures

    import harness.stages.pipeline as pipeline

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor",
                        lambda *a, **k: pytest.fail("a cached sweep started worker processes"))
    monkeypatch.setattr(pipeline, "load_policy", lambda *a, **k: pytest.fail("a cached sweep loaded a model"))
    again = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, jobs=2, progress=False)
    assert again == first
    # one cell recomputed among cached ones: results keep the sweep's order
    monkeypatch.undo()
    (first[0][1] / "DONE").unlink()
    mixed = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, jobs=2, progress=False)
    assert mixed == first


def test_parallel_cells_give_identical_rows(tiny_run, results_root):
    cells = expand({"methods": ["vqactflow"], "grid": {"eval.cfg_weight": [1.0, 3.0]}})
    base = TINY + ["eval.episodes=1", "eval.workers=1"]
    serial = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, progress=False)
    rows = [_rows(out) for _, out in serial]
    parallel = run_sweep(cells, "cpu", None, base, "pointmass-goal", results_root, force=True, jobs=2, progress=False)
    assert [out for _, out in parallel] == [out for _, out in serial]
    assert [_rows(out) for _, out in parallel] == rows


def test_the_sweep_command_runs_through_the_cli(tiny_run, results_root, capsys):
    """Regression: `harness sweep` read an --seeds option its parser did not define (every call failed)."""
    from harness.cli import main
    from tests.conftest import tiny_args

    args = ["sweep", "cfg", "--methods", "vqactflow", "--weights", "1", *tiny_args("eval.episodes=2"),
            "--results", str(results_root)]
    assert main(args) == 0
    assert "| vqactflow w=1 |" in capsys.readouterr().out
    assert main([*args, "--seeds", "0"]) == 0


def test_reproduce_runs_a_plan_end_to_end_and_its_cached_rerun_starts_nothing(tiny_run, results_root, tmp_path,
                                                                             monkeypatch, capsys):
    """`harness reproduce --plan FILE`: cells, tables and figures; a second run is all cache hits (no
    worker, no model, no figure redrawn), the same table (performance goal 3)."""
    import concurrent.futures

    import harness.analysis.figures as figures
    import harness.stages.pipeline as pipeline
    from harness.cli import main

    overrides = ", ".join(f'"{o}"' for o in TINY + ["eval.episodes=2", "eval.workers=1"])
    plan = tmp_path / "tiny.toml"
    plan.write_text(f'''name = "tiny"
description = "the tests' tiny pointmass policy at two CFG weights"
suite = "pointmass-goal"
preset = "cpu"
overrides = [{overrides}]
seeds = [0]
jobs = 2
headline = "vqactflow"
tables = ["libero-goal"]
figures = ["cfg-sweep"]
latency_repeats = 0

[[sweeps]]
name = "cfg"
methods = ["vqactflow"]
weights = [1.0, 2.0]
''')
    args = ["reproduce", "--plan", str(plan), "--results", str(results_root), "--quiet"]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert "| VQActFlow | 1 |" in first and "figure cfg-sweep:" in first
    png = results_root / "figures" / "cfg-sweep-pointmass-goal.png"
    stamp = png.stat().st_mtime_ns
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor",
                        lambda *a, **k: pytest.fail("a cached reproduce started worker processes"))
    monkeypatch.setattr(pipeline, "load_policy", lambda *a, **k: pytest.fail("a cached reproduce loaded a model"))
    monkeypatch.setitem(figures._DRAW, "cfg-sweep", lambda ctx: pytest.fail("a cached reproduce redrew a figure"))
    assert main(args) == 0
    again = capsys.readouterr().out
    assert again.split("figure cfg-sweep:")[0] == first.split("figure cfg-sweep:")[0]  # the same tables
    assert png.stat().st_mtime_ns == stamp


def test_a_codebook_sweeps_summary_names_each_cells_K():
    """Regression: `harness sweep codebook` printed four rows all labelled "vqactflow w=1"."""
    from pathlib import Path

    from harness.analysis.tables import Cell, Evaluation, summary_table

    def cell(K):
        rows = [{"task": t, "episode": str(e), "success": str(int(e < 2)), "outcome": "success" if e < 2 else "timeout"}
                for t in ("a", "b") for e in range(3)]
        return Cell([Evaluation("vqactflow", 1.0, 0.0, "eq11", K, 0, rows, "f", {}, True, 3, Path("."), "k" + K)])

    table = summary_table([cell("128"), cell("512")], task_ids=("a", "b"))
    assert [r[0] for r in table["rows"]] == ["vqactflow w=1 K=128", "vqactflow w=1 K=512"]
    assert [r[0] for r in summary_table([cell("128")], task_ids=("a", "b"))["rows"]] == ["vqactflow w=1"]
