#!/usr/bin/env bash
# Issue 21, robosuite-pick4: the demonstrator of version 1 (counted close and open; commit 215852f) against
# version 2 (observed; this tree), on the same starts, at the cpu preset (state, one seed). What it runs:
#   1. both versions' demos, with the ambiguity shares at two tolerances (docs/results.md, "Demonstrators a
#      state policy can learn");
#   2. MT-ACT at H 16 / n_exec 8 from the evaluation starts and from its own training demos' starts, 5 per task;
#   3. on version 2: the three ceilings at H 16 / n_exec 8, and MT-ACT and the chunks / tokens ceilings at
#      H 8 / n_exec 4 (docs/results.md, "Chunk timing on robosuite-pick4").
# Version 1 runs in a git worktree of 215852f; the two versions run side by side (one core each).
# Usage: experiments/pick4_versions.sh [RESULTS_DIR]   (default results/pick4-versions; resumes: every
# stage is cached by its key, so a rerun only does what is missing)
set -euo pipefail
cd "$(dirname "$0")/.."
here=$PWD
out=$(realpath -m "${1:-results/pick4-versions}")
mkdir -p "$out"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
py="$here/.venv/bin/python"
v1="$out/worktree-v1"
[ -d "$v1" ] || git worktree add -f "$v1" 215852f >/dev/null
# the CLI's --skip-adjacent came after 215852f: version 1's suite with this tree's demos command
cp harness/cli.py harness/stages/data.py "$v1/harness/"
amb() {  # $1 = results root
  $py -m harness demos --suite robosuite-pick4 --ambiguity --results "$1"
  $py -m harness demos --suite robosuite-pick4 --ambiguity --obs-tol 0.005 --act-tol 0.5 --results "$1"
}
mtact() {  # $1 = results root, then --set options
  local root=$1; shift
  $py -m harness eval --method mtact --suite robosuite-pick4 --set eval.episodes=5 "$@" --results "$root"
  $py -m harness eval --method mtact --suite robosuite-pick4 --set eval.episodes=5 --set eval.starts=train "$@" --results "$root"
}
(cd "$v1" && amb "$out/v1" && $py -m harness demos --suite robosuite-pick4 --ambiguity --obs-tol 0.005 --act-tol 0.5 \
  --skip-adjacent --results "$out/v1" && mtact "$out/v1") > "$out/v1.log" 2>&1 &
(
  amb "$out/v2"
  $py -m harness demos --suite robosuite-pick4 --ambiguity --obs-tol 0.005 --act-tol 0.5 --skip-adjacent --results "$out/v2"
  mtact "$out/v2"
  $py -m harness ceiling --suite robosuite-pick4 --episodes 10 --results "$out/v2"
  mtact "$out/v2" --set data.horizon=8 --set eval.n_exec=4
  $py -m harness ceiling --suite robosuite-pick4 --episodes 10 --modes chunks,tokens --set data.horizon=8 \
    --set eval.n_exec=4 --results "$out/v2"
) > "$out/v2.log" 2>&1 &
wait
grep -h -A12 "training samples with a twin\|^| task\|ceiling" "$out/v1.log" "$out/v2.log" | grep -v "it/s\]" || true
echo "logs: $out/v1.log $out/v2.log"
