"""The reproducibility check's comparison (harness/repro.py): equal rows pass, a changed value, a
missing or extra row and a different software stack are each named in the diff."""
from __future__ import annotations

from harness.repro import ROW_COLUMNS, diff, write_reference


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


def test_a_non_intel_cpu_is_named_when_rows_differ():
    """Measured 2026-12-17: on an AMD EPYC every one of the 184 reference rows differed, at the commit the
    reference passed CI with, under the same pins and versions: the note says why."""
    from harness.repro import cpu_vendor, vendor_note

    assert vendor_note("GenuineIntel") == "" and vendor_note("") == ""
    note = vendor_note("AuthenticAMD")
    assert "AuthenticAMD" in note and "across Intel CPUs" in note and "\n" not in note
    assert isinstance(cpu_vendor(), str)
