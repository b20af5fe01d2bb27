#!/usr/bin/env bash
# Issue 21, libero-goal at the cpu preset (docs/results.md, "MT-ACT learns libero-goal; the token methods are
# held at their tokenizer's ceiling"): MT-ACT from the evaluation and the training starts, its 10 000-step
# point, and VQActFlow through the K = 512 tokenizer trained 6000 steps; 5 episodes per task.
# Usage: experiments/libero_goal_learning.sh [RESULTS_DIR]   (default results/; resumes: every stage is cached)
# Rows measured on libero-goal version 1 came from a checkout of version 1 (commit 25913a1 or earlier; version 2 is 7d2f7b4);
# rows of version 3 from a checkout of 2a3cd7b or earlier (bc19db0 made version 4); a checkout of today runs
# them all on version 4's demos (same evaluation starts).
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
# 10 episodes per task (2026-12-18): the 10 000-step MT-ACT from its own training starts and with ACT's
# temporal ensembling (n_exec = 1, k = 0.01); pair files with experiments/paired_episodes.py A B
$h eval --method mtact --suite libero-goal --set eval.episodes=10 --set train.steps=10000 --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=10 --set train.steps=10000 --set eval.starts=train \
    --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=10 --set train.steps=10000 \
    --set eval.temporal_ensemble=0.01 --set eval.n_exec=1 --results "$root"
$h eval --method mtact --suite libero-goal --set eval.episodes=10 --set train.steps=30000 --results "$root"
# VQActFlow through the S = 1 tokenizer (ceiling 70 %), w = 1 and 4
T="--set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.stages=1"
$h eval --method vqactflow --suite libero-goal --episodes 10 --workers 1 $T --results "$root"
$h eval --method vqactflow --suite libero-goal --episodes 10 --workers 1 --cfg-weight 4 $T --results "$root"
# 50 demos per task of version 3 (2026-12-18; 500 demos in 1387 s), 10 000 steps, 10 episodes per task:
# MT-ACT, CFM, and VQActFlow through the wider K 512 / S 2 tokenizer (128 channels, d_e 64; "Ceilings")
$h demos --suite libero-goal --n 50 --results "$root"
N50="--set data.n_demos=50 --set train.steps=10000 --set eval.episodes=10"
$h eval --method mtact --suite libero-goal $N50 --results "$root"
$h eval --method cfm --suite libero-goal $N50 --results "$root"
$h eval --method vqactflow --suite libero-goal $N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 \
    --set tokenizer.channels=128 --set tokenizer.embed_dim=64 --results "$root"
$h eval --method vqactflow --suite libero-goal $N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 \
    --set tokenizer.channels=128 --set tokenizer.embed_dim=64 --cfg-weight 4 --results "$root"
$h eval --method mtact --suite libero-goal $N50 --set eval.starts=train --results "$root"
# the latent scale (2026-12-18): the same VQActFlow on codes scaled to unit rms, w = 1 and 4 (37 %, 38 %); pair
# with the two lines above. What the sampler does: experiments/sampled_codes.py <run dir> 512 1 4
RMS='--set methods.vqactflow.latent_scale="codebook_rms"'
$h eval --method vqactflow --suite libero-goal $N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 \
    --set tokenizer.channels=128 --set tokenizer.embed_dim=64 $RMS --results "$root"
$h eval --method vqactflow --suite libero-goal $N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 \
    --set tokenizer.channels=128 --set tokenizer.embed_dim=64 $RMS --cfg-weight 4 --results "$root"
# 100 demos per task (2026-12-18; 1000 demos in 2819 s): MT-ACT at 10 000 steps (56 %, against 63 % on 50)
$h demos --suite libero-goal --n 100 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=100 --set train.steps=10000 --set eval.episodes=10 \
    --results "$root"
# VQActFlow on unit-rms codes through the S = 1 tokenizer (ceiling 90 %): 37 %, equal to S = 2's
$h eval --method vqactflow --suite libero-goal $N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 \
    --set tokenizer.channels=128 --set tokenizer.embed_dim=64 --set tokenizer.stages=1 $RMS --results "$root"
# eval-only probes of the unit-rms VQActFlow above (2026-12-18, pair each with its w = 1 line): replanning every 4 steps,
# 20 Euler steps, and the training-start check; then its 3000-step point, and MT-ACT on 100 demos x 30 000 steps
R50="$N50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 $RMS"
$h eval --method vqactflow --suite libero-goal $R50 --set eval.n_exec=4 --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set eval.euler_steps=20 --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set eval.starts=train --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set train.steps=3000 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=100 --set train.steps=30000 --set eval.episodes=10 \
    --results "$root"
# what the unit-rms sampler does per Euler step, held-out and training chunks (0.81 -> 0.73 per position)
.venv/bin/python experiments/sampled_codes.py "$root"/runs/libero-goal/vqactflow/df2fca3fa95c0b3b 256 1
# the sampler sharpened (2026-12-18): tau = 0.25 on the same policy (36 %, paired -1.0 with its w = 1 line), and what
# tau does to the held-out sampled codes (0.73 -> 0.78 per position at tau 0.25)
$h eval --method vqactflow --suite libero-goal $R50 --set eval.temperature=0.25 --results "$root"
.venv/bin/python experiments/sampled_codes.py "$root"/runs/libero-goal/vqactflow/df2fca3fa95c0b3b 256 1 --tau 1,0.25,0.1
# VQActFlow's 30 000-step point on the same recipe (the learning curve: 3000, 10 000, 30 000 steps)
$h eval --method vqactflow --suite libero-goal $R50 --set train.steps=30000 --results "$root"
.venv/bin/python experiments/sampled_codes.py "$root"/runs/libero-goal/vqactflow/9d6d20ad2b082233 256 1
# DART demos (data.demo_noise = 0.05 on the hand's position deltas), 50 per task: MT-ACT and VQActFlow at the
# recipes of their 10 000-step points above, paired against those on the same starts
D50="$N50 --set data.demo_noise=0.05"
$h demos --suite libero-goal --n 50 --set data.demo_noise=0.05 --results "$root"
$h eval --method mtact --suite libero-goal $D50 --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set data.demo_noise=0.05 --results "$root"
# 200 demos per task (going on from the 100-demo cache), MT-ACT 10 000 steps (paired against 100 demos x 10 000)
$h demos --suite libero-goal --n 200 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=10000 --set eval.episodes=10 \
    --results "$root"
# the DART pair for VQActFlow at 20 episodes per task (the same two policies)
$h eval --method vqactflow --suite libero-goal $R50 --set eval.episodes=20 --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set data.demo_noise=0.05 --set eval.episodes=20 --results "$root"
# (2026-12-22, AMD EPYC, a new results root: the demos regenerated in two processes, --workers 2)
# MT-ACT on 200 demos per task x 30 000 steps (against 100 x 30 000: 70.0 % on Intel)
$h demos --suite libero-goal --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=30000 --set eval.episodes=10 \
    --results "$root"
# VQActFlow on DART demos through the S = 1 tokenizer (8 codes per chunk; its clean ceiling 90 %), and the
# ceiling of that tokenizer (the clean S = 2 one's at 50 demos per task is still to run: the second ceiling line)
$h demos --suite libero-goal --n 50 --set data.demo_noise=0.05 --workers 2 --results "$root"
$h eval --method vqactflow --suite libero-goal $R50 --set data.demo_noise=0.05 --set tokenizer.stages=1 --workers 2 \
    --results "$root"
TOK="--set data.n_demos=50 --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64"
$h ceiling --suite libero-goal --episodes 10 --modes tokens $TOK --set tokenizer.stages=1 --set data.demo_noise=0.05 \
    --workers 2 --results "$root"
$h ceiling --suite libero-goal --episodes 10 --modes tokens $TOK --results "$root"
# (2026-12-23, AMD EPYC, a new results root) MT-ACT on 200 demos per task x 20 000 steps with two torch threads
# (30 000 steps at 0.15 s per step did not fit the session); against 200 x 10 000 (51.0 %, Intel)
$h demos --suite libero-goal --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=10 --workers 2 --results "$root"
# (2026-12-24, AMD EPYC, the same root) the same cell with relative positions (obs.features=relative: each object's
# and fixture's position minus the hand's joins the state), paired on the same starts with the line above:
#   python experiments/paired_episodes.py <the 64.0 % cell>/episodes.csv <this cell>/episodes.csv
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set obs.features=relative --set eval.episodes=10 --workers 2 --results "$root"
# (2026-12-24) the 30 000-step point at two threads (66.0 %), paired with the 20 000-step cell above
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=30000 --set train.threads=2 \
    --set eval.episodes=10 --workers 2 --results "$root"
# (2026-12-24, AMD EPYC, the same root) where the 30 000-step policy fails: from its held-out demos' starts
# (eval.starts=val, new) and its training starts, the state blocks that differ, and the arm-pose probe
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=30000 --set train.threads=2 \
    --set eval.episodes=10 --workers 2 --set eval.starts=val --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=30000 --set train.threads=2 \
    --set eval.episodes=10 --workers 2 --set eval.starts=train --results "$root"
#   python experiments/start_shift.py "$root"/runs/libero-goal/mtact/<the 30 000-step key> 10
#   python experiments/arm_pose_probe.py "$root"/runs/libero-goal/mtact/<key> <its evaluation dir> 10
# version 4 (the demos start with the arm off its reset pose, as LIBERO's states hold it): 200 demos per task
# and the 20 000-step cell, paired on the same starts with version 3's 64.0 % cell (e85f0002bec5ee13)
$h demos --suite libero-goal --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=10 --workers 2 --results "$root"
# the same pair at 20 episodes per task (init states 0-19): this line, and the version 3 cell's from a checkout
# of 2a3cd7b (the same command)
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=20 --workers 2 --results "$root"
# version 5 (2026-12-24, AMD EPYC, the same root): the arm's start noise 0.015 -> 0.02 rad per joint, so that
# after the settle steps the demo starts spread the joints as LIBERO's states do; the same seeds and evaluation
# starts. 200 demos per task, the 20 000-step cell at 20 episodes per task, paired with version 4's (73.5 %
# against 72.5 %, +1.0 [-4.5, +6.5]: not kept, docs/results.md "sigma = 0.02"). Run from a checkout with
#   sed -i 's/^ARM_START_NOISE = 0.015/ARM_START_NOISE = 0.02/; s/version = "4"/version = "5"/' suites/libero.py
#   python experiments/paired_episodes.py <version 4's 20-episode cell>/episodes.csv <this cell>/episodes.csv
#   python experiments/start_shift.py "$root"/runs/libero-goal/mtact/<this key> 10
$h demos --suite libero-goal --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=20 --workers 2 --results "$root"
# (2026-12-24) the joint-input probe on version 4's policy: only the joint angles it reads are shifted to the
# reset pose (65.0 % against 70.0 %, 5 gained / 10 lost)
#   python experiments/joint_input_probe.py "$root"/runs/libero-goal/mtact/<version 4's key> <its 10-episode eval dir> 10
# (2026-12-24) version 4's policy replanning every 4 steps instead of 8 (68.5 % against 72.5 %, paired)
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=20 --set eval.n_exec=4 --workers 2 --results "$root"
# ... and with ACT's temporal ensembling, a query every step (71.5 % against 72.5 %, paired)
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=20 --set eval.n_exec=1 --set eval.temporal_ensemble=0.01 --workers 2 --results "$root"
# (2026-12-24) the demonstrator from LIBERO's states, closed loop (92.0 %)
$h ceiling --suite libero-goal --episodes 10 --modes demonstrator --workers 2 --results "$root"
# (not yet run) the state without the arm's seven joint angles (obs.drop=arm_joints), on version 4's demos, paired with
# version 4's 20-episode cell
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set obs.drop=arm_joints --set eval.episodes=20 --workers 2 --results "$root"
# (2026-12-24, session 37) where version 4's policy fails: from its held-out demos' starts (79.5 %), the wine-bottle
# grasps beside the demonstrator's, the feedback slope on its training demos' first states (docs/results.md,
# "it has not learnt its demonstrator's feedback"), and how far DART's noise moves the hand
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
    --set eval.episodes=20 --workers 2 --set eval.starts=val --results "$root"
#   python experiments/bottle_grasp_trace.py "$root"/runs/libero-goal/mtact/86a1767497577120 10
#   python experiments/feedback_gain.py "$root"/runs/libero-goal/mtact/86a1767497577120
#   python experiments/feedback_gain.py "$root"/runs/libero-goal/mtact/<a version 3 run> "$root"/cache/demos/libero-goal-v3-seed0-n200.npz
#   python experiments/dart_rates.py 0.05 0,1,2 8 put_the_wine_bottle_on_the_rack,put_the_wine_bottle_on_top_of_the_cabinet  # and 0.3
#   python experiments/dart_rates.py 0.3 0,1,2 24 open_the_top_drawer_and_put_the_bowl_inside                                 # and 0
# DART sized to the policy's errors (sigma = 0.3: the hand 0.9-1.4 cm off the clean path) against clean demos, MT-ACT at
# 50 demos per task x 10 000 steps, 20 episodes per task, paired on the same starts (the clean 50 are the first 50 per
# task of the 200-demo cache: no generation)
$h demos --suite libero-goal --n 50 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=50 --set train.steps=10000 --set eval.episodes=20 \
    --workers 2 --results "$root"
$h demos --suite libero-goal --n 50 --set data.demo_noise=0.3 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=50 --set train.steps=10000 --set data.demo_noise=0.3 \
    --set eval.episodes=20 --workers 2 --results "$root"
# the DART arm stalled: under sigma 0.3 (and 0.15) on every step the plate push succeeds on 0 of 6 starts. The noise on the
# approach only (data.demo_noise_until=engaged: 3 of 6 for the push at sigma 0.3), then the same pair against the clean arm:
#   python experiments/dart_rates.py 0.3 0,1,2 6 push_the_plate_to_the_front_of_the_stove,turn_on_the_stove --until=engaged
# (2026-12-24, session 38, on version 4 at commit 27a9e7b: 62.5 % against the clean arm's 67.5 %, -5.0 [-12.5, +2.5]; the rack 3 -> 12, the stove 18 -> 6;
# its feedback slopes the rack x / y 1.77 / 2.82 against 0.67 / 0.75)
$h demos --suite libero-goal --n 50 --set data.demo_noise=0.3 --set data.demo_noise_until=engaged --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=50 --set train.steps=10000 --set data.demo_noise=0.3 \
    --set data.demo_noise_until=engaged --set eval.episodes=20 --workers 2 --results "$root"
#   python experiments/paired_episodes.py "$root"/runs/libero-goal/mtact/aa3db021aa8d55cb/eval/9f0b6f6c4339bc30/episodes.csv \
#       "$root"/runs/libero-goal/mtact/ffa838ab78db4c5c/eval/eccc4a95617a945b/episodes.csv
#   python experiments/feedback_gain.py "$root"/runs/libero-goal/mtact/ffa838ab78db4c5c
# (2026-12-24, session 38) the top drawer's slide variant, tried as version 6 (16 of 16 training starts, 20 of 20
# evaluation states; version 4's script: 7 of 16) and not kept: version 4's 200 x 20 000 MT-ACT cell on its demos
# scored 59.5 % against 72.5 %, paired -13.0 [-19.0, -7.0]. The two lines below ran in a worktree of commit 3115d0d
# (version 6 the default there; the other nine tasks' demos from version 4's cache, Suite.demos_kept_from)
#   python experiments/top_drawer_phases.py 16 demo --slide; python experiments/top_drawer_phases.py 20 eval --slide
#   git worktree add /tmp/v6 3115d0d, then from it:
#   $h demos --suite libero-goal --n 200 --workers 1 --results "$root"
#   $h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=2 \
#       --set eval.episodes=20 --workers 2 --results "$root"
#   python experiments/paired_episodes.py "$root"/runs/libero-goal/mtact/86a1767497577120/eval/ff9a9d0943c7e524/episodes.csv \
#       "$root"/runs/libero-goal/mtact/8966c1852b5b7a30/eval/e687fe8c038790b2/episodes.csv
# (2026-12-24, session 39, AMD EPYC) the training-to-training spread of version 4's 200 x 20 000 MT-ACT cell: the same
# recipe at train.seed 1 (and 2), one thread each (two trainings side by side, one core each; the seed-0 cell ran at
# two threads, so each pair differs in the seed and in the float reduction order), paired on the same 200 starts
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set train.seed=1 --set eval.episodes=20 --workers 1 --results "$root"
#   python experiments/paired_episodes.py "$root"/runs/libero-goal/mtact/86a1767497577120/eval/ff9a9d0943c7e524/episodes.csv \
#       "$root"/runs/libero-goal/mtact/<the seed-1 key>/eval/<its key>/episodes.csv
# VQActFlow's S = 1 recipe (unit-rms codes, K 512, 128 channels, d_e 64, 6000 tokenizer steps) on version 4's 200
# clean demos, 10 000 steps, one thread, beside the seed-1 training: the matched comparison with MT-ACT on the same
# demos and starts
$h eval --method vqactflow --suite libero-goal --set data.n_demos=200 --set train.steps=10000 --set eval.episodes=20 \
    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
    --set 'methods.vqactflow.latent_scale="codebook_rms"' --set tokenizer.stages=1 --set train.threads=1 --workers 1 \
    --results "$root"
# ... and the same VQActFlow policy evaluated at w = 2 (evaluation only)
$h eval --method vqactflow --suite libero-goal --set data.n_demos=200 --set train.steps=10000 --set eval.episodes=20 \
    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
    --set 'methods.vqactflow.latent_scale="codebook_rms"' --set tokenizer.stages=1 --set train.threads=1 --cfg-weight 2 \
    --workers 1 --results "$root"
#   python experiments/paired_episodes.py <the w = 1 evaluation's episodes.csv> <the w = 2 one's>
# ... and its tokenizer's ceiling, the demonstrator's chunks through it from the first 5 of LIBERO's states per task (80.0 %)
$h ceiling --suite libero-goal --episodes 5 --modes tokens --set data.n_demos=200 --set tokenizer.steps=6000 \
    --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 --set tokenizer.stages=1 \
    --set train.threads=1 --workers 1 --results "$root"
# the spread's third training (seed 2: 70.0 %), then the three seeds and version 6's cell side by side
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set train.seed=2 --set eval.episodes=20 --workers 2 --results "$root"
#   python experiments/paired_episodes.py <seed 0's episodes.csv> <seed 1's> <seed 2's> <version 6's>
# (2026-12-24, session 40, AMD EPYC) the 54.0 % VQActFlow policy from its own training demos' starts (63.0 %), its
# feedback slopes (with the demonstrator's first chunk through its tokenizer), and the same recipe at 20 000 steps
# (50.5 %: -3.5 [-10.0, +3.0] paired against 10 000 steps, experiments/paired_episodes.py)
$h eval --method vqactflow --suite libero-goal --set data.n_demos=200 --set train.steps=10000 --set eval.episodes=20 \
    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
    --set 'methods.vqactflow.latent_scale="codebook_rms"' --set tokenizer.stages=1 --set train.threads=1 --set eval.starts=train \
    --workers 1 --results "$root"
#   python experiments/feedback_gain.py "$root"/runs/libero-goal/vqactflow/4db73a81b59415bf
$h eval --method vqactflow --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set eval.episodes=20 \
    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
    --set 'methods.vqactflow.latent_scale="codebook_rms"' --set tokenizer.stages=1 --set train.threads=1 --workers 1 \
    --results "$root"
# (2026-12-25, session 43, AMD EPYC, a new results root) the instructions at unit scale (text.scale = standard, pick4's
# default) on version 4's 200 x 20 000 MT-ACT recipe, paired with the same recipe and seed without it; the two
# trainings side by side at one thread each (`harness demos --suite libero-goal --n 200 --workers 2` first: 2000 demos
# in 1443 s, the first 500 of them as --n 50 in 510 s)
$h demos --suite libero-goal --n 200 --workers 2 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set train.seed=1 --set eval.episodes=20 --workers 1 --results "$root"
$h eval --method mtact --suite libero-goal --set data.n_demos=200 --set train.steps=20000 --set train.threads=1 \
    --set train.seed=1 --set eval.episodes=20 --set text.scale=standard --workers 1 --results "$root"
#   python experiments/paired_episodes.py <the first one's episodes.csv> <the second one's>
# ... and VQActFlow's S = 1 recipe with the instructions at unit scale, two threads (58.5 %; not paired: the 54.0 % cell
# was in another root, at one thread). Its pair is the same command without text.scale=standard (tokenizer cached)
$h eval --method vqactflow --suite libero-goal --set data.n_demos=200 --set train.steps=10000 --set eval.episodes=20 \
    --set tokenizer.steps=6000 --set tokenizer.codebook_size=512 --set tokenizer.channels=128 --set tokenizer.embed_dim=64 \
    --set 'methods.vqactflow.latent_scale="codebook_rms"' --set tokenizer.stages=1 --set train.threads=2 \
    --set text.scale=standard --workers 2 --results "$root"
