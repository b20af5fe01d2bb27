#!/usr/bin/env bash
# The ceilings table of docs/results.md ("Ceilings"): every suite's demonstrator closed loop, its chunks
# through the executor and the same chunks through the cpu preset's tokenizer (docs/ceilings.md).
# Usage: experiments/ceilings.sh [RESULTS_DIR] [SUITE ...]   (default results/, every suite below; resumes)
set -euo pipefail
cd "$(dirname "$0")/.."
root=${1:-results}; shift || true
export MUJOCO_GL="${MUJOCO_GL:-egl}"
h=".venv/bin/harness"
suites=("$@"); [ ${#suites[@]} -gt 0 ] || suites=(metaworld-goal robosuite-pick4 robosuite-bimanual libero-goal)
for s in "${suites[@]}"; do
  case $s in
    libero-goal) $h ceiling --suite libero-goal --episodes 5 --modes demonstrator,chunks --workers 1 --results "$root"
                 $h ceiling --suite libero-goal --episodes 5 --modes tokens --workers 1 --results "$root"
                 # the paper's K = 512 with a tokenizer trained 6000 steps (docs/results.md: 50 % against 16 %)
                 $h ceiling --suite libero-goal --episodes 3 --modes tokens --workers 1 --set tokenizer.steps=6000 \
                    --set tokenizer.codebook_size=512 --results "$root"
                 # the same with each dimension's error weighted by 1 / its std (40 %), and with S = 1 (70 %)
                 $h ceiling --suite libero-goal --episodes 3 --modes tokens --workers 1 --set tokenizer.steps=6000 \
                    --set tokenizer.codebook_size=512 --set 'tokenizer.loss_scale="std"' --results "$root"
                 $h ceiling --suite libero-goal --episodes 3 --modes tokens --workers 1 --set tokenizer.steps=6000 \
                    --set tokenizer.codebook_size=512 --set tokenizer.stages=1 --results "$root"
                 # version 3's demos (a checkout of today): the wider VQ-VAE (128 channels, d_e 64) at S = 2, paired
                 # with the first K = 512 line on the same starts (36.7 % -> 50.0 %)
                 $h ceiling --suite libero-goal --episodes 3 --modes tokens --workers 1 --set tokenizer.steps=6000 \
                    --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
                    --results "$root"
                 # the same width at S = 1 (8 codes per chunk) on 50 demos per task (90 %)
                 $h ceiling --suite libero-goal --episodes 3 --modes tokens --workers 1 --set data.n_demos=50 \
                    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 \
                    --set tokenizer.embed_dim=64 --set tokenizer.stages=1 --results "$root" ;;
    *) $h ceiling --suite "$s" --episodes 10 --workers 2 --results "$root" ;;
  esac
done
