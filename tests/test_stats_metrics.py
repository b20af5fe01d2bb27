"""Statistics against hand-computed values, the jerk metric against an analytic trajectory, and
trainer resume."""
import math

import numpy as np
import pytest
import torch

from harness.protocol.stats import bootstrap_mean, mean_std, paired_difference, wilson
from harness.stages.metrics import jerk
from harness.stages.trainer import LoopConfig, lr_at, train


def test_wilson_hand_computed():
    # 8 of 10: p = 0.8, z = 1.96: centre = (0.8 + 0.19208) / 1.38416, half = 1.96 sqrt(0.016 + 0.0096040) / 1.38416
    lo, hi = wilson(8, 10)
    z = 1.959963984540054
    centre = (0.8 + z * z / 20) / (1 + z * z / 10)
    half = z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400) / (1 + z * z / 10)
    assert (lo, hi) == pytest.approx((centre - half, centre + half))
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)  # textbook value for 8/10
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0
    assert all(math.isnan(v) for v in wilson(0, 0))


def test_mean_std_and_bootstrap():
    m, s = mean_std([0.2, 0.4, 0.9])
    assert m == pytest.approx(0.5) and s == pytest.approx(math.sqrt(((0.3) ** 2 + 0.1 ** 2 + 0.4 ** 2) / 3))
    lo, hi = bootstrap_mean([0.5] * 6)
    assert lo == hi == 0.5
    lo, hi = bootstrap_mean([0.0, 1.0] * 10)
    assert lo < 0.5 < hi


def test_paired_difference_hand_computed():
    a = {("t", 0): 0, ("t", 1): 1, ("t", 2): 0, ("t", 3): 1, ("u", 0): 1}
    b = {("t", 0): 1, ("t", 1): 1, ("t", 2): 1, ("t", 3): 0}  # ("u", 0) unpaired: left out
    d = paired_difference(a, b)
    diffs = np.array([1, 0, 1, -1])
    assert d["n"] == 4 and d["diff"] == pytest.approx(0.25)
    se = diffs.std(ddof=1) / 2
    assert (d["lo"], d["hi"]) == pytest.approx((0.25 - 1.959963984540054 * se, 0.25 + 1.959963984540054 * se))


def test_jerk_of_cubic_is_its_analytic_value():
    # x(t) = 2 t^3 (m): jerk = 12 m/s^3 everywhere; the third finite difference of a cubic is exact
    dt = 0.0125
    t = np.arange(40) * dt
    pos = np.stack([2 * t**3, np.zeros_like(t), -t**3], axis=1)  # jerk vector (12, 0, -6)
    peak, rms = jerk(pos, dt)
    assert peak == pytest.approx(math.sqrt(12**2 + 6**2), rel=1e-6)
    assert rms == pytest.approx(peak, rel=1e-6)
    assert math.isnan(jerk(pos[:3], dt)[0])


def test_lr_schedule_warmup_then_cosine():
    cfg = LoopConfig(steps=100, batch_size=1, lr=1.0, warmup=10)
    assert lr_at(0, cfg) == pytest.approx(0.1) and lr_at(9, cfg) == pytest.approx(1.0)
    assert lr_at(10, cfg) == pytest.approx(1.0) and lr_at(100, cfg) == pytest.approx(0.0, abs=1e-12)


class Tiny(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(3, 1)

    def loss(self, batch):
        noise = torch.randn(len(batch["x"]), 1) * 0.01  # uses the global RNG, which resume restores
        err = ((self.lin(batch["x"]) + noise - batch["y"]) ** 2).mean()
        return err, {"mse": err.item()}


def test_trainer_resume_is_exact(tmp_path):
    g = torch.Generator().manual_seed(0)
    X, Y = torch.randn(64, 3, generator=g), torch.randn(64, 1, generator=g)
    cfg = LoopConfig(steps=30, batch_size=8, lr=1e-2, warmup=3, ckpt_every=10, log_every=5)

    def make(fail_at=None):
        calls = {"n": 0}

        def batch(idx):
            calls["n"] += 1
            if fail_at and calls["n"] > fail_at:
                raise KeyboardInterrupt
            return {"x": X[idx], "y": Y[idx]}
        return batch

    torch.manual_seed(1)
    straight = Tiny()
    train(straight, 64, make(), cfg, tmp_path / "a", progress=False)
    torch.manual_seed(1)
    broken = Tiny()
    with pytest.raises(KeyboardInterrupt):
        train(broken, 64, make(fail_at=25), cfg, tmp_path / "b", progress=False)
    torch.manual_seed(1)
    resumed = Tiny()  # a fresh process would build a fresh model: the checkpoint at step 20 restores it
    train(resumed, 64, make(), cfg, tmp_path / "b", progress=False)
    for p, q in zip(straight.parameters(), resumed.parameters()):
        assert torch.equal(p, q)
    rows_a = (tmp_path / "a" / "train.csv").read_text().splitlines()
    rows_b = (tmp_path / "b" / "train.csv").read_text().splitlines()
    assert [r.split(",")[:2] for r in rows_a] == [r.split(",")[:2] for r in rows_b]  # no duplicated rows


# ---- IQM, stratified bootstrap, probability of improvement, paired differences, power ---------------
from harness.protocol import stats  # noqa: E402


def test_iqm_hand_computed_and_like_scipy_trim_mean():
    assert stats.iqm(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert stats.iqm([0.0, 1.0, 1.0, 1.0, 100.0]) == pytest.approx(1.0)  # int(1.25) = 1 trimmed each end
    x = np.random.default_rng(0).random((3, 8))
    assert stats.iqm(x) == pytest.approx(np.sort(x.ravel())[6:18].mean())
    scipy = pytest.importorskip("scipy.stats")  # a cross-check where scipy is installed
    assert stats.iqm(x) == pytest.approx(scipy.trim_mean(x, 0.25, axis=None))


def test_stratified_bootstrap_is_stratified_by_task_and_two_level():
    rates = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])  # 3 seeds agree on every task
    n = np.full_like(rates, 10, dtype=int)
    # tasks are strata, never resampled: with identical seeds, rliable's run-level bootstrap has zero width
    point, lo, hi = stats.stratified_bootstrap(rates, n, "mean", episodes=False)
    assert point == lo == hi == 0.5
    # rates of exactly 0 and 1 re-draw as themselves: the episode level adds no width either
    assert stats.stratified_bootstrap(rates, n, "mean")[1:] == (0.5, 0.5)
    # one seed of 50 % per task: the episode level gives a real interval, and it narrows with n
    one = np.array([[0.5, 0.5]])
    w10 = np.diff(stats.stratified_bootstrap(one, 10, "mean")[1:])[0]
    w100 = np.diff(stats.stratified_bootstrap(one, 100, "mean")[1:])[0]
    assert 0 < w100 < w10
    # the episode-level width matches the binomial standard error of the pooled mean (20 episodes)
    assert stats.bootstrap_se(one, 10, "mean", reps=20000) == pytest.approx(np.sqrt(0.25 / 20), rel=0.05)
    # deterministic for a seed
    assert stats.stratified_bootstrap(one, 10, "iqm", seed=3) == stats.stratified_bootstrap(one, 10, "iqm", seed=3)


def test_stratified_bootstrap_against_rliable_where_installed():
    rly = pytest.importorskip("rliable.library")
    from rliable import metrics as rmetrics

    x = np.random.default_rng(1).random((5, 6))
    ours = stats.stratified_bootstrap(x, 1, "iqm", reps=4000, episodes=False)
    points, intervals = rly.get_interval_estimates({"a": x}, lambda s: np.array([rmetrics.aggregate_iqm(s)]), reps=4000)
    lo, hi = intervals["a"][:, 0]
    assert ours[0] == pytest.approx(rmetrics.aggregate_iqm(x)) == pytest.approx(points["a"][0])
    assert (ours[1], ours[2]) == pytest.approx((lo, hi), abs=0.03)


def test_probability_of_improvement_hand_computed():
    a = np.array([[0.2, 0.5], [0.4, 0.5]])  # 2 seeds x 2 tasks
    b = np.array([[0.3, 0.5]])
    # task 0: b = 0.3 beats 0.2, loses to 0.4 -> 1/2; task 1: ties -> 1/2
    assert stats.probability_of_improvement(a, b) == pytest.approx(0.5)
    assert stats.probability_of_improvement(a, a + 1) == 1.0 and stats.probability_of_improvement(a + 1, a) == 0.0


def test_paired_difference_by_bootstrap_hand_computed():
    a = np.zeros((2, 3, 10))
    b = a.copy()
    b[:, 0, :5] = 1  # b succeeds on half of task 0's paired episodes, elsewhere both fail
    res = stats.paired(a, b)
    assert res["diff"] == pytest.approx(5 / 30) and res["only_b"] == pytest.approx(5 / 30) and res["only_a"] == 0
    assert res["lo"] < res["diff"] < res["hi"] and res["lo"] > 0  # both seeds agree: clearly positive
    assert res["p_improve"] == pytest.approx((1 + 0.5 + 0.5) / 3)
    same = stats.paired(b, b)
    assert same["diff"] == same["lo"] == same["hi"] == 0.0
    with pytest.raises(ValueError, match="same"):
        stats.paired(a, b[:1])


def test_detectable_difference_and_plan_power():
    k = stats.z(0.975) + stats.z(0.8)
    assert k == pytest.approx(2.8016, abs=1e-3)
    assert stats.detectable_difference(0.03, 0.04) == pytest.approx(k * 0.05)
    # 8 tasks x 3 seeds x 20 episodes, worst case: 2.8 * sqrt(2 * 0.25 / 480) = 9.0 points
    se = math.sqrt(stats.cell_variance(8, 3, 20))
    assert stats.detectable_difference(se, se) == pytest.approx(k * math.sqrt(0.5 / 480))
    plan = stats.plan_power(0.10, tasks=8, seed_sd=0.0)
    S1 = dict((s, e) for s, e, _ in plan)
    assert S1[3] == 17 and all(m <= 0.10 for _, _, m in plan)  # 2.8 sqrt(0.5 / (24 E)) <= 0.1 first at E = 17
    # between-seed spread: some seed counts can never reach the target
    assert len(stats.plan_power(0.05, tasks=2, seed_sd=0.2, max_seeds=3)) == 0


@pytest.mark.parametrize("s, n, look, lo, hi", [
    # alpha_k = 0.05 / (k (k + 1)); half-width sqrt(ln(2 / alpha_k) / (2 n)), worked by hand:
    (30, 40, 3, 0.75 - 0.277799, 1.0),    # a = 1/240: ln 480 = 6.173786, / 80 -> 0.077172, sqrt 0.277799
    (120, 400, 10, 0.3 - 0.102405, 0.3 + 0.102405),  # a = 1/2200: ln 4400 = 8.389360, / 800, sqrt 0.102405
    (0, 8, 2, 0.0, 0.585269),             # a = 1/120: ln 240 = 5.480639, / 16 -> 0.342540, sqrt 0.585269
])
def test_the_anytime_interval_against_a_hand_computation(s, n, look, lo, hi):
    from harness.protocol.stats import anytime_interval

    m, got_lo, got_hi = anytime_interval(s, n, look)
    assert m == s / n and got_lo == pytest.approx(lo, abs=2e-6) and got_hi == pytest.approx(hi, abs=2e-6)


def test_the_anytime_interval_covers_the_truth_at_every_look_and_at_the_stop():
    """Coverage by simulation, as the evaluator uses it (--until-ci W: one episode per task per round,
    a check after every round, stop once the half-width is <= W): over 2000 simulated sequences per
    true rate, the chance that the interval misses the true rate at ANY of 40 looks is at most alpha
    (5 %); so is the miss rate at the stopping look. And it is not vacuous: it narrows as n grows."""
    from harness.protocol.stats import anytime_interval

    rng = np.random.default_rng(0)
    tasks, looks, sims = 4, 40, 2000
    for p in (0.1, 0.5, 0.85):
        outcomes = rng.random((sims, looks * tasks)) < p
        ever_missed = stop_missed = 0
        for seq in outcomes:
            cum = np.cumsum(seq)
            missed, stopped = False, False
            for k in range(1, looks + 1):
                n = k * tasks
                m, lo, hi = anytime_interval(int(cum[n - 1]), n, k)
                miss = not (lo <= p <= hi)
                missed |= miss
                if not stopped and max(m - lo, hi - m) <= 0.3:
                    stopped, stop_missed = True, stop_missed + miss
            ever_missed += missed
        assert ever_missed / sims <= 0.05, (p, ever_missed / sims)
        assert stop_missed / sims <= 0.05, (p, stop_missed / sims)
    assert anytime_interval(80, 160, 40)[2] - anytime_interval(80, 160, 40)[1] < 0.4
