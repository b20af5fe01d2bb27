"""The conflicting pairs behind `harness demos --ambiguity --skip-adjacent` (issue 21, docs/results.md
"libero-goal's scripted demos"): for one task, the training samples whose observations are twins
(rms distance <= OBS_TOL, normalised) while their next actions differ by more than ACT_TOL rms, with the
adjacent steps of a demo left out as `harness.stages.data.ambiguity(..., skip_adjacent=True)` does. Prints how
many pairs lie within one demo, how far apart they are, and a few pairs (demo, step, action).

Usage: experiments/ambiguity_pairs.py SUITE TASK [RESULTS_ROOT] [OBS_TOL] [ACT_TOL]
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from harness.protocol.config import resolve  # noqa: E402
from harness.stages.pipeline import build_data  # noqa: E402


def main(suite: str, task: str, root: str = "results", obs_tol: float = 0.005, act_tol: float = 0.5) -> None:
    ds = build_data(resolve("cpu", suite=suite), Path(root), progress=False).train
    sel = torch.nonzero(ds.task == ds.task_ids.index(task)).flatten()
    o, a1 = ds.obs[sel].double(), ds.actions[sel, 0].double()
    ep, t = ds.episode[sel], ds.t[sel]
    near = torch.cdist(o, o) / o.shape[1] ** 0.5 <= obs_tol
    near.fill_diagonal_(False)
    near &= ~((ep[:, None] == ep[None]) & ((t[:, None] - t[None]).abs() <= 1))
    far = torch.cdist(a1, a1) / a1.shape[1] ** 0.5 > act_tol
    bad = torch.nonzero(near & far)
    print(f"{suite} {task}: {len(bad)} ordered pairs")
    if not len(bad):
        return
    print(f"  within one demo: {float((ep[bad[:, 0]] == ep[bad[:, 1]]).double().mean()):.0%}")
    dt = (t[bad[:, 0]] - t[bad[:, 1]]).abs()
    print(f"  steps apart (0..20+): {torch.bincount(dt.clamp(max=20)).tolist()}")
    np.set_printoptions(precision=2, suppress=True, linewidth=160)
    for k in range(0, len(bad), max(1, len(bad) // 6)):
        x, y = bad[k]
        print(f"  demo {int(ep[x])} step {int(t[x])} {a1[x].numpy()}  |  demo {int(ep[y])} step {int(t[y])} {a1[y].numpy()}")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], a[1], a[2] if len(a) > 2 else "results", *(float(x) for x in a[3:5]))
