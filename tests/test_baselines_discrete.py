"""VQ-BeT and MT-ACT: the two Table I baselines without a shared tokenizer or CFG (methods/vqbet, methods/mtact).

Fast tests use tiny models on pointmass-goal; learning well above chance through the CLI is checked
for every method in tests/test_all_methods.py.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from harness.protocol.config import ConfigError, resolve
from harness.protocol.registry import METHODS
from harness.stages.pipeline import build_data, ensure_policy, load_policy
from methods.base import Guidance, GuidanceError

METHOD_NAMES = ["vqbet", "mtact"]
TINY = [
    "train.batch_size=64", "train.warmup=10", "train.lr=1e-3", "train.threads=1", "data.n_demos=10",
    "methods.vqbet.gpt_layers=1",
    "methods.vqbet.gpt_width=32", "methods.vqbet.gpt_heads=2", "methods.vqbet.head_hidden=64",
    "methods.mtact.d_model=32", "methods.mtact.heads=2", "methods.mtact.dim_ff=64",
    "methods.mtact.vae_layers=1", "methods.mtact.enc_layers=1", "methods.mtact.dec_layers=1",
]
ROOT = Path(__file__).resolve().parents[1]


def tiny_cfg(method: str, *extra: str, steps: int = 120, vq_steps: int = 40):
    # only the selected method's [methods.<name>] table may be present
    keep = [s for s in TINY if not s.startswith("methods.") or s.startswith(f"methods.{method}.")]
    if method == "vqbet":
        keep.append(f"methods.vqbet.vq_steps={vq_steps}")
    return resolve("cpu", overrides=[*keep, f"train.steps={steps}", *extra], method=method, suite="pointmass-goal")


def gens(n: int, seed: int = 0) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(seed + i) for i in range(n)]


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("discrete-baselines-results")


@pytest.fixture(scope="module")
def data(root):
    torch.set_num_threads(1)
    return build_data(tiny_cfg("vqbet"), root, progress=False)


def build(name: str, data, seed: int = 0, **kw):
    cls = METHODS.load(name)
    torch.manual_seed(seed)
    return cls(data.spec, tiny_cfg(name, **kw), None)


def fixed_loss(model, batch, seed: int = 123) -> float:
    """The loss on a fixed batch, in eval mode (no dropout, no phase advance), with fixed noise."""
    was = model.training
    model.eval()
    torch.manual_seed(seed)
    with torch.no_grad():
        out = model.loss(batch)[0].item()
    model.train(was)
    return out


def sgd_steps(model, data, n: int, seed: int = 0) -> None:
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    order = torch.Generator().manual_seed(seed)
    model.train()
    for _ in range(n):
        loss, _ = model.loss(data.make_batch(torch.randint(len(data.train), (64,), generator=order)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    model.eval()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_interface(name, data):
    cls = METHODS.load(name)
    assert cls.name == name and cls.guidance is None and not cls.uses_tokenizer and not cls.supports_critic
    model = build(name, data).eval()
    b = data.make_batch(torch.arange(3))
    out = model.predict_chunk(b["obs"], b["text"], Guidance(), gens(3))
    assert out.shape == (3, data.spec.horizon, data.spec.action_dim) and torch.isfinite(out).all()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_cfg_weight_rejected(name, data):
    model = build(name, data)
    model.check_guidance(Guidance())  # w = 1 is fine
    with pytest.raises(GuidanceError, match="no classifier-free guidance"):
        model.check_guidance(Guidance(cfg_weight=2.0))
    with pytest.raises(GuidanceError, match="no critic guidance"):
        model.check_guidance(Guidance(critic_lambda=1.0))


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_rows_do_not_depend_on_the_batch(name, data):
    model = build(name, data).eval()
    b = data.make_batch(torch.arange(0, 40, 10))
    together = model.predict_chunk(b["obs"], b["text"], Guidance(), gens(4))
    alone = torch.cat([model.predict_chunk(b["obs"][i:i + 1], b["text"][i:i + 1], Guidance(), gens(1, i))
                       for i in range(4)])
    torch.testing.assert_close(together, alone)


def test_options_are_validated(data):
    default = resolve("cpu", overrides=["train.steps=90"], method="vqbet", suite="pointmass-goal")
    model = METHODS.load("vqbet")(data.spec, default, None)
    (stage,) = model.stages()  # the residual VQ: its own stage, an explicit number of steps beside train.steps
    assert (stage.name, stage.steps, stage.module) == ("rvq", 1000, model.vq)
    with pytest.raises(ConfigError, match="vq_steps"):
        tiny_cfg("vqbet", vq_steps=0).method_options(METHODS.load("vqbet").Options)
    with pytest.raises(ConfigError, match="unknown key"):
        tiny_cfg("mtact", "methods.mtact.latnt_dim=8").method_options(METHODS.load("mtact").Options)


def test_vqbet_two_stages_each_reduce_their_loss(data):
    """Stage 1 fits the RVQ autoencoder (its own module and loss); stage 2, after ``freeze``, the GPT heads
    on the frozen codes, which no later call changes (weights, EMA codebooks)."""
    model = build("vqbet", data)
    batch = data.make_batch(torch.arange(0, len(data.train), max(1, len(data.train) // 256)))
    with pytest.raises(RuntimeError, match="residual VQ is not trained"):
        model.loss(batch)  # the policy stage refuses an untrained RVQ
    vq_before = fixed_loss(model.vq, batch)
    sgd_steps(model.vq, data, 60)
    vq_after = fixed_loss(model.vq, batch)
    model.vq.freeze()
    frozen = {k: v.clone() for k, v in model.vq.state_dict().items()}
    gpt_before = fixed_loss(model, batch)
    sgd_steps(model, data, 60, seed=1)
    gpt_after = fixed_loss(model, batch)
    assert vq_after < 0.8 * vq_before, (vq_before, vq_after)
    assert gpt_after < 0.5 * gpt_before, (gpt_before, gpt_after)
    assert not model.vq.training  # model.train() leaves the frozen RVQ in eval mode
    for k, v in model.vq.state_dict().items():  # weights, codebooks and EMA statistics untouched
        torch.testing.assert_close(v, frozen[k], rtol=0, atol=0, msg=k)


def test_mtact_loss_decreases(data):
    model = build("mtact", data)
    batch = data.make_batch(torch.arange(0, len(data.train), max(1, len(data.train) // 256)))
    before = fixed_loss(model, batch)
    sgd_steps(model, data, 100)
    after = fixed_loss(model, batch)
    assert after < 0.3 * before, (before, after)
    # z = 0 at inference: deterministic whatever the generators
    b = data.make_batch(torch.arange(2))
    torch.testing.assert_close(model.predict_chunk(b["obs"], b["text"], Guidance(), gens(2, 0)),
                               model.predict_chunk(b["obs"], b["text"], Guidance(), gens(2, 7)))


def _predict(run: Path, data) -> torch.Tensor:
    policy = load_policy(run)
    b = data.make_batch(torch.arange(0, 60, 15))
    return policy.method.predict_chunk(b["obs"], b["text"], Guidance(), gens(4, 5))


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_save_load_gives_identical_predictions(name, data, tmp_path):
    cfg = tiny_cfg(name, "train.log_every=10", steps=30, vq_steps=15)
    run = ensure_policy(cfg, tmp_path, progress=False)
    assert ensure_policy(cfg, tmp_path, progress=False) == run  # a cache hit
    torch.testing.assert_close(_predict(run, data), _predict(run, data), rtol=0, atol=0)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["step"] == 30
    if name == "vqbet":
        assert summary["stages"]["rvq"]["steps"] == 15
        assert json.loads((run / "stages" / "rvq" / "summary.json").read_text())["step"] == 15


class CountingAdamW(torch.optim.AdamW):
    """torch.optim.AdamW that records, per optimiser the trainer builds, its parameters and the lr of
    each step (the trainer sets the schedule's lr on the param group before every step)."""

    built: list = []

    def __init__(self, params, **kw):
        params = list(params)
        super().__init__(params, **kw)
        self.record = {"params": {id(p) for p in params}, "lrs": []}
        CountingAdamW.built.append(self.record)

    def step(self, closure=None):
        self.record["lrs"].append(self.param_groups[0]["lr"])
        return super().step(closure)


def test_vqbet_gpt_trains_exactly_train_steps_under_the_shared_schedule(data, tmp_path, monkeypatch):
    """The residual VQ is a stage of its own (vq_steps optimiser steps, then frozen); the GPT's optimiser
    then takes exactly train.steps steps over the policy's parameters only, starting at the warm-up's
    first lr, as every method's policy stage (issue 22's matched budget). Before, the RVQ took the first
    vq_steps of the train.steps and the GPT started past the warm-up: the policy optimiser would count 40
    steps with the RVQ's parameters in it, and its first lr would be lr_at(15)."""
    from harness.stages import pipeline
    from harness.stages.pipeline import policy_loop, trainable_parameters
    from harness.stages.trainer import lr_at

    monkeypatch.setattr(CountingAdamW, "built", [])
    monkeypatch.setattr("harness.stages.trainer.torch.optim.AdamW", CountingAdamW)
    seen = {}
    real = pipeline.train_stages

    def spy(model, *args, **kw):  # the model ensure_policy trains
        seen["model"] = model
        return real(model, *args, **kw)

    monkeypatch.setattr(pipeline, "train_stages", spy)
    cfg = tiny_cfg("vqbet", "train.log_every=1", steps=25, vq_steps=15)
    run = ensure_policy(cfg, tmp_path, progress=False)
    rvq_opt, gpt_opt = CountingAdamW.built
    trained = seen["model"]
    vq_ids = {id(p) for p in trained.vq.parameters()}
    assert len(rvq_opt["lrs"]) == 15 and len(gpt_opt["lrs"]) == cfg.train.steps == 25
    loop = policy_loop(cfg)
    assert gpt_opt["lrs"] == [lr_at(i, loop) for i in range(25)]  # the shared warm-up from its first value
    assert gpt_opt["lrs"][0] == cfg.train.lr / cfg.train.warmup
    assert rvq_opt["params"] == vq_ids and gpt_opt["params"] == {id(p) for p in trained.parameters()} - vq_ids
    # the RVQ is frozen during the GPT's steps: the trained model and model.pt hold it exactly as its stage ended
    stage = torch.load(run / "stages" / "rvq" / "stage.pt", weights_only=True)["model"]
    final = torch.load(run / "model.pt", weights_only=True)["model"]
    assert stage and all(torch.equal(final[f"vq.{k}"], v) for k, v in stage.items())
    assert all(torch.equal(trained.vq.state_dict()[k], v) for k, v in stage.items())
    model = load_policy(run).method
    n_gpt = sum(p.numel() for p in model.parameters()) - sum(p.numel() for p in model.vq.parameters())
    summary = json.loads((run / "summary.json").read_text())
    assert summary["trainable_parameters"] == n_gpt == trainable_parameters(model)  # loaded: the RVQ frozen
    assert summary["stages"]["rvq"] == {"steps": 15, "trainable_parameters": sum(p.numel() for p in model.vq.parameters())}
    with open(run / "train.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == list(range(1, 26)) and float(rows[0]["lr"]) == pytest.approx(lr_at(0, loop), rel=1e-2)


def test_vqbet_predictions_before_saving_equal_those_after_loading(data, tmp_path):
    """The in-memory VQ-BeT after both stages (the pipeline's train_stages, then the policy stage) and the
    one loaded back from model.pt predict the same chunks from the same generators."""
    from harness.stages.pipeline import policy_loop, save_policy, train_stages
    from harness.stages.trainer import train

    cfg = tiny_cfg("vqbet", steps=20, vq_steps=10)
    torch.manual_seed(0)
    model = METHODS.load("vqbet")(data.spec, cfg, None)
    stages = train_stages(model, cfg, data, tmp_path, progress=False)
    assert model.vq.frozen and stages == {"rvq": {"steps": 10, "trainable_parameters": stages["rvq"]["trainable_parameters"]}}
    summary = train(model, len(data.train), data.make_batch, policy_loop(cfg), tmp_path, progress=False)
    b = data.make_batch(torch.arange(0, 60, 15))
    before = model.predict_chunk(b["obs"], b["text"], Guidance(), gens(4, 5))
    save_policy(model, cfg, data, summary, tmp_path)
    loaded = load_policy(tmp_path)
    assert loaded.method.vq.frozen and not loaded.method.vq.training
    torch.testing.assert_close(loaded.method.predict_chunk(b["obs"], b["text"], Guidance(), gens(4, 5)), before,
                               rtol=0, atol=0)


def test_vqbet_method_version_1_checkpoint_still_loads(data):
    """A model.pt from before the RVQ stage (its modules at the top level, the vq_calls counter) loads into
    the new layout with the same predictions."""
    model = build("vqbet", data).eval()
    old = {(k[len("vq."):] if k.startswith("vq.") else k): v for k, v in model.state_dict().items()}
    old["vq_calls"] = torch.tensor(40)
    again = build("vqbet", data, seed=1).eval()
    again.load_state_dict(old)
    b = data.make_batch(torch.arange(3))
    torch.testing.assert_close(again.predict_chunk(b["obs"], b["text"], Guidance(), gens(3)),
                               model.predict_chunk(b["obs"], b["text"], Guidance(), gens(3)), rtol=0, atol=0)


def test_vqbet_resumes_in_either_stage(data, tmp_path):
    """Interrupted inside the RVQ stage and inside the policy stage and resumed from their ckpt/last.pt,
    training ends exactly where an uninterrupted run does."""
    cfg = tiny_cfg("vqbet", "train.ckpt_every=10", "train.keep_ckpt=true", steps=25, vq_steps=15)
    run = ensure_policy(cfg, tmp_path, progress=False)
    uninterrupted = _predict(run, data)
    stage = run / "stages" / "rvq"
    assert torch.load(stage / "ckpt" / "last.pt", weights_only=True)["step"] == 10  # saved inside the RVQ stage
    assert torch.load(run / "ckpt" / "last.pt", weights_only=True)["step"] == 20  # ... and inside the policy's
    for f in (run / "model.pt", run / "summary.json", stage / "stage.pt", stage / "summary.json"):
        f.unlink()  # as if the run had died at the RVQ's step 10 with the policy's step-20 checkpoint beside it
    assert ensure_policy(cfg, tmp_path, progress=False) == run
    assert json.loads((stage / "summary.json").read_text())["step"] == 15
    torch.testing.assert_close(_predict(run, data), uninterrupted, rtol=0, atol=0)


def test_only_vqbets_training_key_changed_with_its_stage():
    """The training keys of the other methods are those of every results root before VQ-BeT's RVQ became a
    stage (pinned, cpu and paper presets); VQ-BeT's moved (method_version 2, vq_steps explicit), so no
    run of the old step split is ever reused as one of the new."""
    from harness.protocol import store
    from harness.stages.pipeline import method_class

    before = {("cpu", "vqactflow"): "b8955a14289cf15d", ("cpu", "discrete_policy"): "1d389d1039f1d30a",
              ("cpu", "cfm"): "a9cb9ac396152695", ("cpu", "mtact"): "21c29dc02bf98c0d",
              ("paper", "vqactflow"): "b84a7640e8007f44", ("paper", "discrete_policy"): "c54475fc842f01f7",
              ("paper", "cfm"): "66386bd88ed3cd39", ("paper", "mtact"): "49441f4416507bff",
              ("cpu", "vqbet"): "eb5382aa560825a6", ("paper", "vqbet"): "6a769454c1a370d2"}
    for (preset, method), key in before.items():
        cfg = resolve(preset, method=method, suite="pointmass-goal")
        pre = store.train_preimage(cfg, method_class(cfg))
        if method == "vqbet":
            assert store.key_of(pre) != key and pre["method_version"] == "2", preset
        else:
            assert store.key_of(pre) == key and "method_version" not in pre, (preset, method)


# Learning above chance through the CLI is tests/test_all_methods.py's default-run check, for every method.


def test_tables_print_each_cells_parameter_count_and_a_dash_for_older_runs(data, tmp_path):
    """Table I (``harness table libero90``, the table a reproduction prints) and the per-task table show the
    trainable parameters the run's summary.json records beside each row, read without loading a model; a
    cell trained before the count was recorded (no summary.json entry: the row fixture) shows "–"."""
    from harness.analysis import paper_tables
    from harness.analysis.tables import collect, parameters_text, per_task
    from harness.stages.evaluator import evaluate
    from tests.fixtures.rows import write_eval

    cfg = tiny_cfg("vqbet", "eval.episodes=1", "eval.workers=1", steps=10, vq_steps=5)
    run = ensure_policy(cfg, tmp_path, progress=False)
    evaluate(run, cfg, progress=False)
    n = json.loads((run / "summary.json").read_text())["trainable_parameters"]
    assert n == sum(p.numel() for name, p in load_policy(run).method.named_parameters() if not name.startswith("vq."))
    tasks = data.suite.task_ids
    write_eval(tmp_path, "pointmass-goal", "mtact", tasks, episodes=1)  # an older cell: no count recorded
    md, _, csv_path = paper_tables.render("libero90", tmp_path, suite="pointmass-goal", allow_mismatch=True)
    header = next(line for line in md.splitlines() if line.startswith("| Method"))
    assert header.rstrip(" |").endswith("trainable params")
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip().strip("|").split("|")]
            for line in md.splitlines() if line.startswith("| ")}
    assert rows["VQ-BeT"][-1] == parameters_text(n) != "–" and rows["MT-ACT"][-1] == "–"
    assert rows["CFM"][-1] == "–"  # no evaluation at all: missing, no count
    with csv_path.open() as f:
        recs = {r["Method"]: r for r in csv.DictReader(f)}
    assert recs["VQ-BeT"]["trainable_params"] == str(n) and recs["MT-ACT"]["trainable_params"] == ""
    cells = collect(tmp_path, "pointmass-goal")
    table = per_task(cells, tasks)
    (line,) = [r for r in table["rows"] if r[0] == "trainable parameters"]
    assert sorted(line[1:]) == sorted([parameters_text(n), "–"])
    assert parameters_text(11_689_512) == "11.69 M" and parameters_text(45_300) == "45.3 k" and parameters_text(812) == "812"
