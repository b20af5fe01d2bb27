"""Is the arm's starting pose what a LIBERO policy fails on? (issue 21) Evaluates a trained policy on the
suite's evaluation starts exactly as the evaluator does (``evaluator.run_group``: the same initial states,
fixture poses and sampling generators), except that after LIBERO loads each fixed initial state the arm's
joints are put back to the reset pose every demo of version <= 3 started from (the objects and fixtures
stay where the initial state put them). Prints the success per task and, paired with the ordinary
evaluation's episodes.csv, the episodes gained and lost. A diagnostic, not a benchmark: the starts differ
from LIBERO's.

Usage: experiments/arm_pose_probe.py RUN_DIR EVAL_DIR [EPISODES_PER_TASK]
"""
from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from harness.stages import evaluator as ev  # noqa: E402


def main(run_dir: str, eval_dir: str, episodes: int = 10) -> None:
    from suites import libero

    original = libero.LiberoEnv.reset

    def reset(self, *, seed=None, options=None):
        """LIBERO's fixed state, then the arm at its reset pose, then the settle steps (as reset does)."""
        k = int((options or {}).get("init_index", 0))
        if k < 0:
            return original(self, seed=seed, options=options)
        settle, libero.SETTLE_STEPS = libero.SETTLE_STEPS, 0
        try:
            original(self, seed=seed, options=options)
        finally:
            libero.SETTLE_STEPS = settle
        arm, d = self._arm, self.raw.sim.data
        d.qpos[arm._ref_joint_pos_indexes] = np.asarray(arm.init_qpos)
        d.qvel[arm._ref_joint_vel_indexes] = 0.0
        self.libero.set_init_state(self.libero.get_sim_state())
        for _ in range(settle):
            self.libero.step(np.asarray(libero.NOOP_ACTION))
        self._start = [self._place(t[1]) if t[0] == "object" else np.array(self.raw.sim.data.qpos[t[1]])
                       for t in self.targets]  # where the engaged test measures from: after settling
        return self._obs(), self._info()

    libero.LiberoEnv.reset = reset
    evaluate_paired(run_dir, eval_dir, episodes, "with the arm at the reset pose")


def evaluate_paired(run_dir: str, eval_dir: str, episodes: int, what: str) -> None:
    """Evaluate the policy of ``run_dir`` on the first ``episodes`` evaluation starts per task as the evaluator
    does (with whatever the caller patched into the env), paired with ``eval_dir``'s episodes.csv."""
    from harness.stages.pipeline import load_policy

    run = Path(run_dir)
    cfg = load_policy(run).cfg
    ev._init_worker(str(run), {"cfg_weight": 1.0, "critic_lambda": 0.0}, 1, None)
    suite = ev._W["suite"]
    with open(Path(eval_dir) / "episodes.csv") as f:
        before = {(r["task"], int(r["episode"])): int(r["success"]) for r in csv.DictReader(f)}
    base = {"suite": suite.name, "method": cfg.method}
    gained = lost = total = 0
    for task in suite.task_ids:
        wins = 0
        for e in range(episodes):
            row = ev.run_group([(task, e)], cfg.eval.n_exec, cfg.eval.temporal_ensemble, cfg.eval.seed, base)[0]
            s, b = int(row["success"]), before[(task, e)]
            wins, total = wins + s, total + s
            gained, lost = gained + (s > b), lost + (s < b)
        print(f"{task}: {wins}/{episodes} {what}, "
              f"{sum(before[(task, e)] for e in range(episodes))}/{episodes} from LIBERO's states", flush=True)
    n = episodes * len(suite.task_ids)
    ref = sum(before[(task, e)] for task in suite.task_ids for e in range(episodes))  # the episodes run here only
    print(f"all: {100 * total / n:.1f} % {what}, {100 * ref / n:.1f} % "
          f"from LIBERO's states; {gained} gained, {lost} lost")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 10)
