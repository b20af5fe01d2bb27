"""How far the suite's evaluation starts lie from the training demos' starts, against the held-out demos'
starts (issue 21: on libero-goal MT-ACT succeeds from 89 % of its held-out demos' starts and from 66 % of
LIBERO's evaluation states). For each block of the state vector (the hand, the arm's joints, each object
and fixture position), per task: the mean distance of a start's block to the nearest training start's
block, for the held-out (validation) starts and for the evaluation starts, and the block's mean over
each set. A block where the evaluation starts sit farther from the training starts than the held-out
ones do is where the two distributions differ.

Usage: experiments/start_shift.py RUN_DIR [EPISODES_PER_TASK]   (RUN_DIR: a finished training; ends with the std of
the arm's joints over every held-out and every evaluation start)
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


def blocks(suite, env) -> list[tuple[str, slice]]:
    """(name, slice of the state) of the hand, the arm's joints and every object's and fixture's position."""
    out = [("eef", slice(0, 3)), ("joints", slice(11, 18))]
    n_obj = suite.layout[0]
    names = list(env.objects) + [None] * (n_obj - len(env.objects)) + list(env.fixtures)
    for k, name in enumerate(names):
        if name is not None:
            i = suite.positions[1][k]
            out.append((name, slice(i, i + 3)))
    return out


def main(run_dir: str, per_task: int = 10) -> None:
    from harness.stages.data import split_episodes
    from harness.stages.pipeline import ensure_demos, load_policy

    run = Path(run_dir)
    cfg = load_policy(run).cfg
    suite, episodes, _ = ensure_demos(cfg, run.parents[3], progress=False)
    train, val = split_episodes(episodes, cfg.data.val_every)
    joints = {"held-out": [], "evaluation": []}
    for task in suite.task_ids:
        env = suite.make_env(task)
        tr = np.stack([np.asarray(e.obs[0]) for e in train if e.task_id == task])
        va = np.stack([np.asarray(e.obs[0]) for e in val if e.task_id == task])
        evs = []
        for e in range(per_task):
            seed, init = suite.eval_init(task, e)
            evs.append(np.asarray(env.reset(seed=seed, options={"init_index": init})[0], dtype=np.float64))
        evs = np.stack(evs)
        joints["held-out"].append(va[:, 11:18])
        joints["evaluation"].append(evs[:, 11:18])
        print(f"{task}: {len(tr)} training, {len(va)} held-out, {len(evs)} evaluation starts")
        print(f"  {'block':<28} {'nn dist held-out':>16} {'nn dist eval':>12}   mean held-out -> mean eval (cm)")
        for name, sl in blocks(suite, env):
            d = lambda x: np.linalg.norm(x[:, None, sl] - tr[None, :, sl], axis=-1).min(1).mean()  # noqa: E731
            mv, me = va[:, sl].mean(0), evs[:, sl].mean(0)
            scale = 1.0 if name == "joints" else 100.0
            unit = "rad" if name == "joints" else "cm"
            print(f"  {name:<28} {scale * d(va):13.2f} {unit:<3}{scale * d(evs):9.2f} {unit:<3}  "
                  f"{np.array2string(scale * mv, precision=1)} -> {np.array2string(scale * me, precision=1)}")
    for name, js in joints.items():
        print(f"the arm's joints over every {name} start, std per joint (rad): "
              f"{np.array2string(np.concatenate(js).std(0), precision=4)}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 10)
