"""Does a LIBERO policy over-read the arm's joint angles? (issue 21) The arm-pose probe
(experiments/arm_pose_probe.py) puts the arm back to its reset pose, which changes both what the policy
observes and the arm it moves. This probe changes only the observation: the episodes run from LIBERO's own
states, as the evaluator runs them, and the state vector the policy reads holds the arm's joint angles
minus their start offset from the reset pose (the same offset all episode long), so that the joints read as
if the arm had started at the reset pose while the hand's pose and everything else are as observed. If the
policy scores as in the arm-pose probe, its failures at LIBERO's states come from what it reads in the
joint angles; if it scores as in the plain evaluation, from the arm it moves. A diagnostic, not a benchmark.

Usage: experiments/joint_input_probe.py RUN_DIR EVAL_DIR [EPISODES_PER_TASK]
"""
from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from arm_pose_probe import evaluate_paired  # noqa: E402


def main(run_dir: str, eval_dir: str, episodes: int = 10) -> None:
    from suites import libero

    (name, off, n), = libero.LiberoGoal.state_blocks
    reset, state = libero.LiberoEnv.reset, libero.LiberoEnv.state

    def shifted_state(self):
        st = state(self)
        if getattr(self, "_joint_offset", None) is not None:
            st = st.copy()
            st[off:off + n] -= self._joint_offset.astype(st.dtype)
        return st

    def shifted_reset(self, *, seed=None, options=None):
        self._joint_offset = None
        obs, info = reset(self, seed=seed, options=options)
        if int((options or {}).get("init_index", 0)) >= 0:
            self._joint_offset = state(self)[off:off + n] - np.asarray(self._arm.init_qpos, dtype=np.float64)
            obs = self._obs()
        return obs, info

    libero.LiberoEnv.reset, libero.LiberoEnv.state = shifted_reset, shifted_state
    evaluate_paired(run_dir, eval_dir, episodes, "with the joints read as from the reset pose")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 10)
