#!/usr/bin/env bash
# Issue 21, robosuite-bimanual: the tokenizer ceiling at the cpu preset's tokenizer and its variants
# (docs/results.md, "Ceilings"): a perfect token policy through each, 5 episodes per task (10 for the first).
# Usage: experiments/bimanual_tokenizers.sh [RESULTS_DIR]   (default results/; resumes)
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-results}
export MUJOCO_GL="${MUJOCO_GL:-egl}"
h=".venv/bin/harness"
c() { $h ceiling --suite robosuite-bimanual --workers 1 --results "$root" "$@"; }
c --episodes 10
std='tokenizer.loss_scale="std"'
c --episodes 5 --modes tokens --set "$std"
c --episodes 5 --modes tokens --set "$std" --set tokenizer.codebook_size=512
c --episodes 5 --modes tokens --set tokenizer.stages=1
c --episodes 5 --modes tokens --set "$std" --set tokenizer.stages=1
c --episodes 5 --modes tokens --set "$std" --set tokenizer.stages=0
# a longer-trained tokenizer (6000 steps): the paper's K = 512, S = 2, and K = 128, S = 1 (40 % each)
c --episodes 5 --modes tokens --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set "$std"
c --episodes 5 --modes tokens --set tokenizer.steps=6000 --set tokenizer.stages=1 --set "$std"
# VQActFlow on the S = 0 tokenizer, 10 episodes per task, w = 1 and w = 4 (docs/results.md)
$h eval --method vqactflow --suite robosuite-bimanual --episodes 10 --workers 2 --set tokenizer.stages=0 --set "$std" --results "$root"
$h eval --method vqactflow --suite robosuite-bimanual --episodes 10 --workers 2 --cfg-weight 4 --set tokenizer.stages=0 --set "$std" --results "$root"
.venv/bin/python experiments/tokenizer_variance.py robosuite-bimanual "$root"
