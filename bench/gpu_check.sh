#!/usr/bin/env bash
# GPU checks for a machine with a CUDA GPU, in under 10 minutes (docs/scale.md, "GPU check"):
#   1. paper-preset latency per action chunk for the four guidance settings (the paper's Table V), fp32
#      and bf16 autocast, with the ratios to unguided printed beside the paper's (CFG 1.86x, critic
#      1.40x, both 2.26x);
#   2. one short paper-preset training of VQActFlow on the GPU (pointmass-goal: its demos take seconds);
#   3. one batched evaluation of that policy on the GPU (eval.batch_envs = 8);
#   4. a costs file for `harness reproduce --preset paper --backend ray --dry-run --costs FILE`;
#   5. the image trunks' memory layouts (bench/memory_format.py: channels-last input, NCHW, channels-last
#      weights too), fp32 and bf16, into RESULTS/memory_format-*.txt (docs/vision.md, "On a GPU").
#
#   bash bench/gpu_check.sh [RESULTS]          # default RESULTS: results/gpu-check
#
# Environment: GPU_CHECK_DEVICE (default cuda), GPU_CHECK_STEPS (training steps, default 300),
# GPU_CHECK_REPEATS (latency rounds, default 20). With GPU_CHECK_DEVICE=cpu it runs on a CPU machine
# (slowly: a smoke test of the script itself). Run from the repository root, in the environment README
# installs.
set -euo pipefail
cd "$(dirname "$0")/.."
R="${1:-results/gpu-check}"
DEV="${GPU_CHECK_DEVICE:-cuda}"
STEPS="${GPU_CHECK_STEPS:-300}"
REPS="${GPU_CHECK_REPEATS:-20}"
PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python
export MUJOCO_GL="${MUJOCO_GL:-egl}"
mkdir -p "$R"
log() { echo "[gpu_check $(date +%H:%M:%S)] $*" >&2; }

if [ "${DEV%%:*}" = cuda ]; then
  "$PY" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'gpu_check: torch sees no CUDA GPU (torch ' + torch.__version__ + '): install a CUDA torch, or GPU_CHECK_DEVICE=cpu for a smoke test')"
  "$PY" -c "import torch; print('device:', torch.cuda.get_device_name(0), '| torch', torch.__version__, '| CUDA', torch.version.cuda)"
fi

log "1/5 latency, paper preset, $DEV, fp32 and bf16 ($REPS rounds each)"
"$PY" -m harness bench latency --preset paper --device "$DEV" --repeats "$REPS" --results "$R" --quiet
"$PY" -m harness bench latency --preset paper --device "$DEV" --autocast bf16 --repeats "$REPS" --results "$R" --quiet

COMMON=(--suite pointmass-goal --preset paper --results "$R" --quiet --set "train.steps=$STEPS"
        --set "tokenizer.steps=$STEPS" --set train.ckpt_every=100000 --set "train.device=$DEV"
        --set data.n_demos=20)
log "2/5 training VQActFlow at the paper preset's sizes, $STEPS steps (tokenizer $STEPS steps), on $DEV"
"$PY" -m harness train --method vqactflow "${COMMON[@]}"

log "3/5 batched evaluation on $DEV (eval.batch_envs=8, 8 episodes per task, CFG w=2)"
"$PY" -m harness eval --method vqactflow "${COMMON[@]}" --set "eval.device=$DEV" --set eval.batch_envs=8 \
  --episodes 8 --cfg-weight 2

log "4/5 the costs file and the ratios against the paper's Table V"
"$PY" bench/gpu_costs.py --results "$R" --device "$DEV" --out "$R/costs.json"
log "5/5 memory layouts of the image trunks, $DEV, fp32 and bf16"
"$PY" bench/memory_format.py --device "$DEV" --repeats 10 | tee "$R/memory_format-fp32.txt"
"$PY" bench/memory_format.py --device "$DEV" --repeats 10 --autocast bf16 | tee "$R/memory_format-bf16.txt"
log "done: $R/costs.json (harness reproduce --preset paper --backend ray --dry-run --costs $R/costs.json)"
