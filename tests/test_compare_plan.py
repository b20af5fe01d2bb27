"""`harness compare` (paired comparisons) and `harness plan` (power) through the CLI, on fixture rows."""
from __future__ import annotations

import re

import pytest

from harness.cli import main
from harness.protocol.registry import make_suite
from tests.fixtures.rows import write_eval

TASKS = make_suite("pointmass-goal").task_ids


def _two_cells(root, seeds=(0, 1), b_seeds=None):
    for s in seeds:  # A: episodes 0-4 of 10 succeed; B: episodes 0-6 (a superset, so B >= A on every pair)
        write_eval(root, "pointmass-goal", "vqactflow", TASKS, K=32, episodes=10, seed=s, success=lambda t, e: e < 5)
    for s in b_seeds or seeds:
        write_eval(root, "pointmass-goal", "vqactflow", TASKS, K=32, cfg_weight=2.0, episodes=10, seed=s,
                   success=lambda t, e: e < 7)


def test_compare_gives_the_paired_difference_and_probability_of_improvement(tmp_path, capsys):
    _two_cells(tmp_path)
    assert main(["compare", "vqactflow", "vqactflow:w=2", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "B = vqactflow w=2 vs A = vqactflow w=1" in out and "2 seed(s) x 4 tasks x 10 episodes" in out
    assert "B - A = +20.0 points" in out
    lo, hi = map(float, re.search(r"95 % CI \[([-+\d.]+), ([-+\d.]+)\]", out).groups())
    assert 0 < lo < 20 < hi  # paired: the pairs where only B succeeded (2 of 10 in every task) carry it
    assert "only B succeeded: 20.0 %; only A: 0.0 %" in out and "P(B > A) = 1.00" in out
    assert "resolved: the interval excludes 0" in out


def test_compare_refuses_unpaired_cells_and_names_bad_input(tmp_path, capsys):
    _two_cells(tmp_path, seeds=(0, 1), b_seeds=(0,))
    assert main(["compare", "vqactflow", "vqactflow:w=2", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "train_seeds" in capsys.readouterr().err
    assert main(["compare", "vqactflow:w=two", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs a number" in err
    assert main(["compare", "vqactflow:x=1", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "key one of w, lambda, step, K, tau" in capsys.readouterr().err
    assert main(["compare", "vqactflow:w=5", "vqactflow", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 2
    assert "no evaluation of vqactflow w=5" in capsys.readouterr().err


def test_a_temperature_cell_is_its_own_cell_and_never_stands_in_for_the_papers_sampler(tmp_path, capsys):
    """eval.temperature != 1 is a sampler ablation: `compare` names it with tau=, its label says so, and a
    selector without tau (the paper tables', the claims') never picks it, even when it is the only cell."""
    write_eval(tmp_path, "pointmass-goal", "vqactflow", TASKS, K=32, episodes=10, temperature=0.25,
               success=lambda t, e: e < 7)
    assert main(["compare", "vqactflow", "vqactflow:tau=0.25", "--suite", "pointmass-goal",
                 "--results", str(tmp_path)]) == 2
    assert "no evaluation of vqactflow w=1" in capsys.readouterr().err  # tau = 1 is missing, not replaced
    write_eval(tmp_path, "pointmass-goal", "vqactflow", TASKS, K=32, episodes=10, success=lambda t, e: e < 5)
    assert main(["compare", "vqactflow", "vqactflow:tau=0.25", "--suite", "pointmass-goal",
                 "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "B = vqactflow w=1 τ=0.25 vs A = vqactflow w=1" in out and "B - A = +20.0 points" in out


def test_plan_prints_designs_that_reach_the_target(tmp_path, capsys):
    assert main(["plan", "--detect", "10", "--suite", "pointmass-goal", "--seed-sd", "0", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if re.match(r"\| \d+ \| \d+ \|", ln)]
    assert rows and all(float(r.split("|")[3].split()[0]) <= 10.0 for r in rows)
    # 4 tasks, 1 seed, no seed spread: 2.8 sqrt(2 * 0.25 / (4 E)) <= 0.1 first at E = 99
    assert rows[0].startswith("| 1 | 99 |")
    _two_cells(tmp_path, seeds=(0, 1, 2))
    assert main(["plan", "--detect", "10", "--suite", "pointmass-goal", "--results", str(tmp_path)]) == 0
    assert "measured on 2 multi-seed cell(s)" in capsys.readouterr().out
    assert main(["plan", "--detect", "150", "--results", str(tmp_path)]) == 2


def _cluster_plan(tmp_path, capsys, *extra):
    main(["reproduce", "--preset", "paper", "--backend", "ray", "--dry-run", "--results", str(tmp_path), "--quiet",
          "--set", "train.device=cuda", "--set", "eval.device=cuda", *extra])
    return capsys.readouterr()


def test_cluster_dry_run_lists_every_cell_with_resources_and_gpu_hours(tmp_path, capsys):
    import json
    import math

    costs = tmp_path / "costs.json"
    costs.write_text(json.dumps({"train_s_per_step": {m: 0.036 for m in ("vqactflow", "discrete_policy", "cfm",
                                                                         "vqbet", "mtact")},
                                 "tokenizer_s_per_step": 0.18, "critic_s_per_step": 0.18,  # 1 h per 20000 steps
                                 "chunk_ms": {"unguided": 100.0, "cfg": 200.0, "critic": 150.0, "cfg+critic": 250.0},
                                 "device": "test GPU", "source": "test"}))
    out = _cluster_plan(tmp_path, capsys, "--costs", str(costs))
    lines = out.out.splitlines()
    evals = [ln for ln in lines if ln.strip().startswith("eval ")]
    trains = [ln for ln in lines if ln.strip().startswith("train ")]
    toks = [ln for ln in lines if ln.strip().startswith("tokenizer ")]
    crits = [ln for ln in lines if ln.strip().startswith("critic ")]
    m = re.search(r"(\d+) cells x 3 training seed", out.err)
    assert m and len(evals) == 3 * int(m.group(1)) == 81  # every evaluation of the plan, once
    assert re.search(rf"{len(toks)} tokenizer\(s\), {len(trains)} policy training\(s\), {len(crits)} critic", out.err)
    assert all("1 CPU + 1 GPU" in ln and ln.split()[-1] == "1.00" for ln in trains + toks + crits)  # 1 h each
    assert all("1 CPU + 0.25 GPU" in ln for ln in evals)
    suite = make_suite("metaworld-goal")
    unguided = next(ln for ln in evals if "(unguided)" in ln)
    hand = 20 * len(suite.task_ids) * math.ceil(suite.max_steps / 8) * 0.100 / 3600  # episodes x chunks x 100 ms
    assert float(unguided.split()[-1]) == pytest.approx(hand, abs=0.005)
    assert int(unguided.split()[-2]) == math.ceil(20 * len(suite.task_ids) / 20)  # shards of 20 episodes
    total = re.search(r"total: ([\d.]+) GPU-hours \(([\d.]+) training", out.out)
    assert float(total.group(2)) == pytest.approx(len(trains) + len(toks) + len(crits), abs=0.05)
    assert "train on the CPU" not in out.out


def test_cluster_dry_run_names_bad_costs_and_cpu_cells(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"chunk_ms": {}}')
    assert main(["reproduce", "--preset", "paper", "--dry-run", "--results", str(tmp_path), "--costs", str(bad)]) == 2
    assert "missing critic_s_per_step, tokenizer_s_per_step, train_s_per_step" in capsys.readouterr().err
    assert main(["reproduce", "--preset", "paper", "--results", str(tmp_path), "--costs", str(bad)]) == 2
    assert "--costs is read by --dry-run only" in capsys.readouterr().err
    main(["reproduce", "--preset", "paper", "--backend", "ray", "--dry-run", "--results", str(tmp_path), "--quiet"])
    assert "81 of 81 evaluation(s) train on the CPU" in capsys.readouterr().out


def test_gpu_costs_writes_what_the_check_measured(tmp_path, capsys):
    """bench/gpu_costs.py (the last step of bench/gpu_check.sh): measured latencies and s/step replace
    the defaults, the other methods scale with VQActFlow, and the file feeds the cluster plan."""
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import gpu_costs

    from harness.scale.plans import DEFAULT_COSTS, load_costs

    bench = tmp_path / "bench"
    bench.mkdir()
    rows = "config,median_ms\nunguided,100\ncfg,190\ncritic,140\ncfg+critic,230\n"
    for autocast in ("none", "bf16"):
        (bench / f"latency-paper-cuda-{autocast}-b1.csv").write_text(rows)
    run = tmp_path / "runs" / "pointmass-goal" / "vqactflow" / "k"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"train_s": 30.0, "step": 300}))
    out = tmp_path / "costs.json"
    gpu_costs.main(["--results", str(tmp_path), "--device", "cuda", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "| cfg | 288.9 | 1.86x | 190.0 | 1.90x |" in printed
    costs = load_costs(out)
    default = json.loads(DEFAULT_COSTS.read_text())["train_s_per_step"]
    assert costs["chunk_ms"] == {"unguided": 100.0, "cfg": 190.0, "critic": 140.0, "cfg+critic": 230.0}
    assert costs["train_s_per_step"]["vqactflow"] == pytest.approx(0.1)
    assert costs["train_s_per_step"]["cfm"] == pytest.approx(0.1 * default["cfm"] / default["vqactflow"])
    assert "measured by bench/gpu_check.sh" in costs["source"]


@pytest.mark.parametrize("plan", ["cpu-libero", "cpu-pick4", "cpu-bimanual"])
def test_the_robot_suite_plans_print_an_estimate_within_two_and_a_half_hours(plan, tmp_path, capsys):
    """Issue 21's plans fit 2.5 h on the 2-core machine by their printed estimate (from an empty root: the
    defaults in harness/scale/plans.py). Fails if a plan grows past the budget, or if a robot suite's episodes
    fall back to the 1.5 s default again (libero-goal's are 12 s: the estimate would be under an hour)."""
    from harness.scale.plans import DEFAULT_EPISODE_S

    assert main(["reproduce", "--plan", plan, "--dry-run", "--results", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr()
    line = next(x for x in (out.out + out.err).splitlines() if "estimated" in x)
    m = re.search(r"estimated (?:(\d+) h )?(\d+) min", line)
    minutes = 60 * int(m.group(1) or 0) + int(m.group(2))
    assert minutes <= 150, line
    assert DEFAULT_EPISODE_S["libero-goal"] >= 10 and DEFAULT_EPISODE_S["robosuite-bimanual"] >= 20
    if plan == "cpu-libero":
        assert minutes >= 60, line  # 700 LIBERO episodes alone are 70 min on 2 workers at 12 s


def _estimate_line(root, capsys, plan="repro-ci"):
    assert main(["reproduce", "--plan", plan, "--dry-run", "--results", str(root), "--quiet"]) == 0
    out = capsys.readouterr()
    return next(x for x in (out.out + out.err).splitlines() if "estimated" in x)


def test_a_plan_estimate_counts_the_demos_it_must_generate_and_calibrates_on_cached_ones(tmp_path, capsys):
    """The printed estimate includes the scripted demos a plan still has to generate (libero-goal's 500
    demos are 23 min here, more than a tokenizer), drops them once the cache file exists, and takes the
    seconds per demo a cache's timing sidecar recorded over the default (the cache's own bytes hold no
    timing: tests/test_reliability.py regenerates one byte for byte). Fails if demos are left out of the estimate
    again, or the recorded seconds are not read."""
    import numpy as np

    from harness.protocol import store
    from harness.scale.plans import throughput
    from harness.stages.data import (
        demo_cache_path,
        demo_timing_path,
        read_demo_seconds,
        write_demos,
    )
    from suites.base import Episode

    line = _estimate_line(tmp_path, capsys)
    assert "2 demo set(s)" in line, line  # pointmass-goal and metaworld-goal, 10 demos per task
    suite = make_suite("pointmass-goal")
    eps = [Episode(t, np.zeros((5, suite.obs_dim), np.float32), np.zeros((5, suite.action_dim), np.float32))
           for t in suite.task_ids for _ in range(10)]
    path = demo_cache_path(store.cache_dir(tmp_path), suite, 10, 0)
    path.parent.mkdir(parents=True)
    write_demos(path, eps)
    assert read_demo_seconds(path) is None  # no timing sidecar: the default stays
    store.write_json(demo_timing_path(path), {"seconds": 7.5 * len(eps), "demos": len(eps)})
    assert read_demo_seconds(path) == pytest.approx(7.5)
    assert "1 demo set(s)" in _estimate_line(tmp_path, capsys)
    tp = throughput(tmp_path, "pointmass-goal")
    assert tp["demo"] == pytest.approx(7.5) and "demo cache" in tp["source"]["demo"]


def test_a_plan_estimate_counts_the_demo_frames_it_must_render_and_calibrates_on_a_stopped_render(tmp_path, capsys):
    """An image cell of scripted demos first renders every demo's frames (libero-goal: about 12 s per demo
    here, 1 h 35 min for 500, more than its training): the estimate counts them, and a stopped render's
    parts (one file per demo) both shrink the count and give the measured seconds per demo. Fails if the
    render is left out of the estimate again (it was, until 2026-12-18)."""
    import os

    from harness.protocol import store
    from harness.scale.plans import DEFAULT_RENDER_S, estimate, load_plan, plan_cells
    from harness.stages.data import image_cache_path

    line = _estimate_line(tmp_path, capsys, plan="libero-goal-powered-extra")
    assert "500 demo(s) to render for images" in line, line
    cells = plan_cells(load_plan("libero-goal-powered-extra"), "libero-goal")
    image = [pc for pc in cells if pc.cfg.obs.mode == "image"]
    before = estimate(image, tmp_path, 2)
    suite, cfg = make_suite("libero-goal"), image[0].cfg
    cache = image_cache_path(store.cache_dir(tmp_path), suite, cfg.data.n_demos, cfg.data.demo_seed,
                             suite.camera_names(cfg.obs.cameras), cfg.obs.image_size)
    parts = cache.parent / f"{cache.name}.parts"
    parts.mkdir(parents=True)
    for i in range(4):  # four demos rendered 30 s apart, then the render stopped
        f = parts / f"{i:016x}.npz"
        f.write_bytes(b"x")
        os.utime(f, (1e9 + 30 * i, 1e9 + 30 * i))
    after = estimate(image, tmp_path, 2)
    assert (before["renders"], after["renders"]) == (500, 496)
    assert after["seconds"] - before["seconds"] == pytest.approx(496 * 30 - 500 * DEFAULT_RENDER_S["libero-goal"])


def test_the_libero_goal_powered_plan_holds_issue_22s_cells_on_shared_starts():
    """Priorities 1-3 of issue 22 in libero-goal-powered (VQActFlow at w = 1, 2, 4, 8; Discrete Policy at
    1, 2 and 4; the critic at w = 2 and 4 with both step rules; MT-ACT, CFM and VQ-BeT), priority 4 in its extra
    plan, at least 20 episodes per task, one recipe for every cell (so every pair of cells shares its
    starts and its demos), the extra plan's cells on the main plan's demos and tokenizer recipe, and the
    codebook flows on unit-rms codes. Fails if a cell is dropped or a cell's protocol drifts from the others'."""
    from harness.scale.plans import load_plan, plan_cells

    main_cells = plan_cells(load_plan("libero-goal-powered"), "libero-goal")
    have = {(pc.cfg.method, pc.cfg.eval.cfg_weight, pc.cfg.eval.critic_lambda,
             pc.cfg.eval.critic_step if pc.cfg.eval.critic_lambda else "-") for pc in main_cells}
    want = {("vqactflow", w, 0.0, "-") for w in (1.0, 2.0, 4.0, 8.0)} | \
           {("discrete_policy", w, 0.0, "-") for w in (1.0, 2.0, 4.0)} | \
           {("vqactflow", w, 1.0, step) for w in (2.0, 4.0) for step in ("eq11", "unit")} | \
           {(m, 1.0, 0.0, "-") for m in ("mtact", "cfm", "vqbet")}
    assert have == want
    extra = plan_cells(load_plan("libero-goal-powered-extra"), "libero-goal")
    assert {(pc.cfg.tokenizer.codebook_size, pc.cfg.obs.mode, pc.cfg.eval.cfg_weight) for pc in extra} == \
        {(128, "state", 1.0), (1024, "state", 1.0), (512, "image", 1.0), (512, "image", 4.0)}
    for pc in main_cells + extra:
        c, ref = pc.cfg, main_cells[0].cfg
        assert c.data.suite == "libero-goal" and c.eval.episodes >= 20
        assert (c.data.n_demos, c.data.demo_seed, c.train.steps, c.eval.episodes, c.eval.starts, c.eval.seed) == \
            (ref.data.n_demos, ref.data.demo_seed, ref.train.steps, ref.eval.episodes, ref.eval.starts, ref.eval.seed)
        if pc.cfg.method in ("vqactflow", "discrete_policy") and c.tokenizer.codebook_size == 512:
            assert c.tokenizer == ref.tokenizer
        if pc.cfg.method in ("vqactflow", "discrete_policy"):  # the codebook flows on unit-rms codes (issue 21)
            assert c.methods[pc.cfg.method]["latent_scale"] == "codebook_rms"


def test_paired_plan_sizes_episodes_from_the_discordant_share(tmp_path, capsys):
    """harness plan --paired: n = (z.975 + z.8)^2 (d - delta^2) / delta^2 episode pairs (d = 0.2, 8 points:
    238 pairs, 24 per libero-goal task); d measured from two cells of one trained policy (CFG weights),
    preferred over pairs of different policies; --discordance without --paired is refused. Fails if the
    formula, the measured share or the pair choice changes."""
    from harness.analysis.compare import measured_discordance, paired_plan

    out = paired_plan(tmp_path, "libero-goal", 8, discordance=0.2)
    assert "| 0.200 (given) | 24 | 240 |" in out
    assert "| 0.100 | 12 | 120 | 6.1 points |" in out  # ceil(7.849 * 0.0936 / 0.0064) = 115 -> 12 per task
    suite = make_suite("metaworld-goal")
    T = suite.task_ids
    # w = 1 succeeds on episodes 0-4 of 10, w = 4 on 1-5: 2 of 10 pairs differ in every task (d = 0.2)
    write_eval(tmp_path, "metaworld-goal", "vqactflow", T, cfg_weight=1.0, K=128, episodes=10,
               success=lambda t, e: e < 5)
    write_eval(tmp_path, "metaworld-goal", "vqactflow", T, cfg_weight=4.0, K=128, episodes=10,
               success=lambda t, e: 1 <= e < 6)
    write_eval(tmp_path, "metaworld-goal", "mtact", T, episodes=10, success=lambda t, e: e >= 5)  # another policy
    d, n, which = measured_discordance(tmp_path, "metaworld-goal")
    assert (round(d, 6), n) == (0.2, 1) and "one trained policy" in which
    assert main(["plan", "--suite", "metaworld-goal", "--detect", "8", "--paired", "--results", str(tmp_path)]) == 0
    assert "d = 0.200 (measured" in capsys.readouterr().out
    assert main(["plan", "--suite", "metaworld-goal", "--detect", "8", "--discordance", "0.2",
                 "--results", str(tmp_path)]) != 0
    assert "--paired" in capsys.readouterr().err
