"""Demonstrations → normalised, chunked training samples, shared by every method (matched protocol).

One sample per demo timestep t: the observation o_t, the task's instruction index, and the action
chunk a_{t:t+H} (padded past the episode's end by repeating its last action, the usual
action-chunking convention). Observations are z-scored; actions are scaled per dimension to
[-1, 1] by the training set's min/max. The statistics travel in every checkpoint.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from suites.base import Episode

DEMO_KEYS = ("task_ids", "lengths", "obs", "actions")


# ---- the demo cache file (one compressed .npz per (suite, version, seed, n)) ---------------------------
def demo_cache_path(cache_dir: Path, suite, n_per_task: int, seed: int) -> Path:
    return Path(cache_dir) / "demos" / f"{suite.name}-v{suite.version}-seed{seed}-n{n_per_task}.npz"


def write_demos(tmp: Path, episodes: list[Episode]) -> None:
    """Write ``episodes`` to the file ``tmp`` (callers go through ``store.atomic_write``)."""
    arrays: dict[str, np.ndarray] = {
        "task_ids": np.array([e.task_id for e in episodes]),
        "lengths": np.array([len(e.actions) for e in episodes], dtype=np.int64),
        "obs": np.concatenate([e.obs for e in episodes]).astype(np.float32),
        "actions": np.concatenate([e.actions for e in episodes]).astype(np.float32),
    }
    with open(tmp, "wb") as f:  # a file object: numpy would otherwise append ".npz" to the name
        np.savez_compressed(f, **arrays)


def read_demos(path: Path, suite, n_per_task: int) -> list[Episode]:
    """The demos in ``path``, checked against ``suite``: every key present, lengths consistent with the
    arrays, the suite's obs/action sizes, known task ids, ``n_per_task`` demos of each task. Raises
    ValueError (or the reader's own error) naming what is wrong."""
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in DEMO_KEYS if k not in z.files]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        task_ids, lengths, obs, actions = (z[k] for k in DEMO_KEYS)
    total = int(lengths.sum())
    if obs.shape != (total, suite.obs_dim) or actions.shape != (total, suite.action_dim):
        raise ValueError(f"arrays obs {obs.shape} / actions {actions.shape} do not match {len(lengths)} demos of "
                         f"{total} steps with obs {suite.obs_dim}-d and actions {suite.action_dim}-d")
    unknown = set(map(str, task_ids)) - set(suite.task_ids)
    if unknown:
        raise ValueError(f"unknown task ids {sorted(unknown)}")
    counts = {t: int((task_ids == t).sum()) for t in suite.task_ids}
    if any(c != n_per_task for c in counts.values()):
        raise ValueError(f"expected {n_per_task} demos per task, found {counts}")
    ends = np.cumsum(lengths)
    return [Episode(str(tid), obs[e - n:e], actions[e - n:e]) for tid, n, e in zip(task_ids, lengths, ends)]


@dataclass
class Normalizer:
    obs_mean: np.ndarray  # (D,)
    obs_std: np.ndarray  # (D,)
    act_min: np.ndarray  # (A,)
    act_max: np.ndarray  # (A,)

    @classmethod
    def fit(cls, episodes: list[Episode]) -> "Normalizer":
        obs = np.concatenate([e.obs for e in episodes]).astype(np.float64)
        act = np.concatenate([e.actions for e in episodes]).astype(np.float64)
        std = obs.std(0)
        lo, hi = act.min(0), act.max(0)
        same = (hi - lo) < 1e-6
        lo, hi = np.where(same, lo - 1, lo), np.where(same, hi + 1, hi)
        return cls(obs.mean(0).astype(np.float32), np.maximum(std, 1e-3).astype(np.float32),
                   lo.astype(np.float32), hi.astype(np.float32))

    def obs(self, x):
        return (x - self.obs_mean) / self.obs_std

    def act(self, a):
        return 2 * (a - self.act_min) / (self.act_max - self.act_min) - 1

    def unact(self, a):
        return (a + 1) / 2 * (self.act_max - self.act_min) + self.act_min

    def state_dict(self) -> dict:
        return {k: torch.as_tensor(v) for k, v in vars(self).items()}

    @classmethod
    def from_state_dict(cls, d: dict) -> "Normalizer":
        return cls(**{k: np.asarray(v, dtype=np.float32) for k, v in d.items()})


def split_episodes(episodes: list[Episode], val_every: int) -> tuple[list[Episode], list[Episode]]:
    """Every ``val_every``-th demo of each task (counting from the last) is held out."""
    if val_every <= 0:
        return list(episodes), []
    train, val, seen = [], [], {}
    for e in episodes:
        i = seen[e.task_id] = seen.get(e.task_id, -1) + 1
        (val if (i + 1) % val_every == 0 else train).append(e)
    return train, val


class ChunkDataset:
    """All training samples as tensors: obs (N, D), task (N,), actions (N, H, A), episode (N,), t (N,).

    ``task`` indexes ``task_ids`` (and the text-embedding table built from their instructions).
    """

    def __init__(self, episodes: list[Episode], task_ids: tuple[str, ...], horizon: int, norm: Normalizer):
        index = {t: i for i, t in enumerate(task_ids)}
        obs, task, chunks, ep, ts = [], [], [], [], []
        for k, e in enumerate(episodes):
            T = len(e.actions)
            a = norm.act(e.actions.astype(np.float32))
            padded = np.concatenate([a, np.repeat(a[-1:], horizon - 1, axis=0)])
            windows = np.lib.stride_tricks.sliding_window_view(padded, horizon, axis=0)  # (T, A, H)
            chunks.append(windows.transpose(0, 2, 1))
            obs.append(norm.obs(e.obs.astype(np.float32)))
            task.append(np.full(T, index[e.task_id]))
            ep.append(np.full(T, k))
            ts.append(np.arange(T))
        self.obs = torch.as_tensor(np.concatenate(obs), dtype=torch.float32)
        self.task = torch.as_tensor(np.concatenate(task), dtype=torch.long)
        self.actions = torch.as_tensor(np.concatenate(chunks), dtype=torch.float32)
        self.episode = torch.as_tensor(np.concatenate(ep), dtype=torch.long)
        self.t = torch.as_tensor(np.concatenate(ts), dtype=torch.long)
        self.task_ids = task_ids

    def __len__(self) -> int:
        return len(self.obs)

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"obs": self.obs[idx], "task": self.task[idx], "actions": self.actions[idx],
                "episode": self.episode[idx], "t": self.t[idx], "index": idx}
