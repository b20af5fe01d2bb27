"""CI checks README's path (.ci/readme, .ci/extras, .github/workflows/ci.yml): the commands CI runs are read
from README.md, the GitHub workflow is valid and runs the same scripts, and the skip accounting turns a skip
into a failure where CI says so. Each check here fails when the behaviour it names breaks: a README whose
blocks move, a workflow with an unknown key, a phase-2 skip that is not on the allow-list."""
from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORKFLOW = ROOT / ".github" / "workflows" / "ci.yml"


def _readme_commands():
    spec = importlib.util.spec_from_file_location("readme_commands", ROOT / ".ci" / "readme_commands.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_ci_reads_readmes_commands_and_runs_them_verbatim():
    rc = _readme_commands()
    got = rc.commands((ROOT / "README.md").read_text())
    readme = (ROOT / "README.md").read_text()
    # the install part is README's first command up to its harness step, character for character
    first = next(ln for ln in readme.splitlines() if ln.startswith("python3 -m venv .venv"))
    assert first.startswith(got["install"] + " && .venv/bin/harness reproduce")
    assert "pip install" in got["install"] and ".[metaworld,record,test]" in got["install"]
    assert got["test"] == ".venv/bin/python -m pytest -q" and got["test"] in readme
    assert {e for e in got["extras"] if "[" in e} == {e for e in got["extras"]}  # each installs an extra
    assert any(".[libero]" in e for e in got["extras"]) and any(".[ray]" in e for e in got["extras"])
    assert all("#" not in e for e in got["extras"])  # README's trailing comments are not part of the command
    # phase 1 and 2 take their commands from that parser, and .ci/run is the three scripts in order
    assert "readme_commands.py install" in (ROOT / ".ci" / "readme").read_text()
    assert "readme_commands.py extras" in (ROOT / ".ci" / "extras").read_text()
    run = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.startswith(".ci/")]
    assert run == [".ci/readme", ".ci/extras", ".ci/repro --quiet"]


def test_a_readme_without_its_blocks_is_a_one_line_error():
    rc = _readme_commands()
    with pytest.raises(SystemExit, match="no ```bash block under '## Reproduce'"):
        rc.commands("# title\n\nno blocks\n")
    with pytest.raises(SystemExit, match="no install step"):
        rc.commands("## Reproduce\n```bash\n.venv/bin/harness reproduce\n```\n## Tests\n```bash\npytest\n```\n")


def _lint(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.github-workflows",
                           str(path)], capture_output=True, text=True, timeout=120)


def test_the_github_workflow_is_valid_and_runs_the_ci_scripts(tmp_path):
    pytest.importorskip("check_jsonschema", reason="the test extra installs check-jsonschema")
    lint = _lint(WORKFLOW)
    assert lint.returncode == 0, lint.stdout + lint.stderr
    runs = re.findall(r"^\s+run: (.+)$", WORKFLOW.read_text(), flags=re.M)
    assert [r for r in runs if r.startswith(".ci/")] == [".ci/readme", ".ci/extras", ".ci/repro --quiet"]
    # the linter rejects what GitHub would: an unknown key in a job
    broken = tmp_path / "ci.yml"
    broken.write_text(WORKFLOW.read_text().replace("    steps:", "    stepz:"))
    bad = _lint(broken)
    assert bad.returncode != 0 and "stepz" in bad.stdout


PROBE = '''
import pytest
needs = pytest.importorskip("{module}")
def test_runs():
    assert True
def test_skips():
    pytest.skip("no simulator here")
'''


def _pytest(tmp_path, env: dict, module: str = "json") -> subprocess.CompletedProcess:
    (tmp_path / "test_probe.py").write_text(PROBE.format(module=module))
    (tmp_path / "test_plain.py").write_text("def test_plain():\n    assert True\n")
    base = {k: v for k, v in os.environ.items() if not k.startswith("HARNESS_") and k != "PYTEST_ADDOPTS"}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "tests.ci_plugin", "-p", "no:cacheprovider",
                           "-n", "0", "-o", "addopts=", "--rootdir", str(tmp_path), str(tmp_path)],
                          cwd=tmp_path, env={**base, **env, "PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=120)


def test_phase_one_logs_its_skips_and_phase_two_fails_on_them(tmp_path):
    log = tmp_path / "skips.txt"
    one = _pytest(tmp_path, {"HARNESS_SKIP_LOG": str(log)})
    assert one.returncode == 0, one.stdout
    assert log.read_text().splitlines() == ["test_probe.py::test_skips"]
    # a module skipped at collection (its import missing) is logged as its file
    log.unlink()
    assert _pytest(tmp_path, {"HARNESS_SKIP_LOG": str(log)}, module="no_such_module_here").returncode == 0
    assert log.read_text().splitlines() == ["test_probe.py"]
    # phase 2: a skip is a failure, a collection skip too, with the way out in the message
    two = _pytest(tmp_path, {"HARNESS_FAIL_ON_SKIP": "1"})
    assert two.returncode == 1 and "1 failed, 2 passed" in two.stdout and ".ci/allowed-skips" in two.stdout
    coll = _pytest(tmp_path, {"HARNESS_FAIL_ON_SKIP": "1"}, module="no_such_module_here")
    assert coll.returncode != 0 and "no_such_module_here" in coll.stdout
    # ... unless the allow-list names it
    allow = tmp_path / "allowed"
    allow.write_text("test_probe.py::test_skips   # a CI machine has no simulator\n")
    ok = _pytest(tmp_path, {"HARNESS_FAIL_ON_SKIP": "1", "HARNESS_ALLOWED_SKIPS": str(allow)})
    assert ok.returncode == 0 and "2 passed, 1 skipped" in ok.stdout


def test_the_allow_list_names_real_tests_with_reasons():
    lines = [ln for ln in (ROOT / ".ci" / "allowed-skips").read_text().splitlines() if ln and not ln.startswith("#")]
    for ln in lines:
        nodeid, _, why = ln.partition("#")
        path, _, name = nodeid.strip().partition("::")
        assert why.strip(), f"{ln!r}: say why a CI machine cannot have it"
        assert (ROOT / path).exists() and (not name or f"def {name.split('[')[0]}(" in (ROOT / path).read_text()), ln
