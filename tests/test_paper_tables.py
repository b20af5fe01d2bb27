"""Paper table specs over episode-row fixtures: every spec renders, missing and partial cells show as
such, mismatched protocols are refused, and the paper's numbers in the specs are the paper's."""
from __future__ import annotations

import argparse
import csv
import math
import re
from pathlib import Path

import pytest

from harness.analysis import paper_tables as pt
from harness.analysis.tables import TableError
from harness.protocol.registry import make_suite
from tests.fixtures.rows import write_eval, write_paper_grid

SUITE = "metaworld-goal"
TASKS = make_suite(SUITE).task_ids
PAPER_TEX = Path(__file__).resolve().parents[2] / "shared" / "paper" / "vqactflow.tex"  # ../shared beside the repo
SUCCESS_TABLES = [n for n, _ in pt.list_tables() if n != "latency"]


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("grid")
    write_paper_grid(root, SUITE, TASKS, episodes=3)
    return root


def _row(md: str, *labels: str) -> list[str]:
    """The cells of the markdown row whose first cells are ``labels``."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[: len(labels)] == list(labels):
            return cells
    raise AssertionError(f"no row {labels} in\n{md}")


@pytest.mark.parametrize("name", SUCCESS_TABLES)
def test_every_table_renders_complete_from_the_grid(grid, name):
    md, md_path, csv_path = pt.render(name, grid)
    assert md_path == grid / "tables" / f"{name}-{SUITE}.md" and md_path.read_text() == md
    assert "missing" not in md.split("\n\n")[1] and "partial (" not in md.split("\n\n")[1]
    spec = pt.load_spec("tables", name)
    assert f"paper ({spec['paper_suite_label']})" in md  # a stand-in suite: the paper column names its suite
    assert f"stand-in for the paper's {spec['paper_suite_label']}" in md
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(spec["rows"]) and {r["status"] for r in rows} == {"ok"}


def test_success_numbers_are_mean_over_tasks_with_std_iqm_and_bootstrap(tmp_path):
    from harness.protocol.stats import stratified_bootstrap

    tasks = make_suite("pointmass-goal").task_ids
    rates = dict(zip(tasks, (1.0, 0.5, 0.5, 0.0)))
    write_eval(tmp_path, "pointmass-goal", "vqactflow", tasks, K=128, episodes=4, success=rates)
    md, _, csv_path = pt.render("libero90", tmp_path, suite="pointmass-goal")
    row = _row(md, "VQActFlow", "VQ-based", "1.0", "0.0")
    assert row[4] == f"50.0 ± {100 * math.sqrt(0.125):.1f}"
    _, lo, hi = stratified_bootstrap([[1.0, 0.5, 0.5, 0.0]], [[4, 4, 4, 4]], "mean")
    assert row[5] == f"[{100 * lo:.1f}, {100 * hi:.1f}]" and lo < 0.5 < hi
    assert row[6].startswith("50.0 [")  # IQM of (1, .5, .5, 0): the middle two
    assert row[7] == "1 × 4" and row[8] == "72.3"
    assert _row(md, "MT-ACT")[4] == "missing"
    assert "Power: 4 tasks × 1 seed(s) × 4 episodes per cell detect a difference of" in md


def test_missing_cells_show_missing_with_the_command(tmp_path):
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=128, episodes=2)
    md, _, _ = pt.render("libero90", tmp_path)
    assert _row(md, "CFM")[4] == "missing" and _row(md, "Discrete Policy", "VQ-based", "2.0")[4] == "missing"
    assert "`harness eval --suite metaworld-goal --method cfm`" in md
    assert "--method discrete_policy --cfg-weight 2" in md
    assert "harness eval --suite metaworld-goal --method vqactflow --cfg-weight 2 --critic-lambda 1 --train-critic" in md
    md, _, _ = pt.render("codebook", tmp_path)
    assert "--set tokenizer.codebook_size=512" in md


@pytest.mark.parametrize("how", ["no DONE", "rows dropped", "task missing"])
def test_partial_cells_show_partial_never_a_mean(tmp_path, how):
    kw = {"no DONE": dict(done=False), "rows dropped": dict(drop_rows=3), "task missing": dict(skip_tasks=TASKS[:1])}[how]
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=2.0, K=128, episodes=4, success=1.0, **kw)
    n = {"no DONE": 32, "rows dropped": 29, "task missing": 28}[how]
    md, _, csv_path = pt.render("libero90", tmp_path)
    row = _row(md, "VQActFlow", "VQ-based", "2.0", "0.0")
    assert row[4] == f"partial ({n}/32)" and row[5] == "–"
    with csv_path.open() as f:
        rec = [r for r in csv.DictReader(f) if r["CFG w"] == "2.0" and r["Method"] == "VQActFlow"][0]
    assert rec["status"] == "partial" and rec["success_pct"] == ""
    md, _, _ = pt.render("bimanual", tmp_path)
    row = _row(md, "VQActFlow", "4.0", "0.0")
    assert row[3] == "missing"  # no evaluation at w = 4 at all
    row = _row(md, "Discrete Policy", "1.0")
    assert row[3] == "missing"


def test_partial_task_in_per_task_table(tmp_path):
    write_eval(tmp_path, SUITE, "discrete_policy", TASKS, K=128, episodes=4, success=0.5, drop_rows=1)
    md, _, _ = pt.render("bimanual", tmp_path)
    row = _row(md, "Discrete Policy", "1.0", "–")
    assert row[3:3 + len(TASKS) - 1] == ["50.0"] * (len(TASKS) - 1)
    assert row[3 + len(TASKS) - 1] == "partial (3/4)" and row[3 + len(TASKS)] == "partial (31/32)"


def test_mismatched_fingerprints_refused_naming_the_field(tmp_path):
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=128, episodes=2)
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=2.0, K=128, episodes=2, fields={"train_steps": 500})
    with pytest.raises(TableError, match="train_steps: 300, 500"):
        pt.render("libero90", tmp_path)
    md, _, _ = pt.render("libero90", tmp_path, allow_mismatch=True)
    assert "Protocol mismatch allowed" in md and "train_steps" in md
    # a table that does not select the mismatched cell is unaffected
    md, _, _ = pt.render("g1", tmp_path)
    assert "mismatch" not in md


def test_open_K_takes_the_main_codebook_and_codebook_table_fixes_K(tmp_path):
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=128, episodes=2, success=1.0)
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, cfg_weight=2.0, K=128, episodes=2, success=1.0)
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=512, episodes=2, success=0.0)
    md, _, _ = pt.render("libero90", tmp_path)
    assert _row(md, "VQActFlow", "VQ-based", "1.0", "0.0")[4] == "100.0 ± 0.0"
    md, _, _ = pt.render("codebook", tmp_path)
    assert _row(md, "VQActFlow", "128")[2] == "100.0 ± 0.0" and _row(md, "VQActFlow", "512")[2] == "0.0 ± 0.0"
    assert _row(md, "VQActFlow", "256")[2] == "missing"


def test_g1_outcomes_count_failed_as_missed_grasp(tmp_path):
    oc = {0: "success", 1: "failed", 2: "missed_grasp", 3: "wrong_task"}
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=128, episodes=4, success=lambda t, e: e == 0,
               outcome=lambda t, e, ok: oc[e])
    md, _, _ = pt.render("g1", tmp_path)
    row = _row(md, "VQActFlow", "1")
    assert row[2:9] == ["25.0 ± 0.0", "23.8", "50.0 ± 0.0", "35.0", "25.0 ± 0.0", "41.3", "0.0 ± 0.0"]
    assert _row(md, "VQActFlow", "6")[2] == "missing"


def test_paper_column_is_plain_paper_on_the_papers_own_suite(tmp_path):
    tasks = make_suite("libero-90").task_ids  # the task list is embedded: LIBERO itself is not imported
    assert len(tasks) == 90
    write_eval(tmp_path / "all", "libero-90", "vqactflow", tasks, K=512, episodes=2)
    md, md_path, _ = pt.render("libero90", tmp_path / "all", suite="libero-90")
    assert md_path.name == "libero90-libero-90.md"
    assert "| paper |" in md and "paper (LIBERO-90)" not in md and "same suite" in md
    assert _row(md, "VQActFlow", "VQ-based", "1.0", "0.0")[4] == "50.0 ± 0.0"
    # two of the suite's 90 tasks are a partial cell, never a mean over what is there
    write_eval(tmp_path / "two", "libero-90", "vqactflow", tasks[:2], K=512, episodes=2)
    md, _, _ = pt.render("libero90", tmp_path / "two", suite="libero-90")
    assert _row(md, "VQActFlow", "VQ-based", "1.0", "0.0")[4] == "partial (4/180)"


def test_unknown_table_name_is_one_line_listing_the_tables(tmp_path):
    with pytest.raises(ValueError) as e:
        pt.render("libero-91", tmp_path)
    msg = str(e.value)
    assert "\n" not in msg and all(n in msg for n in ("libero90", "codebook", "g1", "bimanual", "latency"))
    assert {n for n, _ in pt.list_tables()} == {"libero-goal", "libero90", "codebook", "g1", "bimanual", "latency"}


def test_latency_reads_the_bench_csv_or_names_the_command(tmp_path):
    with pytest.raises(TableError, match="nothing to tabulate.*`harness bench latency --preset cpu`"):
        pt.render("latency", tmp_path)
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "latency-cpu.csv").write_text(
        "config,median_ms,p10_ms,p90_ms,ratio,device\nunguided,10.0,9.5,11.0,1.0,cpu\ncfg,18.0,17.0,19.0,1.8,cpu\n"
        "critic,14.0,13.0,15.0,1.4,cpu\ncfg+critic,22.0,21.0,24.0,2.2,cpu\n")
    md, _, csv_path = pt.render("latency", tmp_path)
    assert _row(md, "CFG + critic")[1:] == ["350.2", "2.26", "22.0 [21.0, 24.0]", "2.20"]
    assert "missing" not in md
    with pytest.raises(TableError, match="--preset paper"):
        pt.render("latency", tmp_path, preset="paper")


def test_cmd_table(grid, capsys):
    pt.cmd_table(argparse.Namespace(name="g1", suite=None, allow_mismatch=False, results=str(grid)))
    out = capsys.readouterr().out
    assert "Table III" in out and f"g1-{SUITE}.csv" in out


# ---- the paper's numbers -----------------------------------------------------------------------------
def _paper(name: str) -> list:
    return [r.get("paper") for r in pt.load_spec("tables", name)["rows"]]


def test_paper_numbers_in_the_specs_match_the_paper():
    assert _paper("libero90") == [72.4, 77.2, 24.1, 49.4, 60.3, 72.3, 74.3, 77.6, 80.5]
    assert _paper("codebook") == [62.6, 65.6, 72.3, 70.1]
    assert _paper("g1") == [{"success": 23.8, "missed_grasp": 35.0, "wrong_task": 41.3},
                            {"success": 57.5, "missed_grasp": 40.0, "wrong_task": 2.5}, None, None]
    assert _paper("bimanual") == [48.8, 61.3, 45.0, 60.0, 73.8, 77.5, None, None, None]  # + rows not in the paper
    assert _paper("latency") == [155.2, 288.9, 216.7, 350.2]
    sweep = {(r["select"]["method"], r["select"]["cfg_weight"]): r["paper"]
             for r in pt.load_spec("tables", "libero-goal")["rows"] if "paper" in r}
    assert sweep == {("vqactflow", 1.0): 73.0, ("vqactflow", 4.0): 81.0, ("vqactflow", 8.0): 63.0,
                     ("discrete_policy", 6.0): 61.5}
    spec = pt.load_spec("tables", "libero90")
    assert [(r["select"]["method"], r["select"].get("cfg_weight", 1.0), r["select"].get("critic_lambda", 0.0))
            for r in spec["rows"]][-4:] == [("vqactflow", 1.0, 0.0), ("vqactflow", 1.0, 1.0),
                                            ("vqactflow", 2.0, 0.0), ("vqactflow", 2.0, 1.0)]
    assert [r["select"]["K"] for r in pt.load_spec("tables", "codebook")["rows"]] == [128, 256, 512, 1024]


def test_bimanual_paper_averages_are_the_mean_of_the_per_task_numbers():
    for row in pt.load_spec("tables", "bimanual")["rows"]:
        if "paper" not in row:
            continue
        assert abs(sum(row["paper_tasks"]) / 4 - row["paper"]) <= 0.05 + 1e-9, row["label"]


@pytest.mark.skipif(not PAPER_TEX.exists(), reason="paper source not in this checkout")
def test_every_paper_number_in_the_specs_appears_in_the_paper_source():
    tex = PAPER_TEX.read_text()
    found = set(re.findall(r"\d+\.\d", tex))
    for name, _ in pt.list_tables():
        for row in pt.load_spec("tables", name)["rows"]:
            values = list(row.get("paper", {}).values()) if isinstance(row.get("paper"), dict) else [row.get("paper")]
            for v in values + row.get("paper_tasks", []):
                if v is not None:
                    assert f"{v:.1f}" in found, (name, row["label"], v)


def test_a_second_protocol_in_the_root_does_not_block_the_table(tmp_path):
    """Regression: a 5-episode quick-start beside a complete 3-episode grid used to make every table
    refuse (fingerprint mismatch); rows now come from the protocol that fills the most of them."""
    write_paper_grid(tmp_path, SUITE, TASKS, episodes=3)
    write_eval(tmp_path, SUITE, "vqactflow", TASKS, K=128, episodes=5, fields={"eval_episodes": 5})
    md, _, _ = pt.render("libero90", tmp_path)
    assert "evaluations of other protocols are not shown" in md and "mismatch" not in md
