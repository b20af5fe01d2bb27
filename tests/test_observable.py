"""On every scripted suite the demonstrator's action is a function of what the policy observes: no two
training samples of a task whose normalised observations are within OBS_TOL rms of each other have next
actions more than ACT_TOL rms apart, the steps just before and after a sample in its own demo aside
(a switch on an observed threshold: ``harness.stages.data.ambiguity``, ``skip_adjacent``; docs/ceilings.md).
A demonstrator that acts on a hidden counter (a grasp held for a fixed number of steps) labels one
resting observation "hold" several times and "move on" once, and fails here: robosuite-pick4's
version 1 demonstrator did, on its 25 milk demos (0.23 % of samples; version 2's, which version 3 keeps: 0 on every task;
``harness demos --suite robosuite-pick4 --ambiguity --obs-tol 0.005 --act-tol 0.5 --skip-adjacent``,
docs/results.md). At 5 demos per task version 1 passed too, so pick4 is checked at the cpu preset's
25 (3 min of demos: a slow test, which CI phase 2 runs).

libero-goal's version 1 demonstrators failed too (0.39 % of "wine bottle on top of the cabinet" at 10
demos per task): proportional control slowed the hand to a creep over a phase's last steps, so several
near-identical frames were labelled "keep moving" before one labelled "close". Version 2's minimum
approach speed (suites/libero_demos.py ``MIN_SPEED``) removed those, and failed here on one task still:
holding the wine bottle far out over the cabinet the hand sagged short of its target and hung, unmoving,
until the phase's step budget ran out. Version 3 ends that phase on the bottle's observed height and
passes; checked at 10 demos per task (100 demos, a slow test)."""
import pytest

from harness.protocol.config import resolve
from harness.stages.data import ambiguity
from harness.stages.pipeline import build_data

OBS_TOL, ACT_TOL = 0.005, 0.5  # rms, in the normaliser's units (observations: z-scores; actions: [-1, 1])

SUITES = [
    pytest.param("pointmass-goal", None, 10, id="pointmass-goal"),
    pytest.param("metaworld-goal", "metaworld", 5, id="metaworld-goal"),
    pytest.param("robosuite-pick4", "robosuite", 25, id="robosuite-pick4", marks=pytest.mark.slow),
    pytest.param("libero-goal", "libero", 10, id="libero-goal", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("suite, module, n_demos", SUITES)
def test_the_demonstrators_action_is_a_function_of_the_observation(tmp_path, monkeypatch, suite, module, n_demos):
    if module:
        pytest.importorskip(module)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    cfg = resolve("cpu", suite=suite, overrides=[f"data.n_demos={n_demos}"])
    data = build_data(cfg, tmp_path, progress=False)
    amb = ambiguity(data.train, OBS_TOL, ACT_TOL, skip_adjacent=True)
    assert set(amb) == set(data.train.task_ids) and all(v["n"] > 0 for v in amb.values())
    bad = {t: round(100 * v["next_action"], 2) for t, v in amb.items() if v["next_action"] > 0}
    assert not bad, f"{suite}: % of samples with a twin observation but another next action: {bad}"


def test_a_hidden_counter_is_caught():
    """The check's negative control: pointmass demos whose demonstrator first waits a counted 4 steps at
    rest (observation unchanged, action 0) before it moves are flagged; the same demos without the wait
    are not."""
    import numpy as np

    from harness.protocol.registry import make_suite
    from harness.stages.data import ChunkDataset, Normalizer
    from suites.base import Episode

    suite = make_suite("pointmass-goal")
    demos = suite.generate_demos(5, seed=0, progress=False)
    waited = [Episode(e.task_id, np.concatenate([np.repeat(e.obs[:1], 4, 0), e.obs]),
                      np.concatenate([np.zeros((4, e.actions.shape[1]), np.float32), e.actions])) for e in demos]
    for eps, flagged in ((demos, False), (waited, True)):
        ds = ChunkDataset(eps, suite.task_ids, 16, Normalizer.fit(eps))
        shares = [v["next_action"] for v in ambiguity(ds, OBS_TOL, ACT_TOL, skip_adjacent=True).values()]
        assert (min(shares) > 0) == flagged and (max(shares) > 0) == flagged, shares


def test_libero_scripts_approach_at_a_minimum_speed():
    """Version 2 of the LIBERO scripts (suites/libero_demos.py ``MIN_SPEED``): a phase that ends on its
    tolerance never commands less than MIN_SPEED, in the error's direction; counted holds, tracked pushes
    and phases ending on a condition stay proportional, and large errors are GAIN * error as before.
    Fails if the floor is lost (version 1's creep, the conflicts above) or spreads to the counted phases."""
    import numpy as np

    from suites.libero_demos import GAIN, MIN_SPEED, Phase, Script

    s = Script(env=None, phases=[])
    small, large = np.array([0.003, -0.004, 0.0]), np.array([0.05, 0.0, -0.02])
    v = s.position_action(Phase("reach", lambda: None, -1), small)
    assert np.isclose(np.linalg.norm(v), MIN_SPEED) and np.allclose(v / np.linalg.norm(v), small / np.linalg.norm(small))
    assert np.allclose(s.position_action(Phase("reach", lambda: None, -1), large), GAIN * large)
    for ph in (Phase("close", lambda: None, 1, hold=12), Phase("push", lambda: None, 1, track=True),
               Phase("lower", lambda: None, 1, until=lambda: False)):
        assert np.allclose(s.position_action(ph, small), GAIN * small), ph.name
    assert np.allclose(Script(env=None, phases=[], min_speed=0).position_action(Phase("r", lambda: None, -1), small),
                       GAIN * small)  # version 1's scripts
