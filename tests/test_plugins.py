"""Bring your own method: the example plugin (examples/my_policy) installed into a folder on the path
appears in `harness methods`, trains and evaluates through the CLI with no edit to the harness; a
broken plugin is a one-line error that names its package."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pip_install(src: Path, target: Path) -> None:
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(src)], check=True, capture_output=True, timeout=300)


def _harness(args, path: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(path), str(ROOT)]), MUJOCO_GL="egl")
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    _pip_install(ROOT / "examples" / "my_policy", target)
    return target


def test_the_example_plugin_is_listed_trained_and_evaluated(site, tmp_path):
    out = _harness(["methods"], site, tmp_path)
    assert out.returncode == 0, out.stderr
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("my-policy")]
    assert line and "deterministic MLP chunk policy (behaviour cloning, L2) (plugin from my-policy 0.1.0)" in line[0]
    sets = ["train.steps=300", "train.lr=1e-3", "model.d_model=64", "eval.episodes=5", "data.n_demos=10"]
    args = ["eval", "--method", "my-policy", "--suite", "pointmass-goal", "--quiet", "--results", str(tmp_path / "r")]
    for s in sets:
        args += ["--set", s]
    out = _harness(args, site, tmp_path)
    assert out.returncode == 0, out.stderr
    rows = list((tmp_path / "r" / "runs" / "pointmass-goal" / "my-policy").glob("*/eval/*/episodes.csv"))
    assert len(rows) == 1 and len(rows[0].read_text().splitlines()) == 1 + 4 * 5
    assert "mean ± std (tasks)" in out.stdout
    # the same matched protocol as a built-in method: CFG is refused for a method without it
    out = _harness(args + ["--cfg-weight", "2"], site, tmp_path)
    assert out.returncode == 2 and "no classifier-free guidance" in out.stderr


@pytest.mark.parametrize("broken, message", [
    ("no_such_module:Thing", "failed to import no_such_module:Thing: ModuleNotFoundError"),
    ("json:dumps", "json:dumps is not a subclass of methods.base.Method"),
])
def test_a_broken_plugin_is_one_line_naming_its_package(tmp_path, broken, message):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "pyproject.toml").write_text(
        '[build-system]\nrequires = ["setuptools>=61"]\nbuild-backend = "setuptools.build_meta"\n'
        '[project]\nname = "broken-plugin"\nversion = "0.3"\n[tool.setuptools]\npy-modules = []\n'
        f'[project.entry-points."harness.methods"]\nbad = "{broken}"\n')
    site = tmp_path / "site"
    _pip_install(pkg, site)
    out = _harness(["methods"], site, tmp_path)
    err = out.stderr.strip()
    assert out.returncode == 2 and "Traceback" not in err and err.count("\n") == 0, err
    assert "method plugin 'bad' from broken-plugin 0.3" in err and message in err
    assert "vqactflow" in out.stdout  # the built-in methods are still listed
