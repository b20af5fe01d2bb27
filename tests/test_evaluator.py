"""The chunk executor, determinism of evaluation, resume, and the CLI end to end on pointmass."""
import dataclasses
import json

import numpy as np
import pytest

from harness.cli import main
from harness.protocol.config import resolve
from harness.stages.evaluator import TIMING_COLUMNS, ChunkExecutor, evaluate, read_rows
from tests.conftest import TINY, tiny_args


def test_executor_runs_n_exec_then_replans():
    ex = ChunkExecutor(n_exec=3)
    chunk = np.arange(8, dtype=float)[:, None]
    assert ex.needs_plan()
    ex.push(chunk)
    assert [ex.next()[0] for _ in range(3)] == [0, 1, 2]
    assert ex.needs_plan()


def test_temporal_ensemble_weights_oldest_first():
    k = 0.5
    ex = ChunkExecutor(n_exec=1, ensemble_k=k)
    ex.push(np.full((4, 1), 1.0))
    assert ex.next()[0] == 1.0
    ex.push(np.full((4, 1), 3.0))
    w = np.exp(-k * np.arange(2))  # w_0 = 1 for the oldest prediction
    assert ex.next()[0] == pytest.approx((w[0] * 1 + w[1] * 3) / w.sum())


def _rows(out):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_rows(out / "episodes.csv")]


def _cfg(**eval_changes):
    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY + ["eval.episodes=3"])
    return dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, **eval_changes))


def test_same_seed_same_rows_and_workers_do_not_matter(tiny_run):
    one = evaluate(tiny_run, _cfg(workers=1, cfg_weight=2.0), progress=False)
    rows1 = _rows(one)
    again = evaluate(tiny_run, _cfg(workers=1, cfg_weight=2.0), progress=False, force=True)
    assert _rows(again) == rows1
    two = evaluate(tiny_run, _cfg(workers=2, cfg_weight=2.0), progress=False, force=True)
    assert two == one  # workers are not part of the eval key
    assert _rows(two) == rows1
    assert len(rows1) == 4 * 3 and {r["cfg_weight"] for r in rows1} == {"2.0"}
    other = evaluate(tiny_run, _cfg(workers=1, cfg_weight=2.0, seed=1), progress=False)
    assert other != one
    # where the time went (performance goal 4), recorded in DONE: what it records for two processes
    t = json.loads((two / "DONE").read_text())["timing"]
    assert t["episodes"] == 12 and t["processes"] == 2 and 0 < t["policy_sim_share"] <= 1


def test_the_timing_split_is_measured_not_derived(tiny_run, monkeypatch):
    """DONE's policy / simulator split checked against independent measurements: every env step made 4 ms
    slower must show up as simulator time, the policy time must equal what the rows' policy_ms say
    (ms per plan x plans, one plan per n_exec steps), and the wall time is bounded by a clock around the
    call. (The harness share is the remainder by definition, so only these can fail.)"""
    import math
    import time

    from suites.pointmass import PointmassEnv

    real_step = PointmassEnv.step

    def slow_step(self, action):
        time.sleep(0.004)
        return real_step(self, action)

    monkeypatch.setattr(PointmassEnv, "step", slow_step)
    cfg = _cfg(workers=1, episodes=2, cfg_weight=2.5)  # an evaluation no other test makes
    t0 = time.perf_counter()
    out = evaluate(tiny_run, cfg, progress=False)
    outer = time.perf_counter() - t0
    t = json.loads((out / "DONE").read_text())["timing"]
    rows = read_rows(out / "episodes.csv")
    steps = [int(r["steps"]) for r in rows]
    assert t["processes"] == 1 and t["episodes"] == len(rows) == 8
    assert 0.004 * sum(steps) <= t["sim_s"] <= outer
    plans = [math.ceil(s / cfg.eval.n_exec) for s in steps]
    from_rows = sum(float(r["policy_ms"]) * n for r, n in zip(rows, plans)) / 1000
    assert t["policy_s"] == pytest.approx(from_rows, rel=0.02, abs=0.005)
    assert t["policy_s"] + t["sim_s"] <= t["wall_s"] <= outer
    assert t["policy_sim_share"] == pytest.approx((t["policy_s"] + t["sim_s"]) / t["wall_s"], abs=0.002)


def test_finished_eval_is_cache_hit_and_interrupted_eval_resumes(tiny_run):
    cfg = _cfg(workers=1, episodes=2)
    out = evaluate(tiny_run, cfg, progress=False)
    full = _rows(out)
    # simulate an interruption after 3 episodes: drop the marker and the later rows
    (out / "DONE").unlink()
    with (out / "episodes.csv").open() as f:
        lines = f.readlines()
    (out / "episodes.csv").write_text("".join(lines[:4]))
    mtime_rows = read_rows(out / "episodes.csv")
    assert len(mtime_rows) == 3
    evaluate(tiny_run, cfg, progress=False)
    resumed = _rows(out)
    assert resumed == full  # nothing lost, nothing duplicated, same values
    before = (out / "DONE").stat().st_mtime_ns
    evaluate(tiny_run, cfg, progress=False)  # cache hit: untouched
    assert (out / "DONE").stat().st_mtime_ns == before


def test_cli_train_and_eval_beats_chance(tiny_run, results_root, capsys):
    """The tiny VQActFlow, trained through the CLI, picks the instructed corner well above chance (25 %)."""
    assert main(["eval", "--results", str(results_root), *tiny_args("eval.workers=1")]) == 0
    out = capsys.readouterr().out
    assert "mean ± std (tasks)" in out
    rows = read_rows(_latest(tiny_run, 10))
    rate = sum(int(r["success"]) for r in rows) / len(rows)
    assert len(rows) == 40
    assert rate >= 0.8, f"success {rate:.2f}: measured 0.93-1.0 for this policy, chance is 0.25"


def test_the_same_policy_without_its_instruction_scores_at_most_chance(tiny_run, results_root):
    """The negative control of the learning check above: at w = 0 the policy acts on its null
    (instruction-dropped) context only, and the observation does not say which corner is meant, so it
    cannot beat chance (25 %); a success check or an evaluator that leaked the goal would let it."""
    out = evaluate(tiny_run, _cfg(workers=1, episodes=10, cfg_weight=0.0), progress=False)
    rows = read_rows(out / "episodes.csv")
    assert len(rows) == 40 and {r["cfg_weight"] for r in rows} == {"0.0"}
    blind = sum(int(r["success"]) for r in rows) / len(rows)
    per_task = {t: sum(int(r["success"]) for r in rows if r["task"] == t) for t in {r["task"] for r in rows}}
    assert blind <= 0.45, f"instruction-blind success {blind:.2f} (per task {per_task}): chance is 0.25"


def _latest(run, episodes):
    import json

    for ev in (run / "eval").iterdir():
        meta = json.loads((ev / "eval.json").read_text())
        if meta["eval"]["episodes"] == episodes and meta["eval"]["cfg_weight"] == 1.0:
            return ev / "episodes.csv"
    raise AssertionError("evaluation not found")


def test_cli_errors_are_one_line(results_root, capsys):
    assert main(["train", "--results", str(results_root), "--suite", "pointmass-gaol"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "did you mean pointmass-goal" in err
    assert main(["eval", "--results", str(results_root), "--method", "vqbet", "--suite", "pointmass-goal",
                 "--cfg-weight", "2", "--set", "train.steps=3"]) == 2
    assert "no classifier-free guidance" in capsys.readouterr().err


def test_simulator_errors_are_outcomes_but_policy_errors_raise(tiny_run, monkeypatch):
    """Regression: every exception in an episode used to become a `sim_error` row, hiding policy bugs."""
    from suites.pointmass import PointmassEnv

    cfg = _cfg(workers=1, episodes=1, cfg_weight=4.0)

    def broken_step(self, action):
        raise RuntimeError("physics exploded")

    monkeypatch.setattr(PointmassEnv, "step", broken_step)
    out = evaluate(tiny_run, cfg, progress=False)
    rows = read_rows(out / "episodes.csv")
    assert len(rows) == 4 and {r["outcome"] for r in rows} == {"sim_error"}
    monkeypatch.undo()
    import harness.stages.pipeline as pipeline

    def broken_act(self, *a, **k):
        raise ValueError("policy bug")

    monkeypatch.setattr(pipeline.LoadedPolicy, "act", broken_act)
    with pytest.raises(ValueError, match="policy bug"):
        evaluate(tiny_run, _cfg(workers=1, episodes=1, cfg_weight=5.0), progress=False)


def test_non_finite_actions_stop_the_run_and_name_the_method(tiny_run, monkeypatch, capsys):
    """Regression: a NaN action used to become a `sim_error` row. It is a policy failure: the evaluation
    stops with one line naming the method, and the episodes finished before it are kept."""
    import harness.stages.pipeline as pipeline
    from harness.stages.evaluator import PolicyError

    real = pipeline.LoadedPolicy.act
    calls = {"n": 0}

    def nan_late(self, obs, task_ids, guidance, generators):
        calls["n"] += 1
        out = real(self, obs, task_ids, guidance, generators)
        return out * np.nan if task_ids[0] == "bottom-right" else out  # the last task of each round

    monkeypatch.setattr(pipeline.LoadedPolicy, "act", nan_late)
    cfg = _cfg(workers=1, episodes=2, cfg_weight=6.0)
    with pytest.raises(PolicyError, match="method 'vqactflow' produced a non-finite action chunk on pointmass-goal "
                                          "task 'bottom-right', episode 0"):
        evaluate(tiny_run, cfg, progress=False)
    kept = [r for p in (tiny_run / "eval").glob("*/episodes.csv") for r in read_rows(p)
            if r["cfg_weight"] == "6.0"]
    assert len(kept) == 3 and "sim_error" not in {r["outcome"] for r in kept}  # the first three tasks' episode 0
    monkeypatch.undo()
    # through the CLI: exit code 2 and one line, no traceback
    monkeypatch.setattr(pipeline.LoadedPolicy, "act", nan_late)
    assert main(["eval", "--results", str(tiny_run.parents[3]), *tiny_args("eval.workers=1", "eval.episodes=2"),
                 "--cfg-weight", "6"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("harness: error: method 'vqactflow' produced a non-finite") and "Traceback" not in "\n".join(err)


def test_a_failed_harness_self_check_raises_instead_of_becoming_a_row(tiny_run, monkeypatch):
    """Regression: a success-check disagreement (a harness bug) used to be recorded as `sim_error`."""
    from suites.base import SelfCheckError
    from suites.pointmass import PointmassEnv

    def disagree(self, action):
        raise SelfCheckError("reimplemented success check disagrees")

    monkeypatch.setattr(PointmassEnv, "step", disagree)
    with pytest.raises(SelfCheckError):
        evaluate(tiny_run, _cfg(workers=1, episodes=1, cfg_weight=7.0), progress=False)


def test_sequential_evaluation_stops_by_its_anytime_valid_rule_and_resumes_identically(tiny_run, capsys):
    """--until-ci W adds rounds of one episode per task (fixed init-state order) until the anytime-valid
    interval is within W points or the cap; the stop is a function of the rows, so an interrupted run
    resumes to the same rows and stopping round."""
    from harness.analysis.tables import collect, per_task
    from harness.protocol.stats import anytime_interval

    cfg = _cfg(workers=1, episodes=12, until_ci=45.0, cfg_weight=2.5)
    out = evaluate(tiny_run, cfg, progress=False)
    done = json.loads((out / "DONE").read_text())
    k = done["episodes_per_task"]
    rows = read_rows(out / "episodes.csv")
    assert len(rows) == 4 * k and k < 12 and done["sequential"]["stopped"] == "interval"
    s = sum(int(r["success"]) for r in rows)
    m, lo, hi = anytime_interval(s, len(rows), k)
    assert max(m - lo, hi - m) <= 0.45  # stopped because the interval was narrow enough...
    prev = [r for r in rows if int(r["episode"]) < k - 1]
    pm, plo, phi = anytime_interval(sum(int(r["success"]) for r in prev), len(prev), k - 1)
    assert max(pm - plo, phi - pm) > 0.45  # ...and not one round earlier
    # interrupted after round 2: the rerun stops at the same round with the same rows
    full = _rows(out)
    (out / "DONE").unlink()
    lines = (out / "episodes.csv").read_text().splitlines(keepends=True)
    kept = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",")[4]) < 2]
    (out / "episodes.csv").write_text("".join(kept))
    evaluate(tiny_run, cfg, progress=False)
    assert _rows(out) == full and json.loads((out / "DONE").read_text())["episodes_per_task"] == k
    # the table counts the episodes the rule ran and prints its anytime-valid interval
    (cell,) = [c for c in collect(tiny_run.parents[3], "pointmass-goal") if c.eval_dir == out]
    table = per_task([cell], ("top-left", "top-right", "bottom-left", "bottom-right"))
    assert any(f"stopped after {k} episodes per task" in n for n in table["notes"])
    assert "(partial)" not in table["header"][1]


def test_a_finished_evaluation_is_found_without_loading_the_model(tiny_run, monkeypatch):
    """A cache hit reads small JSON files only: no model load, no worker, no simulator."""
    import harness.stages.pipeline as pipeline

    cfg = _cfg(workers=1, episodes=1, cfg_weight=1.5)
    out = evaluate(tiny_run, cfg, progress=False)

    def no_load(*a, **k):
        raise AssertionError("the model was loaded for a cache hit")

    monkeypatch.setattr(pipeline, "load_policy", no_load)
    assert evaluate(tiny_run, cfg, progress=False) == out


def test_batched_envs_keep_each_episodes_init_state_and_noise(tiny_run, monkeypatch):
    """eval.batch_envs = B steps B envs in lockstep with one forward per plan; which initial state and
    which noise generator an episode gets never depends on B, and B is part of the evaluation key
    (a batched forward's float sums can differ in the last bits)."""
    from harness.protocol import store
    from harness.stages import evaluator
    from harness.stages.pipeline import LoadedPolicy

    seen: dict[int, dict] = {}
    act = LoadedPolicy.act

    def spy(self, obs, task_ids, guidance, generators, trace=False):
        B = len(task_ids)
        assert np.asarray(obs).shape[0] == B == len(generators) and len(set(map(id, generators))) == B
        for t, g, o in zip(task_ids, generators, obs):  # each noise stream's task and first observation
            seen[B_run].setdefault(g.initial_seed(), (t, np.asarray(o).tobytes()))
        return act(self, obs, task_ids, guidance, generators, trace)

    monkeypatch.setattr(LoadedPolicy, "act", spy)
    outs = {}
    for B_run in (1, 3):
        seen[B_run] = {}
        outs[B_run] = evaluate(tiny_run, _cfg(batch_envs=B_run, workers=1), progress=False)
    r1, r3 = _rows(outs[1]), _rows(outs[3])
    keep = ("task", "episode", "init_index", "env_seed")
    assert [{k: r[k] for k in keep} for r in r1] == [{k: r[k] for k in keep} for r in r3]
    assert len(seen[1]) == 12 and seen[3] == seen[1]  # same generators, same tasks, same first observations
    assert outs[1] != outs[3]  # B is in the key ...
    pre = store.read_json(outs[1] / "eval.json")
    assert "batch_envs" not in pre["eval"]  # ... only when it is not the default (earlier keys unchanged)
    assert store.read_json(outs[3] / "eval.json")["eval"]["batch_envs"] == 3
    groups = evaluator.eval_rounds(["a", "b"], _cfg(batch_envs=3, episodes=2).eval)
    assert groups == [[[("a", 0), ("b", 0), ("a", 1)], [("b", 1)]]]


def test_a_batched_evaluation_resumes_with_the_same_groups(tiny_run):
    cfg = _cfg(batch_envs=5, workers=2)
    out = evaluate(tiny_run, cfg, progress=False)
    full = _rows(out)
    (out / "DONE").unlink()
    lines = (out / "episodes.csv").read_text().splitlines(keepends=True)
    (out / "episodes.csv").write_text("".join(lines[:8]))  # 7 rows: the second group of 5 is half done
    evaluate(tiny_run, cfg, progress=False)
    assert _rows(out) == full  # its missing rows equal the uninterrupted run's, none duplicated


def test_a_killed_worker_is_a_one_line_error_not_a_hang(tiny_run, tmp_path):
    """Regression: with multiprocessing.Pool, a worker killed by the OOM killer left the evaluation
    waiting forever for its episodes. Now it stops with one line naming the file that keeps the rows."""
    import multiprocessing as mp
    import os
    import shutil
    import signal
    import threading
    import time

    run = tmp_path / tiny_run.relative_to(tiny_run.parents[3])
    shutil.copytree(tiny_run, run, ignore=shutil.ignore_patterns("eval"))
    cfg = _cfg(episodes=60, workers=2)
    out: dict = {}

    def go():
        try:
            evaluate(run, cfg, progress=False)
        except Exception as exc:  # noqa: BLE001 - the test inspects it
            out["error"] = exc

    worker = threading.Thread(target=go)
    worker.start()
    deadline, killed = time.time() + 120, None
    while time.time() < deadline and killed is None and worker.is_alive():
        if list(run.glob("eval/*/episodes.csv")) and read_rows(next(run.glob("eval/*/episodes.csv"))):
            kids = [p for p in mp.active_children() if p.pid]
            if kids:
                killed = kids[0].pid
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.01)
    worker.join(timeout=120)
    assert killed is not None, "the evaluation finished before a worker could be killed: make it longer"
    assert not worker.is_alive(), "the evaluation hangs after a worker was killed"
    msg = str(out["error"])
    assert "\n" not in msg and "worker process died" in msg and "episodes.csv" in msg
    assert read_rows(next(run.glob("eval/*/episodes.csv")))  # the finished episodes are kept


def test_the_training_start_check_runs_from_the_training_demos_starts_and_is_a_row_of_its_cell(tiny_run, capsys):
    """eval.starts=train: episode e of a task starts where that task's e-th training demo started (the
    validation demos left out); it is its own evaluation (another key), never mixed into the ordinary
    cells, and `harness table` shows it as a row of the cell whose policy it checks."""
    from harness.stages.data import split_episodes
    from harness.stages.pipeline import ensure_demos

    root = tiny_run.parents[3]
    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
    _, episodes, _ = ensure_demos(cfg, root, progress=False)
    train, val = split_episodes(episodes, cfg.data.val_every)
    assert val  # the held-out demos exist, and their starts are not used
    want = {}
    for e in train:
        want.setdefault(e.task_id, []).append(e.start)
    plain = evaluate(tiny_run, _cfg(), progress=False)
    check = evaluate(tiny_run, _cfg(starts="train"), progress=False)
    assert check != plain and check.parent == plain.parent  # same policy, another evaluation key
    rows = read_rows(check / "episodes.csv")
    assert len(rows) == 4 * 3
    for r in rows:
        assert (int(r["env_seed"]), int(r["init_index"])) == tuple(want[r["task"]][int(r["episode"])])
    assert {(r["env_seed"], r["init_index"]) for r in rows}.isdisjoint(
        {(r["env_seed"], r["init_index"]) for r in read_rows(plain / "episodes.csv")})
    capsys.readouterr()
    # (other tests of this session share the root, with cells of other protocols: --allow-mismatch)
    assert main(["table", "pointmass-goal", "--results", str(root), "--methods", "vqactflow", "--allow-mismatch"]) == 0
    out = capsys.readouterr().out
    rate = 100 * sum(int(r["success"]) for r in rows) / len(rows)
    assert f"| from its training demos' starts % | {rate:.1f} (12 ep) |" in out.replace(" | –", "")
    # more episodes than training demos: a one-line error before any episode runs
    with pytest.raises(ValueError, match="has 18 training demos, fewer than the 19 episodes asked for"):
        evaluate(tiny_run, _cfg(starts="train", episodes=19), progress=False)


def test_the_held_out_start_check_runs_from_the_validation_demos_starts_and_is_a_row_of_its_cell(tiny_run, capsys):
    """eval.starts=val: episode e of a task starts where that task's e-th held-out validation demo started
    (new starts drawn as the demos' were: "does not generalise" against "the evaluation starts differ");
    its own evaluation key, disjoint from the training-start check's, and its own row of `harness table`;
    a recording of it replays the same rows (it would raise on another start)."""
    from harness.stages.data import split_episodes
    from harness.stages.pipeline import ensure_demos
    from harness.stages.record import record

    root = tiny_run.parents[3]
    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
    _, episodes, _ = ensure_demos(cfg, root, progress=False)
    _, val = split_episodes(episodes, cfg.data.val_every)
    want = {}
    for e in val:
        want.setdefault(e.task_id, []).append(e.start)
    assert min(len(v) for v in want.values()) == 2
    held = evaluate(tiny_run, _cfg(starts="val", episodes=2), progress=False)
    train = evaluate(tiny_run, _cfg(starts="train", episodes=2), progress=False)
    assert len({held, train, evaluate(tiny_run, _cfg(episodes=2), progress=False)}) == 3  # three keys
    rows = read_rows(held / "episodes.csv")
    assert len(rows) == 4 * 2
    for r in rows:
        assert (int(r["env_seed"]), int(r["init_index"])) == tuple(want[r["task"]][int(r["episode"])])
    assert record(tiny_run, _cfg(starts="val", episodes=2), held, 1, 0, progress=False)
    capsys.readouterr()
    assert main(["table", "pointmass-goal", "--results", str(root), "--methods", "vqactflow", "--allow-mismatch"]) == 0
    out = capsys.readouterr().out
    rate = 100 * sum(int(r["success"]) for r in rows) / len(rows)
    assert f"| from its held-out demos' starts % | {rate:.1f} (8 ep) |" in out.replace(" | –", "")
    with pytest.raises(ValueError, match=r"eval.starts=val: .* has 2 validation demos .*, fewer than the 3 episodes"):
        evaluate(tiny_run, _cfg(starts="val", episodes=3), progress=False)
