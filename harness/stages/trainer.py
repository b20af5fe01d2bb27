"""The one trainer every stage and method uses: AdamW, linear warm-up + cosine decay, gradient
clipping, fenced seeding, a progress bar, ``train.csv``, resumable checkpoints.

A model only provides ``loss(batch) -> (loss, metrics)``; metrics are detached 0-d tensors (or floats),
read on the host only at logging steps, so a GPU step does not wait for them. Checkpoints hold tensors and plain Python
values only, so they load with ``torch.load(weights_only=True)``; they are written atomically, and an
unreadable one is moved aside and training restarts from step 0 (``store.load_artefact``).

The intra-op thread count is set from ``cfg.threads`` (>= 1) for the whole run: float reductions,
hence the trained weights, depend on it, so it is part of every training key. ``cfg.device`` and
``cfg.autocast`` (bf16) place and run the model.

Distributed (``torchrun --nproc_per_node N -m harness train ...``): every process draws the same
global batch of ``batch_size`` indices from the shared order generator and trains on its slice
``idx[rank::N]`` inside DistributedDataParallel (gradients averaged: the step is that of the whole
batch), so the effective batch is ``train.batch_size`` whatever N, and N is in no key. Each rank has its
own noise RNG (seed + rank); only rank 0 writes files (``store.atomic_write``), checkpoints hold every
rank's RNG state, and a distributed run resumes where it stopped.
"""
from __future__ import annotations

import contextlib
import csv
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
from tqdm import tqdm

from harness.protocol import store


@dataclass(frozen=True)
class LoopConfig:
    steps: int
    batch_size: int
    lr: float
    weight_decay: float = 1e-4
    warmup: int = 100
    grad_clip: float = 1.0
    seed: int = 0
    threads: int = 1
    log_every: int = 50
    ckpt_every: int = 1000
    device: str = "cpu"
    autocast: str = "none"  # none | bf16
    fused_adamw: bool = False  # torch.optim.AdamW(fused=True)


def world() -> tuple[int, int]:
    """(rank, world size) under torchrun (RANK / WORLD_SIZE), else (0, 1)."""
    return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))


def _init_distributed(device: torch.device) -> None:
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")


class _Loss(torch.nn.Module):
    """``model.loss`` as a forward pass, so DistributedDataParallel syncs its gradients."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch):
        return self.model.loss(batch)


def to_device(batch, device: torch.device):
    """A batch (dicts of tensors, nested) on ``device`` (the same tensors on the CPU)."""
    if isinstance(batch, dict):
        return {k: to_device(v, device) for k, v in batch.items()}
    return batch.to(device) if isinstance(batch, torch.Tensor) else batch


_FAULT_STOP = int(os.environ.get("HARNESS_FAULT_STOP_STEP", "0") or 0)  # tests only: stop after this step


def lr_at(step: int, cfg: LoopConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    progress = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def seed_everything(seed: int) -> None:
    import random

    import numpy as np

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


VAL_EVERY_ROWS = 5  # the validation loss joins every 5th row of train.csv and the last one (about 1 % of the training's time)


def validation(model: torch.nn.Module, batch: dict, seed: int = 0) -> dict:
    """``model.loss`` on a fixed held-out ``batch`` with fixed noise (the same at every call, so the rows
    of train.csv are comparable across steps), in eval mode and without gradients, and WITHOUT touching
    the training's random streams (``torch.random.fork_rng``): a run with validation trains to the same
    bits as one without. Returns {"val_loss": ..., "val_<metric>": ...}."""
    was = model.training
    model.eval()
    try:
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            torch.manual_seed(seed)
            loss, metrics = model.loss(batch)
    finally:
        model.train(was)
    return {"val_loss": float(loss), **{f"val_{k}": float(v) for k, v in metrics.items()}}


def train(model: torch.nn.Module, n_samples: int, make_batch: Callable[[torch.Tensor], dict], cfg: LoopConfig,
          run_dir: Path, desc: str = "train", progress: bool = True, val_batch: dict | None = None) -> dict:
    """Train ``model`` in place for ``cfg.steps`` steps; resumes from ``run_dir/ckpt/last.pt``.

    ``make_batch(indices)`` turns (B,) sample indices into the batch dict. ``val_batch``: held-out
    samples whose loss (``validation``) joins every ``VAL_EVERY_ROWS``-th row of train.csv and the
    last. Returns the final metrics.
    """
    run_dir = Path(run_dir)
    ckpt = run_dir / "ckpt" / "last.pt"
    log_path = run_dir / "train.csv"
    rank, n_proc = world()
    device = torch.device(cfg.device)
    torch.set_num_threads(max(1, cfg.threads))
    seed_everything(cfg.seed + 7919 * rank)  # rank 0 (and a lone process) as before; others their own noise
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, **({"fused": True} if cfg.fused_adamw else {}))
    order = torch.Generator().manual_seed(cfg.seed)
    ddp = None
    if n_proc > 1:
        if cfg.batch_size % n_proc:
            raise ValueError(f"{desc}: batch size {cfg.batch_size} is not divisible by {n_proc} processes")
        from torch.nn.parallel import DistributedDataParallel

        _init_distributed(device)
        ddp = DistributedDataParallel(_Loss(model), find_unused_parameters=True)
    step, rows = 0, []
    if rank == 0 and run_dir.exists():
        store.remove_stale_temporaries(run_dir)  # a killed run's half-written files
    state = store.load_artefact(ckpt, _read_ckpt, "training checkpoint")
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optim"])
        order.set_state(state["order_rng"])
        ranks = state.get("torch_rng_ranks")
        torch.set_rng_state(ranks[rank] if ranks and len(ranks) == n_proc else state["torch_rng"])
        step = state["step"]
        if rank == 0:
            print(f"[{desc}] resuming at step {step} of {cfg.steps} from {ckpt}", file=sys.stderr, flush=True)
    # train.csv keeps only rows up to the resumed step, so a resumed run has no duplicated rows
    if log_path.exists():
        with log_path.open() as f:
            rows = [r for r in csv.DictReader(f) if (r.get("step") or "").isdigit() and int(r["step"]) <= step]
    import inspect

    try:  # make_batch(idx, step): batches that depend on the step (image augmentation)
        with_step = len(inspect.signature(make_batch).parameters) >= 2
    except (TypeError, ValueError):
        with_step = False
    model.train()
    metrics: dict = {}
    t0 = time.perf_counter()
    def amp():
        return torch.autocast(device.type, dtype=torch.bfloat16) if cfg.autocast == "bf16" else contextlib.nullcontext()

    bar = tqdm(total=cfg.steps, initial=step, desc=desc, disable=not progress or rank > 0, leave=False, mininterval=1.0)
    while step < cfg.steps:
        idx = torch.randint(n_samples, (cfg.batch_size,), generator=order)
        if n_proc > 1:
            idx = idx[rank::n_proc]  # this process's slice of the global batch
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg)
        batch = to_device(make_batch(idx, step) if with_step else make_batch(idx), device)
        with amp():
            loss, metrics = ddp(batch) if ddp is not None else model.loss(batch)
        loss = loss.float()
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{desc}: loss is {loss.item()} at step {step}; lower train.lr or check the data")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip) if cfg.grad_clip > 0 else torch.tensor(0.0)
        opt.step()
        step += 1
        bar.update(1)
        if step % cfg.log_every == 0 or step == cfg.steps:
            if n_proc > 1:  # the whole batch's loss: the mean over the processes' slices
                import torch.distributed as dist

                loss = loss.detach().clone()
                dist.all_reduce(loss)
                loss = loss / n_proc
            row = {"step": step, "loss": f"{loss.item():.6g}", "lr": f"{lr_at(step - 1, cfg):.3g}",
                   "grad_norm": f"{float(gnorm):.4g}", "wall_s": f"{time.perf_counter() - t0:.2f}"}
            row.update({k: f"{float(v):.6g}" for k, v in metrics.items()})
            if val_batch is not None and rank == 0 and (step % (VAL_EVERY_ROWS * cfg.log_every) == 0 or step == cfg.steps):
                with amp():
                    row.update({k: f"{v:.6g}" for k, v in validation(model, to_device(val_batch, device)).items()})
            rows.append(row)
            _write_csv(log_path, rows)
            bar.set_postfix(loss=f"{loss.item():.4f}")
        if step % cfg.ckpt_every == 0 and step < cfg.steps:
            _save_ckpt(ckpt, model, opt, order, step, n_proc)
        if step == _FAULT_STOP:  # fault injection for the tests: die here, as a killed process would
            raise KeyboardInterrupt(f"HARNESS_FAULT_STOP_STEP={step}")
    bar.close()
    _write_csv(log_path, rows)
    model.eval()
    return {"step": step, "loss": float(loss.item()) if cfg.steps else None, **{k: float(v) for k, v in metrics.items()},
            "train_s": time.perf_counter() - t0}


def _read_ckpt(path: Path) -> dict:
    state = store.load_torch(path)
    missing = {"model", "optim", "order_rng", "torch_rng", "step"} - set(state)
    if missing:
        raise KeyError(f"missing keys {sorted(missing)}")
    return state


def _save_ckpt(path: Path, model, opt, order: torch.Generator, step: int, n_proc: int = 1) -> None:
    state = {"model": model.state_dict(), "optim": opt.state_dict(), "order_rng": order.get_state(),
             "torch_rng": torch.get_rng_state(), "step": step}
    if n_proc > 1:  # every rank's noise RNG, so each resumes its own stream (a collective: all ranks call it)
        import torch.distributed as dist

        ranks = [None] * n_proc
        dist.all_gather_object(ranks, torch.get_rng_state())
        state["torch_rng_ranks"] = ranks
    store.save_torch(state, path)  # written by rank 0 only


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    import io

    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    store.write_text(path, buf.getvalue())
