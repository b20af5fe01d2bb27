#!/usr/bin/env bash
# Issue 21, libero-goal at the cpu preset (docs/results.md, "MT-ACT learns libero-goal; the token methods are
# held at their tokenizer's ceiling"): MT-ACT from the evaluation and the training starts, its 10 000-step
# point, and VQActFlow through the K = 512 tokenizer trained 6000 steps; 5 episodes per task.
# Usage: experiments/libero_goal_learning.sh [RESULTS_DIR]   (default results/; resumes: every stage is cached)
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-results}
export MUJOCO_GL="${MUJOCO_GL:-egl}"
h=".venv/bin/harness"
$h demos --suite libero-goal --ambiguity --results "$root"
$h demos --suite libero-goal --ambiguity --obs-tol 0.005 --act-tol 0.5 --skip-adjacent --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=5 --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=5 --set eval.starts=train --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=5 --set train.steps=10000 --results "$root"
$h eval --method vqactflow --suite libero-goal --episodes 5 --workers 2 --set tokenizer.steps=6000 \
    --set tokenizer.codebook_size=512 --results "$root"
