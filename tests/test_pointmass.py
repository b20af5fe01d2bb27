"""pointmass-goal's success check, outcomes and demonstrator, tested on the env itself (the learning checks
elsewhere rely on them): success holds inside the radius and only for the instructed corner, another
corner is a wrong task, and an instruction-blind controller scores exactly chance."""
from __future__ import annotations

import numpy as np
import pytest

from suites.base import EpisodeSummary
from suites.pointmass import GOALS, RADIUS, PointmassGoal, expert_action

SUITE = PointmassGoal()


def _at(env, pos):
    """Put the mass at ``pos`` at rest and take one zero-action step there (it does not move)."""
    env.reset(seed=0)
    env.pos, env.vel = np.asarray(pos, dtype=np.float64), np.zeros(2)
    _, reward, term, trunc, info = env.step(np.zeros(2))
    assert np.allclose(env.pos, pos)
    return reward, info


@pytest.mark.parametrize("task", list(GOALS))
def test_success_holds_inside_the_radius_of_the_instructed_corner_only(task):
    env = SUITE.make_env(task)
    goal = np.array(GOALS[task])
    for direction in ((1, 0), (0, -1), (0.6, 0.8)):
        d = np.array(direction)
        reward, info = _at(env, goal + 0.98 * RADIUS * d)
        assert info["success"] is True and reward == 1.0 and info["achieved"] == (task,)
        reward, info = _at(env, goal + 1.02 * RADIUS * d)
        assert info["success"] is False and reward == 0.0 and info["achieved"] == ()
    for other, g in GOALS.items():
        if other != task:
            _, info = _at(env, g)
            assert info["success"] is False and info["achieved"] == (other,)
    _, info = _at(env, (0.0, 0.0))
    assert info["success"] is False and info["achieved"] == ()


def test_outcomes_from_rollout_summaries():
    def summary(*infos):
        s = EpisodeSummary()
        for i in infos:
            s.add(i)
        return s

    env = SUITE.make_env("top-left")
    assert SUITE.outcome("top-left", summary(_at(env, GOALS["top-left"])[1])) == "success"
    assert SUITE.outcome("top-left", summary(_at(env, GOALS["bottom-right"])[1])) == "wrong_task"
    assert SUITE.outcome("top-left", summary(_at(env, (0.0, 0.3))[1])) == "timeout"
    # reaching the right corner after a wrong one is still a success
    assert SUITE.outcome("top-left", summary(_at(env, GOALS["top-right"])[1], _at(env, GOALS["top-left"])[1])) == "success"


def _rollout(task: str, target: str, seed: int) -> bool:
    """One episode of ``task`` driven by the expert towards ``target``'s corner; success at any step."""
    env = SUITE.make_env(task)
    obs, _ = env.reset(seed=seed, options={"init_index": seed})
    rng = np.random.default_rng(seed)
    s = EpisodeSummary()
    for _ in range(SUITE.max_steps):
        obs, _, _, _, info = env.step(expert_action(obs, np.array(GOALS[target]), rng))
        s.add(info)
    return SUITE.outcome(task, s) == "success"


def test_the_demonstrator_succeeds_and_an_instruction_blind_controller_scores_chance():
    """The negative control of the learning checks: the observation (position, velocity) does not say which
    corner is meant, so a controller that ignores the instruction (here: the expert, always heading for
    the top-left corner) succeeds on exactly the episodes whose task is that corner, 1 in 4; the
    instructed expert succeeds on all of them."""
    episodes = [(task, e) for task in GOALS for e in range(5)]
    instructed = [_rollout(task, task, e) for task, e in episodes]
    blind = [_rollout(task, "top-left", e) for task, e in episodes]
    assert sum(instructed) == len(episodes)
    assert sum(blind) == len(episodes) // 4 and all(ok for (task, _), ok in zip(episodes, blind) if task == "top-left")
