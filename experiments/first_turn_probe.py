"""Can the first yaw command be learnt from what a policy observes, outside any policy? (issue 21, pick4)

robosuite-pick4's demonstrator starts every attempt by turning the gripper onto the instructed object:
its yaw command (action dimension 5) at the first steps is clip(ROT_GAIN x the wrapped yaw offset), a
function of the observation and the instruction. MT-ACT does not learn it at step 0 at any budget measured
(`experiments/first_chunk_error.py`: R^2 0.02 at 200 demos per task x 10 000 steps), though it does from
step 1 on, where the arm's own first motion shows which way it turns. This script asks
the question without a policy: small networks regress the demonstrator's yaw command at the first
FIRST_STEPS steps of each demo from the same inputs a policy gets, and print the held-out R^2 (demos split
80 / 20; in brackets at each demo's step 0 alone, as ``first_chunk_error.py`` scores a policy) and the share
of clear turns (|a| > 0.5) predicted with the demonstrator's sign, after each number of steps in STEPS:

- ``concat``: an MLP on [standardised observation, instruction embedding] (the suite's text encoder);
- ``film``: MT-ACT's own observation network (``methods.mtact.policy.FiLMObsMLP``, FiLM'd by the
  instruction) and a linear head, at MT-ACT's width;
- ``onehot``: ``concat`` with a one-hot task id in place of the embedding (is the embedding the limit?);
- ``selected``: an MLP on the arm's values and the instructed object's slot only, no instruction (the
  selection done by hand: is reading the yaw from one object's pose the limit, or choosing the object?);
- ``chunk``: ``concat`` regressing the whole H x A chunk (the L1 mean over all of it, as a chunking policy);
- ``mtact``: the MT-ACT method itself (``methods.mtact``, the cpu preset's sizes), its CVAE loss on whole
  chunks, scored with z = 0 as it acts.

A model may carry options after a colon, ``;``-separated: ``lr=``, ``bs=`` and ``clip=`` (the gradient-norm
clip; default 1e-3, 256 and none), ``sched=harness`` (the shared trainer's AdamW, weight decay 1e-4, 200 warmup
steps and cosine decay over the 3000, in place of Adam at a constant rate), and
for ``mtact`` any ``[methods.mtact]`` key (``mtact:bs=64;lr=3e-4;dropout=0.0``). Each is trained with
Adam on the L1 loss, as MT-ACT's, on the demonstrator's actions (pick4's commands already span [-1, 1]).
Seeded; 2 cores, about a minute per MLP at 3000 steps, about 10 minutes for ``mtact`` at batch 64.

Usage: experiments/first_turn_probe.py RESULTS_ROOT [N_DEMOS_PER_TASK] [MODELS] [every-step]
  the demos are the cache's (generated on a miss, as ``harness demos --suite robosuite-pick4 --n N``);
  MODELS: comma-separated, default concat,film,onehot,selected (options as above); every-step: train on every step of the
  training demos (as a policy is trained), still scored on the held-out demos' first steps.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402

from harness.protocol.config import resolve  # noqa: E402
from harness.stages.pipeline import ensure_demos, text_table  # noqa: E402
from harness.stages.trainer import LoopConfig, lr_at  # noqa: E402
from methods.base import Guidance, PolicySpec  # noqa: E402
from methods.mtact.policy import MTACT, FiLMObsMLP  # noqa: E402

SUITE, YAW, FIRST_STEPS, STEPS = "robosuite-pick4", 5, 4, (500, 1000, 3000)


def mlp(d_in: int, width: int = 256, d_out: int = 1) -> nn.Module:
    return nn.Sequential(nn.Linear(d_in, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, d_out))


class Film(nn.Module):
    def __init__(self, d_obs: int, d_text: int, width: int = 128):
        super().__init__()
        self.body, self.head = FiLMObsMLP(d_obs, d_text, width, 1), nn.Linear(width, 1)

    def forward(self, obs, text):
        return self.head(self.body(obs, text)[:, 0])


def mtact(d_obs: int, d_text: int, chunk_shape: tuple, sets: list[str]) -> nn.Module:
    """MT-ACT (methods/mtact) at the cpu preset's sizes, ``sets`` its [methods.mtact] overrides."""
    cfg = resolve("cpu", overrides=[f"data.suite={SUITE}"] + [f"methods.mtact.{o}" for o in sets], method="mtact")
    spec = PolicySpec(obs_dim=d_obs, action_dim=chunk_shape[1], horizon=chunk_shape[0], text_dim=d_text,
                      task_ids=("can", "milk", "bread", "cereal"))
    return MTACT(spec, cfg)


def inputs(episodes, suite, t_max: int, horizon: int):
    """(obs (N, D), task index (N,), the demo's chunk from each step (N, H, A), demo index (N,), step (N,)) over
    the first t_max steps of each demo (chunks past a demo's end repeat its last action, as the harness pads)."""
    ids = list(suite.task_ids)
    rows = []
    for i, e in enumerate(episodes):
        padded = np.concatenate([e.actions, np.repeat(e.actions[-1:], horizon, 0)])
        rows += [(e.obs[t], ids.index(e.task_id), padded[t:t + horizon], i, t) for t in range(min(t_max, len(e.actions)))]
    obs, task, chunk, demo, step = (np.array(c) for c in zip(*rows))
    return obs.astype(np.float32), task, chunk.astype(np.float32), demo, step


def selected_slot(obs: np.ndarray, task: np.ndarray, suite) -> np.ndarray:
    """The arm's values and the instructed object's slot (``suite.slot_tasks``: the slots are in robosuite's
    object order, not the task order)."""
    a, k, ids = suite.arm_dim, suite.object_dim, list(suite.task_ids)
    slots = [suite.slot_tasks.index(ids[j]) for j in task]
    slot = np.stack([obs[i, a + k * j: a + k * (j + 1)] for i, j in enumerate(slots)])
    return np.concatenate([obs[:, :a], slot], 1)


def r2_of(pred: np.ndarray, demo: np.ndarray) -> float:
    return 1.0 - float(((pred - demo) ** 2).sum() / ((demo - demo.mean()) ** 2).sum())


def fit(name: str, x: dict, chunk: np.ndarray, train: np.ndarray, held: np.ndarray, first: np.ndarray, seed: int = 0):
    """[(step, held-out R^2, sign agreement on clear turns, the R^2 at t = 0 alone)] of the first yaw command
    (``first``: which of the held-out samples are a demo's step 0); ``chunk`` regresses the
    whole chunk (H x A outputs, the L1 mean over all, as a chunking policy), the others the first yaw alone."""
    torch.manual_seed(seed)
    obs, txt = torch.as_tensor(x["obs"]), torch.as_tensor(x["text"])
    name, _, options = name.partition(":")
    sets = dict(o.split("=", 1) for o in options.split(";") if o)
    lr, bs, clip = float(sets.pop("lr", 1e-3)), int(sets.pop("bs", 256)), float(sets.pop("clip", 0))
    harness_schedule = sets.pop("sched", "constant") == "harness"
    if name == "mtact":  # the method itself: its CVAE loss on whole chunks, z = 0 when scored
        model = mtact(obs.shape[1], txt.shape[1], chunk.shape[1:], [f"{k}={v}" for k, v in sets.items()])
        target = torch.as_tensor(chunk)
        loss_of = lambda b: model.loss({"obs": obs[b], "text": txt[b], "actions": target[b]})[0]  # noqa: E731
        first_yaw = lambda i: model.predict_chunk(obs[i], txt[i], Guidance(), None)[:, 0, YAW].numpy()  # noqa: E731
    else:
        target = torch.as_tensor(chunk.reshape(len(chunk), -1) if name == "chunk" else chunk[:, 0, YAW:YAW + 1])
        col = YAW if name == "chunk" else 0  # the first yaw command's column
        model = Film(obs.shape[1], txt.shape[1]) if name == "film" else mlp(obs.shape[1] + txt.shape[1], d_out=target.shape[1])
        fwd = (lambda o, c: model(o, c)) if name == "film" else (lambda o, c: model(torch.cat([o, c], 1)))
        loss_of = lambda b: (fwd(obs[b], txt[b]) - target[b]).abs().mean()  # noqa: E731
        first_yaw = lambda i: fwd(obs[i], txt[i])[:, col].numpy()  # noqa: E731
    loop = LoopConfig(steps=max(STEPS), batch_size=bs, lr=lr, warmup=200)  # the cpu preset's train.warmup
    opt = (torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=loop.weight_decay) if harness_schedule
           else torch.optim.Adam(model.parameters(), lr=lr))
    idx, held = np.flatnonzero(train), np.flatnonzero(held)
    gen, out = np.random.default_rng(seed), []
    for step in range(1, max(STEPS) + 1):
        b = gen.choice(idx, bs)
        if harness_schedule:  # the shared trainer's warmup and cosine decay (harness.stages.trainer.lr_at)
            for g in opt.param_groups:
                g["lr"] = lr_at(step - 1, loop)
        model.train()
        loss = loss_of(b)
        opt.zero_grad()
        loss.backward()
        if clip:  # the harness's train.grad_clip (1.0)
            torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        opt.step()
        if step in STEPS:
            model.eval()
            with torch.no_grad():
                pred = first_yaw(held)
            demo = chunk[held, 0, YAW]
            clear = np.abs(demo) > 0.5
            out.append((step, r2_of(pred, demo), float((np.sign(pred[clear]) == np.sign(demo[clear])).mean()),
                        r2_of(pred[first], demo[first])))
    return out


def main(root: str, n: int = 50, models: str = "concat,film,onehot,selected", every_step: bool = False) -> None:
    torch.set_num_threads(1)
    cfg = resolve("cpu", overrides=[f"data.suite={SUITE}", f"data.n_demos={n}"])
    suite, episodes, _ = ensure_demos(cfg, Path(root), progress=True)
    table = text_table(cfg, suite, Path(root)).numpy()
    obs, task, chunk, demo, step = inputs(episodes, suite, 10**6 if every_step else FIRST_STEPS, cfg.data.horizon)
    train = (demo % 5) != 0  # every fifth demo held out; scored on its first FIRST_STEPS steps
    held = ~train & (step < FIRST_STEPS)
    m, s = obs[train].mean(0), obs[train].std(0) + 1e-6
    clear = np.abs(chunk[held, 0, YAW]) > 0.5
    print(f"{SUITE}: {len(episodes)} demos, trained on {train.sum()} samples ({'every step' if every_step else f'the first {FIRST_STEPS} steps'} "
          f"of 4 in 5 demos), scored on {held.sum()} (the first {FIRST_STEPS} steps of the rest) of which {clear.sum()} clear turns; "
          f"L1, Adam")
    for name in models.split(","):
        if name == "selected":
            sel = selected_slot(obs, task, suite)
            x = {"obs": (sel - sel[train].mean(0)) / (sel[train].std(0) + 1e-6), "text": np.zeros((len(obs), 0), np.float32)}
        else:
            text = np.eye(len(table), dtype=np.float32)[task] if name == "onehot" else table[task]
            x = {"obs": ((obs - m) / s).astype(np.float32), "text": text}
        x = {k: v.astype(np.float32) for k, v in x.items()}
        res = fit(name, x, chunk, train, held, step[held] == 0)
        print(f"  {name:24s} " + "   ".join(f"{st:5d} steps: R2 {r2:5.2f} (t = 0: {r0:5.2f}), sign {100 * a:3.0f} %"
                                           for st, r2, a, r0 in res))


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "every-step"]
    main(args[0], int(args[1]) if len(args) > 1 else 50, *(args[2:3]), every_step="every-step" in sys.argv)
