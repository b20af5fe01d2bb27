"""User-supplied LIBERO demonstrations (``data.demos``, docs/suites-libero.md "Recorded demonstrations"):
the default keys are unchanged, the files' content keys the data, the CLI reads them (observations
rebuilt in the simulator) and caches them, and bad input is one line.

The fixture writers are tests/test_libero.py's. Only ``test_cli_reads_user_demos`` needs LIBERO (it is
skipped cleanly without it); it builds one env and reuses it for the loader's reconstruction."""
from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

from harness.cli import main
from harness.protocol import store
from harness.protocol.config import PROTOCOL_VERSION, resolve, to_dict
from harness.stages.data import demo_cache_path
from harness.stages.pipeline import ensure_demos, method_class, recorded_demo_cache_path
from tests.conftest import TINY
from tests.test_libero import (
    BOWL_STOVE,
    GOAL,
    _env,
    _rand_demo,
    _record_rollout,
    _write_hdf5,
    _write_lerobot,
    model_xml,
    needs_h5py,
    needs_pyarrow,
)


def _cfg(demos: str = "", suite: str = "libero-goal", *extra: str):
    return resolve("cpu", suite=suite, overrides=[f"data.demos={demos}"] * bool(demos) + list(extra))


def _keys(cfg) -> tuple[str, str, str]:
    """(tokenizer key, training key, demo cache file name) of a config with recorded demos."""
    _layout, _files, digest = store.recorded_demos(cfg)
    return (store.key_of(store.tokenizer_preimage(cfg)), store.key_of(store.train_preimage(cfg, method_class(cfg))),
            recorded_demo_cache_path(store.cache_dir(store.results_root("r")), GOAL, digest, cfg.data.n_demos).name)


# ---- (a) the default keys are those of every existing results root ------------------------------------
def test_default_keys_are_unchanged():
    """Without data.demos the preimages' data entry is the [data] table as it was before the field existed
    (so every earlier tokenizer and training keeps its key): no ``demos`` or ``demos_digest`` entry."""
    cfg = resolve(None, suite="libero-goal")  # the defaults, no preset
    assert to_dict(cfg)["data"]["demos"] == ""
    # libero-goal's version 4 (its scripted demonstrators and demo starts, docs/suites-libero.md) is in the
    # key as every bumped suite version is (harness/protocol/store.py ``_data``); data.demos adds nothing
    # when unset
    before = {"suite": "libero-goal", "n_demos": 25, "demo_seed": 0, "horizon": 16, "val_every": 10,
              "suite_version": "4"}
    tok = store.tokenizer_preimage(cfg)
    d = to_dict(cfg)
    old_tokenizer = {k: v for k, v in d["tokenizer"].items() if k != "loss_scale"}  # a later field, out at its default
    assert tok == {"protocol": PROTOCOL_VERSION, "stage": "tokenizer", "data": before, "tokenizer": old_tokenizer,
                   "threads": 1}  # the preimage as harness/protocol/store.py computed it before data.demos
    for method in ("vqactflow", "cfm", "mtact"):
        c = resolve("cpu", method=method, suite="metaworld-goal")
        pre = store.train_preimage(c, method_class(c))
        assert pre["data"] == {k: v for k, v in to_dict(c)["data"].items() if k not in ("demos", "demo_noise", "demo_noise_until")}
        assert '"demos' not in store.canonical(pre) and '"demo_noise' not in store.canonical(pre)
    assert '"demos' not in store.canonical(store.tokenizer_preimage(resolve("cpu", suite="metaworld-goal")))


# ---- (c) the files' content keys the data ------------------------------------------------------------
@needs_h5py
def test_file_content_changes_the_keys_and_the_cache(tmp_path):
    (tmp_path / "a").mkdir()
    f = _write_hdf5(tmp_path / "a" / "stove.hdf5", [_rand_demo(6), _rand_demo(5, seed=1)])
    cfg = _cfg(str(f))
    tok, train, cache = _keys(cfg)
    default = _cfg()
    assert tok != store.key_of(store.tokenizer_preimage(default))
    assert store.tokenizer_preimage(cfg)["data"]["demos"] == str(f)
    assert len(store.train_preimage(cfg, method_class(cfg))["data"]["demos_digest"]) == 16
    assert "recorded" in cache and cache != demo_cache_path(tmp_path, GOAL, 25, 0).name  # never a scripted cache
    assert _keys(cfg) == (tok, train, cache)  # stable
    # the same bytes elsewhere: the same cache file (content-addressed), another key (the path is in it)
    (tmp_path / "b").mkdir()
    g = shutil.copy2(f, tmp_path / "b" / "stove.hdf5")
    tok_b, train_b, cache_b = _keys(_cfg(str(g)))
    assert cache_b == cache and tok_b != tok and train_b != train
    # other content of the same size (the mtime moved on, as after any write): every key changes
    st = os.stat(f)
    _write_hdf5(f, [_rand_demo(6, seed=7), _rand_demo(5, seed=1)])
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert os.stat(f).st_size == st.st_size
    tok2, train2, cache2 = _keys(cfg)
    assert tok2 != tok and train2 != train and cache2 != cache
    # a folder and a glob pattern of the same file read (and key) the same content
    assert store.recorded_demos(_cfg(str(tmp_path / "a")))[2] == store.recorded_demos(cfg)[2]
    assert store.recorded_demos(_cfg(str(tmp_path / "a" / "*.hdf5")))[1] == [f]


@needs_pyarrow
def test_lerobot_folder_content_keys_the_data(tmp_path):
    root = _write_lerobot(tmp_path / "lr", [(0, np.ones((4, 7)), np.zeros((4, 79)))])
    layout, files, digest = store.recorded_demos(_cfg(str(root)))
    assert layout == "lerobot" and files[0].name == "info.json" and files[-1].suffix == ".parquet"
    (root / "meta" / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": "turn on the stove"}) + "\n")
    assert store.recorded_demos(_cfg(str(root)))[2] != digest


# ---- (d) bad input is one line -----------------------------------------------------------------------
def _one_line_error(capsys, *argv) -> str:
    assert main(["demos", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("harness: error:")
    return err


def test_bad_demo_sources_are_one_line_errors(tmp_path, capsys):
    res = ["--results", str(tmp_path / "results")]
    missing = tmp_path / "nope" / "libero_goal"
    err = _one_line_error(capsys, *res, "--suite", "libero-goal", "--set", f"data.demos={missing}")
    assert str(missing) in err and "no such file or folder" in err and "data.demos" in err
    err = _one_line_error(capsys, *res, "--suite", "pointmass-goal", "--set", f"data.demos={tmp_path}")
    assert "data.demos" in err and "only LIBERO suites read recorded demos" in err
    err = _one_line_error(capsys, *res, "--suite", "libero-goal", "--set", f"data.demos={tmp_path}/*.hdf5")
    assert "no file or folder matches" in err
    (tmp_path / "empty").mkdir()
    err = _one_line_error(capsys, *res, "--suite", "libero-goal", "--set", f"data.demos={tmp_path / 'empty'}")
    assert "no *.hdf5 files" in err
    # proprioception needs files that hold it: scripted LIBERO demos record the state; pointmass has none
    err = _one_line_error(capsys, *res, "--suite", "libero-goal", "--set", "obs.mode=image+proprio")
    assert "obs.mode=image+proprio" in err and "data.demos=PATH" in err
    err = _one_line_error(capsys, *res, "--suite", "pointmass-goal", "--set", "obs.mode=proprio")
    assert "has no 'proprio' observation" in err


@needs_h5py
def test_a_bad_demo_file_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "garbage.hdf5").write_bytes(b"this is not hdf5" * 100)
    err = _one_line_error(capsys, "--results", str(tmp_path / "results"), "--suite", "libero-goal",
                          "--set", f"data.demos={tmp_path}")
    assert "garbage.hdf5: not a readable HDF5 file" in err


# ---- (b) the CLI reads them ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def libero():
    pytest.importorskip("libero")
    pytest.importorskip("robosuite")
    return {}  # task id -> env, kept for the module (never rebuilt)


@needs_h5py
@needs_pyarrow
def test_cli_reads_user_demos(libero, tmp_path, capsys, monkeypatch):
    """`harness demos --set data.demos=FILE` reads the file's demos (data.n_demos per task at most), with
    the observations the env produced, caches them under the content digest (a second call never
    touches the simulator), and `harness train` trains on them (the key names the files)."""
    from suites.libero import LiberoGoal, LiberoSuite

    env = _env(libero, GOAL, BOWL_STOVE, cameras=())
    seed, _ = GOAL.eval_init(BOWL_STOVE, 0)
    a = _record_rollout(env, seed, 2, steps=6)  # two rollouts with the same fixture poses (same seed)
    b = _record_rollout(env, seed, 3, steps=8)
    xml = model_xml(env)
    f = _write_hdf5(tmp_path / "stove.hdf5", [{"actions": r[2], "states": r[0]} for r in (a, b, a)], model_file=xml)
    built = []

    def make_env(self, task_id, cameras=(), image_size=None):  # the env above: one LIBERO build per test
        built.append(task_id)
        return env

    monkeypatch.setattr(LiberoSuite, "make_env", make_env)
    root = tmp_path / "results"
    args = ["--results", str(root), "--suite", "libero-goal", "--quiet", "--set", f"data.demos={f}",
            "--set", "data.n_demos=2"]
    assert main(["demos", *args]) == 0
    out = capsys.readouterr().out
    assert f"libero-goal v{LiberoGoal.version}: 2 demos (2 per task), 14 steps" in out and f"{BOWL_STOVE}" in out
    assert built == [BOWL_STOVE]
    cfg = _cfg(str(f), "libero-goal", "data.n_demos=2")
    suite, eps, _ = ensure_demos(cfg, root, progress=False)  # the cache: no simulator
    assert built == [BOWL_STOVE]
    assert recorded_demo_cache_path(store.cache_dir(root), suite, store.recorded_demos(cfg)[2], 2).is_file()
    assert [e.task_id for e in eps] == [BOWL_STOVE] * 2
    for e, (_, obs, acts) in zip(eps, (a, b)):
        np.testing.assert_array_equal(e.actions, acts.astype(np.float32))
        np.testing.assert_allclose(e.obs, obs, atol=1e-5)
    # a LeRobot folder with a MuJoCo-state column goes the same way
    lr = _write_lerobot(tmp_path / "lr", [(0, b[2], b[0])])
    assert main(["demos", *args[:-4], "--set", f"data.demos={lr}"]) == 0
    assert "1 demos (25 per task), 8 steps" in capsys.readouterr().out
    assert built == [BOWL_STOVE] * 2  # its own reconstruction (the env above again)
    # a tiny training on the recorded demos; its key's preimage names them
    train = [a for item in TINY + ["train.steps=2", "tokenizer.steps=2", "train.batch_size=8"]
             for a in ("--set", item)]
    assert main(["train", *train, *args]) == 0  # data.n_demos=2 (in args) over TINY's
    capsys.readouterr()
    c = resolve("cpu", suite="libero-goal", overrides=TINY + ["train.steps=2", "tokenizer.steps=2",
                                                             "train.batch_size=8", f"data.demos={f}", "data.n_demos=2"])
    run = store.run_dir(root, c, method_class(c))
    data = json.loads((run / "config.json").read_text())["data"]
    assert data["demos"] == str(f) and data["demos_digest"] == store.recorded_demos(c)[2]
    assert built == [BOWL_STOVE] * 2  # the training read the cache


# ---- LIBERO-90 coverage and the GPU recipe's dry run (no simulator) ----------------------------------
L90_TASKS = ("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet", "KITCHEN_SCENE1_put_the_black_bowl_on_the_plate",
             "KITCHEN_SCENE3_put_the_frying_pan_on_the_stove", "KITCHEN_SCENE3_turn_on_the_stove")


def test_libero90_table_reports_the_tasks_recorded_demos_cover(tmp_path, capsys):
    """Table I's nine cells evaluated on the four tasks two scenes' recorded demos cover (their fingerprint
    lists them, ``eval_tasks``, as a recorded-demo evaluation writes it): `harness table libero90` averages
    over exactly those tasks and says "Coverage: 4 of 90". A scripted-demo cell beside them has another
    fingerprint: the table refuses it, and --allow-mismatch tabulates it with a footnote."""
    from tests.fixtures.rows import write_eval

    root = tmp_path / "results"
    rates = dict(zip(L90_TASKS, (1.0, 0.5, 0.5, 0.0)))  # mean 50 % over the four (2.2 % if over 90)
    fields = {"eval_tasks": list(L90_TASKS), "data": {"n_demos": 50, "demo_seed": 0, "hash": "recorded"}}
    for method, w, lam in (("mtact", 1, 0), ("cfm", 1, 0), ("vqbet", 1, 0), ("discrete_policy", 1, 0),
                           ("discrete_policy", 2, 0), ("vqactflow", 1, 0), ("vqactflow", 1, 1), ("vqactflow", 2, 0),
                           ("vqactflow", 2, 1)):
        write_eval(root, "libero-90", method, L90_TASKS, cfg_weight=w, critic_lambda=lam,
                   K=128 if method in ("vqactflow", "discrete_policy", "vqbet") else "", success=rates, fields=fields)
    assert main(["table", "libero90", "--suite", "libero-90", "--results", str(root)]) == 0
    out = capsys.readouterr().out
    assert "Coverage: 4 of 90 tasks of libero-90; the recorded demos (data.demos) cover only these" in out
    assert "| MT-ACT | Continuous | – | – | 50.0 ± 35.4" in out and "| partial" not in out
    assert "mean over the 4 tasks" in out
    # a scripted-demo MT-ACT cell (every task: another fingerprint) in place of the recorded one
    import shutil

    for d in (root / "runs" / "libero-90" / "mtact").iterdir():
        shutil.rmtree(d)
    scripted = {"data": {"n_demos": 25, "demo_seed": 0, "hash": "scripted"}}
    write_eval(root, "libero-90", "mtact", L90_TASKS + ("KITCHEN_SCENE2_open_the_top_drawer_of_the_cabinet",),
               success=1.0, fields=scripted)
    assert main(["table", "libero90", "--suite", "libero-90", "--results", str(root)]) == 2
    assert "cells were run under different protocols" in capsys.readouterr().err
    assert main(["table", "libero90", "--suite", "libero-90", "--results", str(root), "--allow-mismatch"]) == 0
    out = capsys.readouterr().out
    assert "Protocol mismatch allowed" in out and "Coverage differs between rows" in out


@needs_h5py
def test_gpu_recipe_dry_run_prints_gpu_hours(tmp_path, capsys):
    """docs/suites-libero.md's GPU recipe: `harness reproduce --plan paper --suite libero-goal --set
    data.demos=... --set obs.mode=image+proprio --dry-run --costs ...` plans every cell (keyed by the
    files' content) and prints its GPU-hours without training anything."""
    from pathlib import Path

    f = _write_hdf5(tmp_path / "stove.hdf5", [_rand_demo(6)])
    costs = Path(__file__).resolve().parents[1] / "harness" / "specs" / "costs" / "gpu-default.json"
    args = ["reproduce", "--plan", "paper", "--suite", "libero-goal", "--results", str(tmp_path / "r"),
            "--set", f"data.demos={f}", "--set", "obs.mode=image+proprio", "--set", "train.device=cuda",
            "--set", "eval.device=cuda", "--dry-run", "--costs", str(costs)]
    assert main(args) == 0
    cap = capsys.readouterr()
    text = cap.out + cap.err
    assert "GPU-hours" in text and "200 episodes" in text  # 20 per task (the paper's) x 10 tasks
    assert not (tmp_path / "r" / "runs").exists()  # nothing trained
