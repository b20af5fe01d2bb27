"""The stages, each content-addressed and cached: demos → tokenizer → policy → (evaluator).

Every ``ensure_*`` returns what is on disk when it is already there and computes it otherwise, so the
CLI, sweeps and ``reproduce`` all share one path through the data flow of DESIGN.md §2.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from harness import store
from harness.config import RunConfig, from_dict, to_dict
from harness.data import ChunkDataset, Normalizer, split_episodes
from harness.registry import METHODS, make_suite
from harness.text import DIMS, embed
from harness.tokenizer import VQVAE
from harness.trainer import LoopConfig, train
from methods.base import PolicySpec
from suites.base import get_demos


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---- demos ---------------------------------------------------------------------------------------
def ensure_demos(cfg: RunConfig, root: Path, progress: bool = True):
    suite = make_suite(cfg.data.suite)
    t0 = time.perf_counter()
    episodes = get_demos(suite, cfg.data.n_demos, cfg.data.demo_seed, store.cache_dir(root), progress=progress)
    return suite, episodes, time.perf_counter() - t0


def text_table(cfg: RunConfig, suite, root: Path) -> torch.Tensor:
    """(n_tasks, Dt) frozen embeddings of the suite's instructions, in suite task order."""
    vecs = embed([t.instruction for t in suite.tasks], cfg.text.encoder, cfg.text.path, store.cache_dir(root))
    return torch.as_tensor(vecs)


@dataclass
class Data:
    suite: object
    train: ChunkDataset
    val: ChunkDataset | None
    norm: Normalizer
    text: torch.Tensor  # (n_tasks, Dt)
    spec: PolicySpec

    def make_batch(self, idx: torch.Tensor) -> dict:
        b = self.train.batch(idx)
        b["text"] = self.text[b["task"]]
        return b


def build_data(cfg: RunConfig, root: Path, progress: bool = True) -> Data:
    suite, episodes, _ = ensure_demos(cfg, root, progress)
    train_eps, val_eps = split_episodes(episodes, cfg.data.val_every)
    norm = Normalizer.fit(train_eps)
    H = cfg.data.horizon
    train_ds = ChunkDataset(train_eps, suite.task_ids, H, norm)
    val_ds = ChunkDataset(val_eps, suite.task_ids, H, norm) if val_eps else None
    text = text_table(cfg, suite, root)
    spec = PolicySpec(suite.obs_dim, suite.action_dim, H, DIMS[cfg.text.encoder], suite.task_ids)
    return Data(suite, train_ds, val_ds, norm, text, spec)


# ---- stage 1: tokenizer --------------------------------------------------------------------------
def ensure_tokenizer(cfg: RunConfig, root: Path, data: Data | None = None, progress: bool = True) -> tuple[VQVAE, dict]:
    folder = store.tokenizer_dir(root, cfg)
    path = folder / "tokenizer.pt"
    if path.exists():
        state = torch.load(path, weights_only=True)
        tok = VQVAE(state["action_dim"], state["horizon"], cfg.tokenizer)
        tok.load_state_dict(state["model"])
        return tok.freeze(), store.read_json(folder / "report.json")
    data = data or build_data(cfg, root, progress)
    torch.manual_seed(cfg.tokenizer.seed)
    tok = VQVAE(data.spec.action_dim, cfg.data.horizon, cfg.tokenizer)
    store.write_json(folder / "config.json", store.tokenizer_preimage(cfg))
    store.write_json(folder / "manifest.json", store.manifest())
    t = cfg.tokenizer
    loop = LoopConfig(steps=t.steps, batch_size=t.batch_size, lr=t.lr, warmup=min(200, t.steps // 10),
                      seed=t.seed, ckpt_every=max(1000, t.steps // 4), threads=cfg.train.threads)
    log(f"[tokenizer] training VQ-VAE K={t.codebook_size} S={t.stages} on {len(data.train)} chunks")
    summary = train(tok, len(data.train), data.train.batch, loop, folder, desc="tokenizer", progress=progress)
    tok.freeze()
    report = {"train": tok.report(data.train.actions), "train_s": summary["train_s"]}
    if data.val is not None:
        report["val"] = tok.report(data.val.actions)
    torch.save({"model": tok.state_dict(), "action_dim": data.spec.action_dim, "horizon": cfg.data.horizon}, path)
    store.write_json(folder / "report.json", report)
    return tok, report


# ---- stage 2: policy -----------------------------------------------------------------------------
def method_class(cfg: RunConfig):
    return METHODS.load(cfg.method)


def build_method(cfg: RunConfig, spec: PolicySpec, tokenizer):
    cls = method_class(cfg)
    cfg.method_options(cls.Options)  # validate [methods.<name>] now, before any work
    return cls(spec, cfg, tokenizer)


def ensure_policy(cfg: RunConfig, root: Path, progress: bool = True) -> Path:
    """Train (or find) the policy of ``cfg``; returns its run directory (model.pt inside)."""
    cls = method_class(cfg)
    cfg.method_options(cls.Options)
    run = store.run_dir(root, cfg, cls)
    if (run / "model.pt").exists():
        return run
    data = build_data(cfg, root, progress)
    tokenizer = None
    if cls.uses_tokenizer:
        tokenizer, _ = ensure_tokenizer(cfg, root, data, progress)
    torch.manual_seed(cfg.train.seed)
    model = cls(data.spec, cfg, tokenizer)
    store.write_json(run / "config.json", store.train_preimage(cfg, cls) | {"resolved": to_dict(cfg)})
    store.write_json(run / "manifest.json", store.manifest())
    tr = cfg.train
    loop = LoopConfig(steps=tr.steps, batch_size=tr.batch_size, lr=tr.lr, weight_decay=tr.weight_decay,
                      warmup=tr.warmup, grad_clip=tr.grad_clip, seed=tr.seed, threads=tr.threads,
                      log_every=tr.log_every, ckpt_every=tr.ckpt_every)
    n_params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    log(f"[train] {cfg.method} on {cfg.data.suite}: {n_params / 1e6:.2f} M trainable parameters, "
        f"{len(data.train)} samples, {tr.steps} steps")
    summary = train(model, len(data.train), data.make_batch, loop, run, desc=f"train {cfg.method}", progress=progress)
    torch.save({
        "model": model.state_dict(), "config": to_dict(cfg), "norm": data.norm.state_dict(),
        "text": data.text, "spec": dataclasses.asdict(data.spec) | {"task_ids": list(data.spec.task_ids)},
        "step": summary["step"],
    }, run / "model.pt")
    store.write_json(run / "summary.json", summary)
    log(f"[train] done in {summary['train_s']:.0f} s, final loss {summary['loss']:.4f}")
    return run


@dataclass
class LoadedPolicy:
    """A trained method plus everything the harness needs around it (normalisation, text table)."""

    method: object
    cfg: RunConfig
    norm: Normalizer
    text: torch.Tensor
    task_ids: tuple[str, ...]
    step: int
    run_dir: Path

    def act(self, obs: np.ndarray, task_ids: list[str], guidance, generators) -> np.ndarray:
        """(B, D) raw observations → (B, H, A) actions in env units."""
        o = torch.as_tensor(self.norm.obs(np.asarray(obs, dtype=np.float32)), dtype=torch.float32)
        txt = self.text[[self.task_ids.index(t) for t in task_ids]]
        with torch.no_grad():
            a = self.method.predict_chunk(o, txt, guidance, generators)
        return self.norm.unact(a.numpy())


def load_policy(run: Path) -> LoadedPolicy:
    state = torch.load(Path(run) / "model.pt", weights_only=True)
    cfg = from_dict(RunConfig, state["config"])
    spec_d = dict(state["spec"])
    spec = PolicySpec(**(spec_d | {"task_ids": tuple(spec_d["task_ids"])}))
    cls = method_class(cfg)
    tokenizer = VQVAE(spec.action_dim, spec.horizon, cfg.tokenizer) if cls.uses_tokenizer else None
    method = cls(spec, cfg, tokenizer)
    method.load_state_dict(state["model"])
    method.eval()
    return LoadedPolicy(method, cfg, Normalizer.from_state_dict(state["norm"]), state["text"], spec.task_ids,
                        state["step"], Path(run))
