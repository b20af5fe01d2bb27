"""The Ray backend (``--backend ray``) on a local 2-CPU Ray: the same rows and table as the local
backend, and a Ray worker killed mid-shard loses and duplicates no row (docs/scale.md)."""
from __future__ import annotations

import os
import shutil
import signal
import threading
import time

import pytest

from harness.cli import main
from harness.stages.evaluator import TIMING_COLUMNS, read_rows
from tests.conftest import tiny_args

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")


@pytest.fixture(scope="module")
def local_ray():
    from harness.scale.backends import RayBackend

    backend = RayBackend(None, None)  # a local Ray with this machine's cores (2 on CI)
    yield backend
    backend.close()


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def _sweep_rows(root, out_text):
    evals = sorted(root.glob("runs/pointmass-goal/vqactflow/*/eval/*/episodes.csv"))
    return {p.parent.name: _strip(read_rows(p)) for p in evals}


def test_a_sweep_on_ray_gives_the_local_backends_rows_and_table(tiny_run, results_root, tmp_path, capsys, local_ray):
    args = ["sweep", "cfg", "--methods", "vqactflow", "--weights", "1,2", *tiny_args("eval.episodes=3")]
    ray_root = tmp_path / "ray"
    shutil.copytree(results_root, ray_root, ignore=shutil.ignore_patterns("eval"))  # the trained policy only
    capsys.readouterr()
    assert main([*args, "--results", str(results_root)]) == 0
    local_table = capsys.readouterr().out
    assert main([*args, "--results", str(ray_root), "--backend", "ray", "--shard-episodes", "4"]) == 0
    ray_table = capsys.readouterr().out
    assert "| vqactflow w=2 |" in ray_table and ray_table == local_table
    local, on_ray = _sweep_rows(results_root, local_table), _sweep_rows(ray_root, ray_table)
    assert set(on_ray) <= set(local) and len(on_ray) == 2
    for key, rows in on_ray.items():
        assert rows == local[key] and len(rows) == 4 * 3
    assert not list(ray_root.glob("runs/*/*/*/eval/*/shards"))  # merged and cleaned up
    # a finished cell is a cache hit on either backend
    assert main([*args, "--results", str(ray_root), "--backend", "ray"]) == 0
    assert capsys.readouterr().out == local_table


def test_a_killed_ray_worker_loses_and_duplicates_no_row(tiny_run, tmp_path, local_ray):
    from harness.scale.backends import ATTEMPTS, RayBackend
    from harness.scale.sweeps import Cell
    from harness.stages.evaluator import evaluate
    from tests.test_evaluator import _cfg

    cfg = _cfg(episodes=10, workers=1)
    reference = _strip(read_rows(evaluate(tiny_run, cfg, progress=False) / "episodes.csv"))
    root = tmp_path / "kill"
    run = root / tiny_run.relative_to(tiny_run.parents[3])
    shutil.copytree(tiny_run, run, ignore=shutil.ignore_patterns("eval"))
    backend = RayBackend(None, root, shard_episodes=40)  # one shard of 40 episodes: one worker to kill
    out: list = []
    worker = threading.Thread(target=lambda: out.extend(backend.evaluate([(Cell("vqactflow", ()), cfg, run, None,
                                                                          False, False)], progress=False)))
    worker.start()
    deadline, killed = time.time() + 120, None
    while time.time() < deadline and killed is None and worker.is_alive():
        for shard in run.glob("eval/*/shards/*.csv"):
            log = shard.parents[1] / ATTEMPTS
            if len(read_rows(shard)) >= 2 and log.exists():
                killed = int(log.read_text().split("pid=")[1].split()[0])
                os.kill(killed, signal.SIGKILL)  # the Ray worker process running the shard, mid-shard
                break
        time.sleep(0.01)
    worker.join(timeout=300)
    assert killed is not None, "the shard finished before it could be killed: make it longer"
    (_, eval_dir), = out
    attempts = (eval_dir / ATTEMPTS).read_text().splitlines()
    assert len(attempts) == 2 and f"pid={killed}" in attempts[0]  # retried once, by another worker
    assert _strip(read_rows(eval_dir / "episodes.csv")) == reference  # nothing lost, nothing duplicated
    assert (eval_dir / "DONE").exists()


def test_the_results_root_must_be_shared_with_every_node(tmp_path, local_ray, monkeypatch):
    from harness.scale import backends

    assert backends._probe(str(tmp_path / "absent"), "x") == os.uname().nodename
    monkeypatch.setattr(backends, "_probe", _blind_probe)
    with pytest.raises(backends.BackendError, match="not shared with Ray node"):
        local_ray.check_shared(tmp_path)


def _blind_probe(path: str, token: str) -> str:
    return "node-b"


def test_ray_errors_are_one_line(tmp_path, capsys):
    assert main(["sweep", "cfg", "--results", str(tmp_path), "--ray-address", "localhost:1"]) == 2
    assert "--ray-address needs --backend ray" in capsys.readouterr().err
