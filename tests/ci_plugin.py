"""CI's skip accounting, a pytest plugin (tests/conftest.py loads it; .ci/readme and .ci/extras use it).

HARNESS_SKIP_LOG=FILE: the id of every skipped test (a module skipped at collection: its file) is appended
to FILE, so CI's phase 2 reruns exactly those once the extras are installed. HARNESS_FAIL_ON_SKIP=1: a skip
is a failure, unless its id starts with an entry of the allow-list (HARNESS_ALLOWED_SKIPS, by default
.ci/allowed-skips; one id or prefix a line, with the reason after a ``#``)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ALLOWED_SKIPS = Path(__file__).resolve().parents[1] / ".ci" / "allowed-skips"


def allowed_skips() -> list[str]:
    path = Path(os.environ.get("HARNESS_ALLOWED_SKIPS") or ALLOWED_SKIPS)
    if not path.exists():
        return []
    return [ln.split("#", 1)[0].strip() for ln in path.read_text().splitlines() if ln.split("#", 1)[0].strip()]


def _skip_is_failure(nodeid: str) -> bool:
    return os.environ.get("HARNESS_FAIL_ON_SKIP") == "1" and not any(nodeid.startswith(a) for a in allowed_skips())


def _as_failure(report, what: str) -> None:
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    report.outcome = "failed"
    report.longrepr = (f"{what} {report.nodeid} was skipped ({reason}), and here a skip is a failure "
                       f"(HARNESS_FAIL_ON_SKIP=1): install what it needs, or list it in .ci/allowed-skips with why")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail") and _skip_is_failure(report.nodeid):
        _as_failure(report, "test")


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and _skip_is_failure(report.nodeid):
        _as_failure(report, "module")


def _log_skip(report) -> None:
    path = os.environ.get("HARNESS_SKIP_LOG")
    if path and report.skipped and not hasattr(report, "wasxfail") and report.nodeid:
        with open(path, "a") as f:
            f.write(report.nodeid + "\n")


_CONFIG: dict = {}


def pytest_configure(config):
    _CONFIG["config"] = config


def _controller() -> bool:
    """Not an xdist worker: the controller receives every worker's test and skipped-collection reports."""
    return not hasattr(_CONFIG.get("config"), "workerinput")


def pytest_runtest_logreport(report):
    if _controller():
        _log_skip(report)


def pytest_collectreport(report):
    if _controller():
        _log_skip(report)
