"""The reproducibility check's comparison (harness/scale/repro.py): equal rows pass, a changed value, a
missing or extra row and a different software stack are each named in the diff."""
from __future__ import annotations

import pytest

from harness.scale.repro import ROW_COLUMNS, diff, write_reference


def _rows():
    base = {c: "" for c in ROW_COLUMNS}
    rows = []
    for task in ("a", "b"):
        for e in range(2):
            rows.append(base | {"suite": "s", "method": "vqactflow", "cfg_weight": "1.0", "critic_lambda": "0.0",
                                "K": "32", "train_seed": "0", "task": task, "episode": str(e), "success": "1",
                                "outcome": "success", "torch": "2.13.0+cpu", "cpu_kernels": "AVX2"})
    return {"s": rows}


def test_equal_rows_pass_and_every_kind_of_difference_is_named(tmp_path):
    write_reference(_rows(), tmp_path)
    assert diff(_rows(), tmp_path) == ([], 0)
    now = _rows()
    now["s"][1] = now["s"][1] | {"success": "0", "outcome": "timeout"}
    now["s"].pop(3)
    now["s"].append(now["s"][0] | {"task": "c"})
    for r in now["s"]:
        r["torch"] = "2.14.1"
    lines, total = diff(now, tmp_path)
    text = "\n".join(lines)
    assert total == 4
    assert "the reference was made with torch '2.13.0+cpu' (here '2.14.1')" in text
    assert "task=a episode=1: success '1' -> '0'; outcome 'success' -> 'timeout'" in text
    assert "'task': 'b', 'episode': '1'} is in the reference but was not produced" in text
    assert "'task': 'c', 'episode': '0'} was produced but is not in the reference" in text
    assert diff({}, tmp_path)[1] == 1 and "produced no rows" in diff({}, tmp_path)[0][0]


def test_each_cpu_family_has_its_own_reference_and_a_missing_one_is_a_one_line_error(tmp_path):
    """Measured 2026-12-17: on AMD EPYC machines (CI's and another) every one of the 184 rows differed
    from the Intel reference under the same pins and versions, and the 40 differences CI printed were
    identical on the two AMD machines.
    So the references are kept per CPU family, and the committed ones cover the families CI runs on."""
    from pathlib import Path

    from harness.scale.repro import (
        cpu_family,
        cpu_vendor,
        missing_reference,
        reference_folder,
        success_summary,
    )

    assert cpu_family("GenuineIntel") == "intel" and cpu_family("AuthenticAMD") == "amd"
    assert cpu_family("HygonGenuine") == "hygongenuine" and cpu_family("") == "unknown"
    committed = Path(__file__).resolve().parents[1] / "reference" / "repro"
    for family in ("intel", "amd"):
        folder = reference_folder(committed, family)
        assert folder == committed / family and sorted(p.name for p in folder.glob("*.csv")) == [
            "metaworld-goal.csv", "pointmass-goal.csv"]
    assert isinstance(cpu_vendor(), str)
    # a folder of CSVs given on purpose is used as it is
    write_reference(_rows(), tmp_path / "flat")
    assert reference_folder(tmp_path / "flat", "amd") == tmp_path / "flat"
    write_reference(_rows(), tmp_path / "root" / "intel")
    msg = missing_reference(reference_folder(tmp_path / "root", "amd"), "amd", tmp_path / "root")
    assert "no reference rows for amd CPUs" in msg and "there are for: intel" in msg
    assert "`.ci/repro --update`" in msg and "\n" not in msg
    mine = _rows()
    mine["s"][0] = mine["s"][0] | {"success": "0"}
    assert success_summary(mine, tmp_path / "root", "amd") == ["s: 3/4 successes here, 4/4 in the intel reference"]


def test_the_cli_stops_before_running_when_this_cpu_family_has_no_reference(tmp_path):
    import subprocess
    import sys

    (tmp_path / "refs").mkdir()
    p = subprocess.run([sys.executable, "-m", "harness.cli", "repro", "--reference", str(tmp_path / "refs"),
                        "--results", str(tmp_path / "runs")], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert "no reference rows for" in p.stderr and "`.ci/repro --update`" in p.stderr
    assert not (tmp_path / "runs").exists()  # nothing was trained


def _flip_success(ref, i: int) -> list[dict]:
    """Flip the success of row ``i`` of the reference file ``ref`` in place; returns the rows written."""
    import csv

    rows = list(csv.DictReader(ref.open()))
    rows[i]["success"] = str(1 - int(rows[i]["success"]))
    with ref.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return rows


def test_the_cli_fails_on_a_changed_row_and_update_round_trips(tiny_run, results_root, tmp_path, capsys):
    """`harness repro` end to end on a tiny plan whose policy is tiny_run's (so nothing trains): --update
    writes this family's reference, a rerun equals it (exit 0), and one changed value in the reference is a
    non-zero exit that names the episode and the column."""
    import shutil

    from harness.cli import main
    from harness.scale.repro import cpu_family, cpu_vendor
    from tests.conftest import TINY

    plan = tmp_path / "tiny.toml"
    plan.write_text("\n".join([
        'name = "repro-tiny"', 'suite = "pointmass-goal"', 'preset = "cpu"',
        "overrides = [" + ", ".join(f'"{o}"' for o in TINY + ["eval.episodes=2"]) + "]",
        "seeds = [0]", "jobs = 1", "latency_repeats = 0",
        "[[sweeps]]", 'name = "cfg"', 'methods = ["vqactflow"]', "weights = [1.0]", ""]))
    root = tmp_path / "root"
    shutil.copytree(results_root, root)
    args = ["repro", "--plan", str(plan), "--reference", str(tmp_path / "refs"), "--results", str(root), "--quiet"]
    assert main(args + ["--update"]) == 0
    ref = tmp_path / "refs" / cpu_family(cpu_vendor()) / "pointmass-goal.csv"
    written = ref.read_text()
    assert len(written.splitlines()) == 1 + 4 * 2  # a header and one row per episode
    capsys.readouterr()
    assert main(args) == 0
    assert "all 8 episode rows equal the reference" in capsys.readouterr().out
    assert ref.read_text() == written  # a comparison never rewrites the reference
    rows = _flip_success(ref, 3)
    assert main(args) != 0
    err = capsys.readouterr().err
    assert f"task={rows[3]['task']} episode={rows[3]['episode']}" in err and "success" in err
    assert "1 difference(s)" in err
    assert main(args + ["--update"]) == 0 and ref.read_text() == written  # --update restores it exactly
    # a PENDING file in the family's folder leaves that (suite, method)'s rows out of the comparison, says
    # so, and compares the rest; --update removes it
    rows = _flip_success(ref, 3)
    pending = ref.parent / "PENDING"
    pending.write_text("# why: a test\npointmass-goal vqactflow\n")
    capsys.readouterr()
    assert main(args) == 0
    out = capsys.readouterr()
    assert "NOT COMPARED" in out.err and "8 rows of vqactflow on pointmass-goal" in out.err and "why: a test" in out.err
    assert "all 0 episode rows equal" in out.out and "(8 pending rows not compared)" in out.out
    pending.write_text("pointmass-goal cfm\n")  # another method pending: vqactflow's changed row is compared
    assert main(args) != 0
    pending.write_text("pointmass-goal\n")
    with pytest.raises(SystemExit, match="PENDING:1: expected '<suite> <method>'"):
        main(args)
    assert main(args + ["--update"]) == 0 and ref.read_text() == written and not pending.exists()


def test_the_committed_references_hold_the_keys_the_code_computes_now():
    """Every committed reference row (of a (suite, method) not listed as PENDING) carries the training and
    evaluation keys this code computes for the repro plan's cells, without training anything. Regression:
    VQ-BeT's method version 2 (commit 3e8c2e4) moved its keys, and only CI's last phase, an hour in, found
    the stale reference rows; a key change now fails the default test run in a second, with the fix to run."""
    import csv
    from pathlib import Path

    from harness.scale.plans import eval_dir_of, load_plan, plan_cells
    from harness.scale.repro import PLAN, read_pending

    plan = load_plan(PLAN)
    computed = set()
    for pc in plan_cells(plan, plan["suite"]):
        ev = eval_dir_of(pc.cfg, Path("/nowhere"))
        computed.add((pc.cfg.data.suite, pc.cfg.method, ev.parent.parent.name, ev.name))
    committed = Path(__file__).resolve().parents[1] / "reference" / "repro"
    for family in ("intel", "amd"):
        pending, _ = read_pending(committed / family)
        referenced = set()
        for ref in sorted((committed / family).glob("*.csv")):
            with ref.open(newline="") as f:
                referenced |= {(r["suite"], r["method"], r["train_key"], r["eval_key"]) for r in csv.DictReader(f)}
        now = {k for k in computed if k[:2] not in pending}
        referenced = {k for k in referenced if k[:2] not in pending}
        assert referenced == now, (
            f"reference/repro/{family} holds keys the code no longer computes: stale {sorted(referenced - now)}, "
            f"new {sorted(now - referenced)}; a change that moves results must update the reference in the same "
            f"commit (`.ci/repro --update` on a machine of that family, else list '<suite> <method>' in its PENDING)")
