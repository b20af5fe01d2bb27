"""The matched protocol: fingerprint fields computed from the real data, thread counts in the keys,
CFG acting on a trained model's code probabilities, training seeds pooled into cells."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from harness.analysis.tables import TableError, check_fingerprints, collect
from harness.protocol import store
from harness.protocol.config import resolve
from harness.protocol.registry import make_suite
from harness.stages.evaluator import init_states_digest
from harness.stages.pipeline import build_data, data_digests, method_class
from tests.conftest import TINY
from tests.fixtures.rows import default_fields, write_eval

SUITE = make_suite("pointmass-goal")


def _cfg(*extra):
    return resolve("cpu", suite="pointmass-goal", overrides=TINY + list(extra))


def _fields(root, *extra, version: str = "1"):
    cfg = _cfg(*extra)
    data = build_data(cfg, root, progress=False)
    return store.fingerprint_fields(cfg, version, data.digests, init_states_digest(SUITE, cfg.eval.episodes))


def test_fixture_fields_have_the_real_keys(results_root):
    assert set(default_fields("pointmass-goal", 4)) == set(_fields(results_root))


# each matched-protocol field of DESIGN.md §5, changed alone: (override, fingerprint keys that must change)
CHANGES = [
    ("data.n_demos=21", {"data", "split", "normalisation"}),
    ("data.demo_seed=1", {"data", "normalisation"}),
    ("data.val_every=5", {"split", "normalisation"}),
    ("train.steps=1300", {"train_steps"}),
    ("train.batch_size=32", {"batch_size"}),
    ("eval.seed=1", {"eval_seed"}),
    ("data.horizon=8", {"horizon"}),
    ("eval.n_exec=4", {"n_exec"}),
    ("eval.episodes=11", {"eval_episodes", "init_states"}),
]


@pytest.mark.parametrize("override, keys", CHANGES, ids=[c[0] for c in CHANGES])
def test_every_protocol_field_changes_the_fingerprint_and_a_table_refuses(results_root, tmp_path, override, keys):
    base = _fields(results_root)
    other = _fields(results_root, override)
    changed = {k for k in base if base[k] != other[k]}
    assert keys <= changed, (override, changed)
    assert store.key_of(base) != store.key_of(other)
    write_eval(tmp_path, "pointmass-goal", "vqactflow", SUITE.task_ids, K=32, fields=base)
    write_eval(tmp_path, "pointmass-goal", "discrete_policy", SUITE.task_ids, K=32, fields=other)
    with pytest.raises(TableError) as err:
        check_fingerprints(collect(tmp_path, "pointmass-goal"), allow_mismatch=False)
    assert all(k in str(err.value) for k in keys) and "\n" not in str(err.value)


def test_temporal_ensembling_text_encoder_and_init_states_are_fingerprinted(results_root):
    base = _fields(results_root, "eval.n_exec=1")
    assert _fields(results_root, "eval.n_exec=1", "eval.temporal_ensemble=0.01")["temporal_ensemble"] == 0.01
    # a suite whose initial states change (its version is part of every start) changes init_states
    assert _fields(results_root, "eval.n_exec=1", version="2")["suite_version"] != base["suite_version"]

    class Moved(type(SUITE)):
        version = "9"
    assert init_states_digest(Moved(), 10) != init_states_digest(SUITE, 10)
    # the text field hashes the embeddings actually used, not only the encoder's name
    cfg = _cfg()
    data = build_data(cfg, results_root, progress=False)
    from harness.stages.data import split_episodes
    from harness.stages.pipeline import ensure_demos

    _, episodes, _ = ensure_demos(cfg, results_root, progress=False)
    train_eps, _ = split_episodes(episodes, cfg.data.val_every)
    same = data_digests(episodes, train_eps, data.norm, data.text)
    assert same == data.digests
    assert data_digests(episodes, train_eps, data.norm, data.text + 1e-3)["text"] != data.digests["text"]


def test_normalisation_entry_is_a_hash_of_the_real_statistics(results_root):
    """Regression: the normalisation field was the fixed string 'obs-zscore/act-minmax'."""
    cfg = _cfg()
    data = build_data(cfg, results_root, progress=False)
    n = data.norm
    assert data.digests["normalisation"] == store.digest(n.obs_mean, n.obs_std, n.act_min, n.act_max)
    shifted = dataclasses.replace(n, obs_mean=n.obs_mean + np.float32(1e-3))
    assert store.digest(shifted.obs_mean, n.obs_std, n.act_min, n.act_max) != data.digests["normalisation"]


def test_training_seed_sets_must_agree(tmp_path):
    """Cells pool their seeds; two cells with different seed sets are not compared."""
    for s in (0, 1, 2):
        write_eval(tmp_path, "pointmass-goal", "vqactflow", SUITE.task_ids, K=32, seed=s)
    for s in (0, 1):
        write_eval(tmp_path, "pointmass-goal", "discrete_policy", SUITE.task_ids, K=32, seed=s)
    cells = collect(tmp_path, "pointmass-goal")
    assert sorted(len(c.evals) for c in cells) == [2, 3]
    assert {c.fingerprint for c in cells} == {cells[0].fingerprint}  # same protocol, different seeds
    with pytest.raises(TableError, match="train_seeds"):
        check_fingerprints(cells, allow_mismatch=False)
    assert "train_seeds" in check_fingerprints(cells, allow_mismatch=True)


def test_seeds_of_a_cell_pool_into_one_score_matrix(tmp_path):
    for s in (0, 1):
        write_eval(tmp_path, "pointmass-goal", "vqactflow", SUITE.task_ids, K=32, seed=s, episodes=4,
                   success=lambda t, e, seed: e < (1 if seed == 0 else 3))
    (cell,) = collect(tmp_path, "pointmass-goal")
    rates, n = cell.scores(SUITE.task_ids)
    assert cell.seeds == (0, 1) and rates.shape == (2, 4) and (n == 4).all()
    assert np.allclose(rates[0], 0.25) and np.allclose(rates[1], 0.75)
    assert cell.task_success(SUITE.task_ids[0]) == (4, 8)


# ---- thread counts ----------------------------------------------------------------------------------
def test_the_seeds_of_a_critic_cell_share_its_cell_key(tmp_path):
    """Regression: the cell key kept the evaluation's per-seed critic key, so a critic cell evaluated at
    seeds 0, 1, 2 showed as three cells of one seed each. Its critic settings still count."""
    from harness.analysis.tables import _cell_key
    from harness.protocol import store

    def keys(seed, critic_steps=1500):
        train = {"method": "vqactflow", "train": {"seed": seed, "steps": 3000}, "tokenizer": {"seed": seed}}
        critic = {"stage": "critic", "critic": {"seed": seed, "steps": critic_steps}, "train_key": f"t{seed}"}
        ev = {"protocol": 2, "train_key": f"t{seed}", "step": 3000, "eval": {"cfg_weight": 2.0, "critic_lambda": 1.0},
              "critic": store.key_of(critic)}
        return train, ev, critic

    assert store.cell_key(*keys(0)) == store.cell_key(*keys(1)) == store.cell_key(*keys(2))
    assert store.cell_key(*keys(0)) != store.cell_key(*keys(0, critic_steps=800))
    # an evaluation written with the old key gets the right one back from its run's and critic's configs
    train, ev, critic = keys(1)
    run = tmp_path / "runs" / "s" / "vqactflow" / "t1"
    (run / "critics" / ev["critic"]).mkdir(parents=True)
    (run / "eval" / "e").mkdir(parents=True)
    store.write_json(run / "config.json", train | {"resolved": {}})
    store.write_json(run / "critics" / ev["critic"] / "config.json", critic)
    meta = ev | {"cell_key": "old-per-seed-key", "fingerprint": "f", "fingerprint_fields": {}}
    assert _cell_key(meta, run / "eval" / "e") == store.cell_key(*keys(0))


def test_thread_counts_are_in_the_keys():
    """Regression: a policy trained with 1 and with 2 torch threads differs in its last bits, but the
    thread count was in no key, so a cell's number depended on which checkpoint the root held."""
    one, two = _cfg("train.threads=1"), _cfg("train.threads=2")
    cls = method_class(one)
    assert store.run_dir(store.results_root("r"), one, cls) != store.run_dir(store.results_root("r"), two, cls)
    assert store.tokenizer_dir(store.results_root("r"), one) != store.tokenizer_dir(store.results_root("r"), two)
    e1, e2 = _cfg("eval.threads=1"), _cfg("eval.threads=2")
    assert store.eval_preimage(e1, "k", "1", 1) != store.eval_preimage(e2, "k", "1", 1)
    assert store.eval_preimage(_cfg("eval.workers=2"), "k", "1", 1) == store.eval_preimage(e1, "k", "1", 1)
    with pytest.raises(Exception, match="train.threads=0"):
        _cfg("train.threads=0")  # no machine-dependent "all cores"


def test_parallel_sweeps_keep_the_configured_thread_count(tmp_path):
    """Regression: sweeps with --jobs > 1 trained with 1 thread into a directory keyed by another count.
    Also: --jobs 2 gives the weights of a serial run."""
    from harness.scale.sweeps import prepare

    cfgs = [_cfg("train.steps=12", "tokenizer.steps=4", "train.threads=2", f"train.seed={s}") for s in (0, 1)]
    runs = prepare(cfgs, tmp_path / "parallel", jobs=2, progress=False)
    for cfg, (run, _) in zip(cfgs, runs):
        assert run == store.run_dir(tmp_path / "parallel", cfg, method_class(cfg))
        assert json.loads((run / "config.json").read_text())["resolved"]["train"]["threads"] == 2
    # and the two trainings in parallel processes give the weights of the same two trained one after another
    serial = prepare(cfgs, tmp_path / "serial", jobs=1, progress=False)
    for (p_run, _), (s_run, _) in zip(runs, serial):
        a = torch.load(p_run / "model.pt", weights_only=True)["model"]
        b = torch.load(s_run / "model.pt", weights_only=True)["model"]
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    a0 = torch.load(runs[0][0] / "model.pt", weights_only=True)["model"]
    a1 = torch.load(runs[1][0] / "model.pt", weights_only=True)["model"]
    assert not all(torch.equal(a0[k], a1[k]) for k in a0)  # the seeds differ, so a swap would show


def test_training_is_bit_reproducible_at_a_fixed_thread_count(tmp_path):
    """The same config trained twice from scratch (1 thread) gives the same bytes of weights."""
    from harness.stages.pipeline import ensure_policy

    cfg = _cfg("train.steps=30", "tokenizer.steps=20")
    a = torch.load(ensure_policy(cfg, tmp_path / "a", progress=False) / "model.pt", weights_only=True)["model"]
    b = torch.load(ensure_policy(cfg, tmp_path / "b", progress=False) / "model.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_fused_adamw_is_a_named_option_in_every_training_key_only_when_on(tmp_path):
    """Performance goal 5: fused AdamW changes the weights' last bits, so it is off by default and keys
    the tokenizer, the policy and the critic when on (the default keys are those of earlier results)."""
    from harness.stages.pipeline import critic_preimage, ensure_policy

    off, on = _cfg("train.steps=6", "tokenizer.steps=4"), _cfg("train.steps=6", "tokenizer.steps=4", "train.fused_adamw=true")
    cls = method_class(off)
    assert "fused_adamw" not in store.train_preimage(off, cls)["train"]
    assert "fused_adamw" not in store.tokenizer_preimage(off) and "fused_adamw" not in critic_preimage(off, "k")
    assert store.run_dir(tmp_path, off, cls) != store.run_dir(tmp_path, on, cls)
    assert store.tokenizer_dir(tmp_path, off) != store.tokenizer_dir(tmp_path, on)
    assert critic_preimage(off, "k") != critic_preimage(on, "k")
    a = torch.load(ensure_policy(off, tmp_path, progress=False) / "model.pt", weights_only=True)["model"]
    b = torch.load(ensure_policy(on, tmp_path, progress=False) / "model.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.isfinite(b[k]).all() for k in b if b[k].is_floating_point())


# ---- CFG acts on a trained model ---------------------------------------------------------------------
def test_cfg_changes_the_code_probabilities_of_a_trained_model(tiny_run):
    """On pointmass-goal the four tasks start from the same observations, so the null context (no
    instruction) differs from the conditional one, and w != 1 must move the trained model's per-step
    code probabilities at evaluation starts (docs/results.md, "CFG on metaworld-mt10 is not a no-op":
    there too w = 2 changes the chosen codes of about 18 % of the chunks)."""
    from harness.stages.pipeline import load_policy
    from methods.base import Guidance

    policy = load_policy(tiny_run)
    m = policy.method
    obs, tasks = [], []
    for t in SUITE.task_ids:
        env = SUITE.make_env(t)
        seed, k = SUITE.eval_init(t, 0)
        obs.append(env.reset(seed=seed, options={"init_index": k})[0])
        tasks.append(t)
    o = torch.as_tensor(policy.norm.obs(np.stack(obs)), dtype=torch.float32)
    text = policy.text[[policy.task_ids.index(t) for t in tasks]]
    with torch.no_grad():
        assert not torch.allclose(m.conditioner(o, text), m.conditioner.null_context(o, text))

    def probs(w):
        gens = [torch.Generator().manual_seed(i) for i in range(len(tasks))]
        return m.sample(o, text, Guidance(cfg_weight=w, euler_steps=10), gens).probs  # (B, N, L, K)

    p1, p3 = probs(1.0), probs(3.0)
    tv = 0.5 * (p3 - p1).abs().sum(-1)  # (B, N, L) total variation per step and position
    assert tv.mean() > 0.05, float(tv.mean())


def test_simulator_versions_are_in_every_suites_fingerprint_and_a_mixed_table_says_so(tmp_path, capsys, monkeypatch):
    """Every suite with a simulator puts the installed versions of its packages (mujoco and metaworld,
    robosuite or LIBERO) into each evaluation's fingerprint; two cells run under two mujoco versions are
    refused side by side, and tabulated with --allow-mismatch only under a footnote naming both."""
    from importlib import metadata

    from harness.analysis.tables import TableError, check_fingerprints, collect
    from harness.cli import main
    from harness.protocol.registry import SUITES
    from harness.stages.evaluator import protocol_fields

    for name in SUITES.names():
        suite = make_suite(name)
        versions = suite.simulator_versions()
        assert set(versions) == set(suite.simulator_packages), name
        assert name == "pointmass-goal" or "mujoco" in versions, f"{name}: no simulator version in its fingerprint"
    mw = make_suite("metaworld-goal")
    cfg = resolve("cpu", suite="metaworld-goal", overrides=["eval.episodes=2"])
    digests = {"data": "d", "split": "s", "normalisation": "n", "text": "t"}
    here = protocol_fields(cfg, mw, digests, tmp_path)
    assert here["simulators"] == {"mujoco": metadata.version("mujoco"), "metaworld": metadata.version("metaworld")}
    monkeypatch.setattr(type(mw), "simulator_versions", lambda self: {"mujoco": "3.3.7", "metaworld": "3.1.1"})
    there = protocol_fields(cfg, mw, digests, tmp_path)
    assert store.key_of(here) != store.key_of(there)
    write_eval(tmp_path, "metaworld-goal", "vqactflow", mw.task_ids, K=32, fields=here)
    write_eval(tmp_path, "metaworld-goal", "discrete_policy", mw.task_ids, K=32, fields=there)
    with pytest.raises(TableError, match="simulators"):
        check_fingerprints(collect(tmp_path, "metaworld-goal"), allow_mismatch=False)
    assert main(["table", "metaworld-goal", "--results", str(tmp_path)]) == 2
    assert "different protocols (simulators" in capsys.readouterr().err
    assert main(["table", "metaworld-goal", "--results", str(tmp_path), "--allow-mismatch"]) == 0
    note = [ln for ln in capsys.readouterr().out.splitlines() if "Protocol mismatch allowed" in ln]
    assert note and "simulators" in note[0] and "3.3.7" in note[0] and metadata.version("mujoco") in note[0]


class _NoisyRegressor(torch.nn.Module):
    """A loss that draws from the global RNG (as the flow methods' x_0 and t do) and has dropout: a
    validation pass that consumed the training's random stream would change the trained bits."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Dropout(0.2), torch.nn.Linear(16, 2))

    def loss(self, batch):
        x = batch["x"] + 0.1 * torch.randn_like(batch["x"])
        err = (self.net(x) - batch["y"]).pow(2).mean()
        return err, {"mse": err.detach()}


def test_validation_rows_do_not_change_the_trained_bits(tmp_path):
    """Regression guard for the validation loss in train.csv (trainer.validation): the same weights with
    and without it, val_loss in every row, and the same val_loss for the same weights (fixed noise)."""
    from harness.stages.trainer import LoopConfig, train, validation

    g = torch.Generator().manual_seed(0)
    X, Y = torch.randn(200, 4, generator=g), torch.randn(200, 2, generator=g)
    val = {"x": torch.randn(32, 4, generator=g), "y": torch.randn(32, 2, generator=g)}
    loop = LoopConfig(steps=60, batch_size=16, lr=1e-2, warmup=5, log_every=5)
    weights = []
    for i, vb in enumerate((None, val)):
        torch.manual_seed(0)
        model = _NoisyRegressor()
        train(model, 200, lambda idx: {"x": X[idx], "y": Y[idx]}, loop, tmp_path / f"run{i}", progress=False, val_batch=vb)
        weights.append(model.state_dict())
        header = (tmp_path / f"run{i}" / "train.csv").read_text().splitlines()[0]
        assert ("val_loss" in header) == (vb is not None) and ("val_mse" in header) == (vb is not None)
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    model.train()
    assert validation(model, val) == validation(model, val) and model.training  # fixed noise, mode restored
