"""`harness report`: a static page with every table and figure, loaded in headless Chromium (Debian's
package, installed by .ci/run); checks from the DOM that the tables are there and no image is broken."""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from harness.cli import main
from harness.protocol.registry import make_suite
from tests.fixtures.rows import write_paper_grid

# Debian's chromium (this project's machines), or the Google Chrome that GitHub's Ubuntu runners ship
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--virtual-time-budget=5000"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report-root")
    write_paper_grid(root, "metaworld-goal", make_suite("metaworld-goal").task_ids, episodes=4)
    assert main(["report", "--results", str(root)]) == 0
    return root, root / "report" / "index.html"


def test_the_page_holds_every_table_and_figure_with_working_links(report):
    root, page = report
    text = page.read_text()
    for title in ("Every cell, per task", "Table I ", "Table II ", "Table III ", "Table IV ", "Fig. 2"):
        assert title in text, title
    srcs = re.findall(r"<img src='([^']+)'", text)
    assert len(srcs) == 4 and all((page.parent / s).resolve().is_file() for s in srcs)
    assert "protocol fingerprint" in text and "Power:" in text


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium; .ci/run installs it)")
def test_the_page_renders_in_headless_chromium_with_no_broken_image(report, tmp_path):
    _, page = report
    out = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120)
    dom = out.stdout
    body = re.search(r"<body[^>]*>", dom)
    assert body, out.stderr[-2000:]
    assert 'data-broken-images="0"' in body.group(0) and 'data-images="4"' in body.group(0), body.group(0)
    assert dom.count("<table>") >= 6 and "VQActFlow" in dom
