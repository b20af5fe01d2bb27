#!/usr/bin/env bash
# Issue 21, robosuite-pick4: MT-ACT at the cpu preset, then the budget and data questions, each from the
# evaluation starts and its own training demos' starts, 5 episodes per task (docs/results.md, "robosuite-pick4:
# what stops the policies"). Every line above "version 7" ran at suite version 3 with the instruction vectors
# as encoded (text.scale none unless set): to rerun them, run this script from a worktree of commit 79ea83b
# (`git worktree add /tmp/v3 79ea83b`). On this tree pick4 is version 7 and text.scale is standard by default,
# so those lines give version 7's figures. The 10k-step row of that table ran at version 2
# (experiments/pick4_versions.sh's worktree of 581dcc2: the same command there).
# Usage: experiments/pick4_budget.sh [RESULTS_DIR]   (default results/; resumes: every stage is cached)
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-results}
export MUJOCO_GL="${MUJOCO_GL:-egl}"
h=".venv/bin/harness"
both() { $h eval --method mtact --suite robosuite-pick4 --set eval.episodes=5 "$@" --results "$root"
         $h eval --method mtact --suite robosuite-pick4 --set eval.episodes=5 --set eval.starts=train "$@" --results "$root"; }
both                                                                        # H 16, n_exec 8, 3000 steps
both --set data.horizon=8 --set eval.n_exec=4 --set train.steps=10000       # the budget
$h eval --method mtact --suite robosuite-pick4 --set eval.episodes=5 --set data.n_demos=100 --results "$root"  # the data
# data and steps together (5 / 20 and 5 / 20), and DART demos (data.demo_noise; 1 / 20 and 0 / 20)
both --set data.n_demos=100 --set train.steps=10000
both --set data.demo_noise=0.1
# VQActFlow at the cpu preset on version 3, codes unscaled and at unit rms (2026-12-18: 0 of 20 both; cross-entropy 9.2 -> 4.7)
$h eval --method vqactflow --suite robosuite-pick4 --set eval.episodes=5 --results "$root"
$h eval --method vqactflow --suite robosuite-pick4 --set eval.episodes=5 --set 'methods.vqactflow.latent_scale="codebook_rms"' \
    --results "$root"
# twice the data at the 100-demo row's steps, 10 episodes per task (2026-12-24, AMD EPYC: 17.5 % and 17.5 %)
$h demos --suite robosuite-pick4 --n 200 --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=200 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=200 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --set eval.starts=train --workers 1 --results "$root"
# the first yaw command's learnability: MT-ACT at 50 demos per task x 3000 steps, version 3 (this line) against the
# probe branch probe/pick4-rot-gain (commit 4ed897f: ROT_GAIN 0.6 as version 5; run the same two lines from a
# worktree of it), then `python experiments/first_chunk_error.py <run> 200` on each (2026-12-24: R2 -0.01 and 0.05)
$h train --method mtact --suite robosuite-pick4 --set data.n_demos=50 --set train.threads=1 --results "$root"
# the instruction's grip (2026-12-25, AMD EPYC, version 3): the 50-demo baseline and the same with the suite's instruction
# vectors at unit scale, 10 episodes per task (5.0 % and 7.5 %); then `python experiments/first_chunk_error.py <run> 200`
# on each (grip 0.28 and 0.55). Version 6's one-way grasp turn: experiments/probes/pick4-v6-grasp-turn.patch applied to a
# worktree of commit 35f3f19, the demos and the first line there (7.5 %)
$h demos --suite robosuite-pick4 --n 50 --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=50 --set train.threads=1 --set eval.episodes=10 \
    --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=50 --set train.threads=1 --set eval.episodes=10 \
    --set text.scale=standard --results "$root"
# 100 demos per task x 10 000 steps, with and without the scale (the two trainings side by side, one thread each)
$h demos --suite robosuite-pick4 --n 100 --workers 2 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --set text.scale=standard --results "$root"
# the scaled policy replanning more often (10.0 % at n_exec 8; 12.5 % and 5.0 %)
for n in 4 2; do
  $h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
      --set eval.episodes=10 --set text.scale=standard --set eval.n_exec=$n --results "$root"
done
# version 6 (experiments/probes/pick4-v6-grasp-turn.patch applied to a worktree of a1fc990; run this script there with
# its own results root): the same recipe with the scale (2026-12-25: 32.5 %) and without
$h demos --suite robosuite-pick4 --n 100 --workers 2 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --set text.scale=standard --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=2 \
    --set eval.episodes=10 --results "$root"
# ---- version 7 (this tree: the one-way grasp turn, text.scale standard by default on pick4; 2026-12-25, AMD EPYC)
# 100 demos per task x 10 000 steps is the 32.5 % policy (the probe's demos, bit for bit); 200 x 20 000: 65.0 %
$h demos --suite robosuite-pick4 --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
    --set eval.episodes=10 --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set eval.episodes=10 --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set eval.episodes=10 --set eval.starts=train --workers 1 --results "$root"
$h eval --method mtact --suite robosuite-pick4 --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set eval.episodes=20 --workers 1 --results "$root"
# what the 100 x 10 000 policy observes: without the velocities, without the joint angles
for drop in site_velocity,finger_velocity arm_joints; do
  $h eval --method mtact --suite robosuite-pick4 --set data.n_demos=100 --set train.steps=10000 --set train.threads=1 \
      --set eval.episodes=10 --set obs.drop=$drop --workers 1 --results "$root"
done
