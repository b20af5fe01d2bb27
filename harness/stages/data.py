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

# ---- observation modes (obs.mode) ---------------------------------------------------------------------
# obs.mode -> (the observation vector the data and the envs carry, the PolicySpec mode a method builds for).
# "proprio" modes carry the suite's standard proprioception (LIBERO's 8-d) instead of its state vector; the
# methods see it exactly as they see a state ("image+proprio" is "image+state" on that vector).
OBS_MODES = {"state": ("state", "state"), "image": ("state", "image"), "image+state": ("state", "image+state"),
             "proprio": ("proprio", "state"), "image+proprio": ("proprio", "image+state")}


def obs_vector(cfg) -> str:
    """The observation vector of ``cfg``: "state" or "proprio". ``obs.mode=image`` (the vector is no input
    of the policy then, only of the normalisation statistics) carries "proprio" with recorded demos, so an
    image-only run needs nothing from the files but frames and actions (the LeRobot copies hold no
    MuJoCo state), and "state" with scripted demos, as it always did."""
    vector, _ = OBS_MODES[cfg.obs.mode]
    if cfg.obs.mode == "image" and cfg.data.demos:
        return "proprio"
    return vector


def spec_mode(cfg) -> str:
    """The ``PolicySpec.obs_mode`` (state, image, image+state) that ``cfg.obs.mode`` builds a method for."""
    return OBS_MODES[cfg.obs.mode][1]


def uses_images(cfg) -> bool:
    return spec_mode(cfg) != "state"


# ---- the demo cache file (one compressed .npz per (suite, version, seed, n)) ---------------------------
def demo_cache_path(cache_dir: Path, suite, n_per_task: int, seed: int, noise: float = 0.0, until: str = "end") -> Path:
    """The scripted demos' cache file; ``noise``: ``data.demo_noise`` (DART), named only when set, with
    ``until`` (``data.demo_noise_until``) where it is not "end"."""
    dart = (f"-dart{noise:g}" + ("" if until == "end" else f"-until-{until}")) if noise else ""
    return Path(cache_dir) / "demos" / f"{suite.name}-v{suite.version}-seed{seed}{dart}-n{n_per_task}.npz"


def write_demos(tmp: Path, episodes: list[Episode], attempts: dict[str, int] | None = None) -> None:
    """Write ``episodes`` to the file ``tmp`` (callers go through ``store.atomic_write``), with the
    demonstrator's attempts per task where the suite counted them (``demo_attempts``). The bytes depend
    on the demos alone (a regenerated cache is identical); the time it took is in ``demo_timing_path``."""
    arrays: dict[str, np.ndarray] = {
        "task_ids": np.array([e.task_id for e in episodes]),
        "lengths": np.array([len(e.actions) for e in episodes], dtype=np.int64),
        "obs": np.concatenate([e.obs for e in episodes]).astype(np.float32),
        "actions": np.concatenate([e.actions for e in episodes]).astype(np.float32),
    }
    if all(e.start is not None for e in episodes):  # where each started: replaying it renders its frames
        arrays["starts"] = np.array([e.start for e in episodes], dtype=np.int64)
    if episodes and all(e.source is not None for e in episodes):  # recorded demos: where in the files
        arrays["sources"] = np.array([e.source for e in episodes])
    if attempts:
        arrays["attempt_tasks"] = np.array(list(attempts))
        arrays["attempt_counts"] = np.array(list(attempts.values()), dtype=np.int64)
    with open(tmp, "wb") as f:  # a file object: numpy would otherwise append ".npz" to the name
        np.savez_compressed(f, **arrays)


def read_demo_attempts(path: Path) -> dict[str, int] | None:
    """{task: attempts the demonstrator needed} stored with a demo cache file, or None (not counted)."""
    with np.load(path, allow_pickle=False) as z:
        if "attempt_tasks" not in z.files:
            return None
        return {str(t): int(n) for t, n in zip(z["attempt_tasks"], z["attempt_counts"])}


def demo_parts_dir(cache: Path) -> Path:
    """Where a long scripted-demo generation keeps each finished task's demos (``<task>.npz``, removed once
    the cache file ``cache`` is whole): a stopped run goes on from them (``harness.stages.pipeline.generate_demos``)."""
    cache = Path(cache)
    return cache.parent / f"{cache.name}.parts"


def demo_timing_path(cache: Path) -> Path:
    """The sidecar beside a demo cache file holding how long its generation took (what ``harness
    reproduce``'s estimate calibrates on): timing never enters the cache's bytes."""
    return cache.with_name(cache.name.removesuffix(".npz") + ".timing.json")


def read_demo_seconds(cache: Path) -> float | None:
    """Process-seconds per demo the scripted generation of a demo cache file took (its wall time times the
    processes that generated it, ``"workers"``, 1 where not recorded), or None (not recorded)."""
    import json

    try:
        t = json.loads(demo_timing_path(cache).read_text())
        return float(t["seconds"]) * int(t.get("workers", 1)) / int(t["demos"]) if int(t["demos"]) > 0 else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


# scripted demos, seconds per successful demo with the demonstrator's failed attempts (docs/results.md):
# libero-goal version 3's 500 demos in 1387 s (Intel Xeon, 2026-12-18, beside one other job; libero-90
# takes its figure, unmeasured), robosuite-pick4's 400 in 11 min (2026-12-18); the other suites fall back
# to DEFAULT_DEMO_S_OTHER (metaworld-goal and pointmass-goal measured on AMD EPYC, 2026-12-22, alone). A
# root's demo caches with a timing sidecar calibrate it (``demo_seconds``), in process-seconds per demo.
DEFAULT_DEMO_S = {"libero-goal": 2.8, "libero-90": 2.8, "robosuite-pick4": 1.7, "metaworld-goal": 0.24,
                  "pointmass-goal": 0.002}
DEFAULT_DEMO_S_OTHER = 1.0


def demo_seconds(root: Path, suite: str) -> tuple[float, str | None]:
    """(process-seconds per scripted demo of ``suite``, where the figure comes from): the median over the
    demo caches under ``root`` with a timing sidecar, else ``DEFAULT_DEMO_S`` (source None). What
    ``harness.scale.plans.throughput`` estimates with and ``harness.stages.pipeline.ensure_demos`` sizes its pool by."""
    import statistics

    measured = [sec for cache in (root / "cache" / "demos").glob(f"{suite}-v*.npz")
                if (sec := read_demo_seconds(cache)) is not None]  # None where the cache has no sidecar
    if measured:
        return statistics.median(measured), f"median of {len(measured)} demo cache(s) of {suite}"
    return DEFAULT_DEMO_S.get(suite, DEFAULT_DEMO_S_OTHER), None


def read_demos(path: Path, suite, n_per_task: int) -> list[Episode]:
    """The demos in ``path``, checked against ``suite``: every key present, lengths consistent with the
    arrays, the suite's obs/action sizes, known task ids, ``n_per_task`` demos of each task. Raises
    ValueError (or the reader's own error) naming what is wrong."""
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in DEMO_KEYS if k not in z.files]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        task_ids, lengths, obs, actions = (z[k] for k in DEMO_KEYS)
        starts = z["starts"] if "starts" in z.files else None
    if starts is not None and starts.shape != (len(lengths), 2):
        raise ValueError(f"array starts has shape {starts.shape}, expected ({len(lengths)}, 2)")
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
    return [Episode(str(tid), obs[e - n:e], actions[e - n:e],
                    start=None if starts is None else (int(starts[i, 0]), int(starts[i, 1])))
            for i, (tid, n, e) in enumerate(zip(task_ids, lengths, ends))]


# ---- images: rendered once per demo step, in one chunked, compressed HDF5 file -------------------------
def image_cache_path(cache_dir: Path, suite, n_per_task: int, seed: int, cameras: tuple[str, ...], size: int) -> Path:
    return Path(cache_dir) / "demos" / f"{suite.name}-v{suite.version}-seed{seed}-n{n_per_task}-{'+'.join(cameras)}-{size}.h5"


def image_parts_dir(cache: Path) -> Path:
    """Where a stopped build of the image cache ``cache`` keeps its rendered demos (one ``<demo digest>.npz``
    each, removed once the cache is whole): the render resumes from it and plan estimates calibrate on it."""
    cache = Path(cache)
    return cache.parent / f"{cache.name}.parts"


def recorded_image_cache_path(cache_dir: Path, suite, digest: str, n_per_task: int, cameras: tuple[str, ...],
                              size: int, reader: str) -> Path:
    """The frames of recorded demos: keyed by the files' content digest, the cameras, the size and the
    reader's version (``reader``: what the files' bytes turn into, orientation included)."""
    return (Path(cache_dir) / "demos" /
            f"{suite.name}-v{suite.version}-recorded-{digest}-n{n_per_task}-{'+'.join(cameras)}-{size}-r{reader}.h5")


def write_images(tmp: Path, episodes: list[Episode], frames, cameras: tuple[str, ...], size: int) -> None:
    """Write the frames of ``episodes`` (``frames(episode) -> {camera: (T, size, size, 3) uint8}``, one
    episode at a time, so a suite's frames never sit in memory together) to the HDF5 file ``tmp``: one
    dataset per camera, (N, size, size, 3) uint8, one chunk per frame, lzf-compressed."""
    import h5py

    total = sum(len(e.actions) for e in episodes)
    with h5py.File(tmp, "w") as f:
        f.attrs["cameras"] = ",".join(cameras)
        f.attrs["size"] = size
        f.attrs["lengths"] = np.array([len(e.actions) for e in episodes], dtype=np.int64)
        ds = {c: f.create_dataset(c, (total, size, size, 3), dtype="uint8", chunks=(1, size, size, 3),
                                  compression="lzf") for c in cameras}
        at = 0
        for e in episodes:
            fr = frames(e)
            for c in cameras:
                if fr[c].shape != (len(e.actions), size, size, 3):
                    raise ValueError(f"{c}: {fr[c].shape} frames for an episode of {len(e.actions)} steps")
                ds[c][at:at + len(e.actions)] = fr[c]
            at += len(e.actions)


class ImageStore:
    """Reads frames from an image cache file on demand (a batch at a time; the file is opened lazily in
    each process). ``read(frame_index)`` → (B, C, size, size, 3) uint8 in camera order."""

    def __init__(self, path: Path, cameras: tuple[str, ...], size: int):
        self.path, self.cameras, self.size = Path(path), tuple(cameras), size
        self._file = None

    @classmethod
    def check(cls, path: Path, episodes: list[Episode], cameras: tuple[str, ...], size: int) -> "ImageStore":
        """The store of ``path`` after checking it matches ``episodes`` (ValueError naming the problem)."""
        import h5py

        with h5py.File(path, "r") as f:
            if f.attrs.get("cameras") != ",".join(cameras) or int(f.attrs.get("size", -1)) != size:
                raise ValueError(f"holds cameras {f.attrs.get('cameras')!r} at {f.attrs.get('size')} px, "
                                 f"not {','.join(cameras)!r} at {size}")
            want = [len(e.actions) for e in episodes]
            if list(f.attrs.get("lengths", [])) != want:
                raise ValueError("its episode lengths differ from the demos'")
            for c in cameras:
                if f[c].shape != (sum(want), size, size, 3):
                    raise ValueError(f"dataset {c} has shape {f[c].shape}")
            f[cameras[0]][sum(want) - 1]  # the last chunk decodes: the file is whole
        return cls(path, cameras, size)

    def read(self, index) -> "torch.Tensor":
        import h5py

        if self._file is None:
            self._file = h5py.File(self.path, "r")
        idx = np.asarray(index, dtype=np.int64)
        order = np.unique(idx)  # h5py reads increasing, unique indices
        pos = np.searchsorted(order, idx)
        out = np.stack([self._file[c][order][pos] for c in self.cameras], axis=1)  # (B, C, s, s, 3)
        return torch.from_numpy(out)

    def __getstate__(self):  # picklable for spawned workers: the file handle reopens there
        return {"path": self.path, "cameras": self.cameras, "size": self.size, "_file": None}


def random_shift(images: "torch.Tensor", pad: int, gen: "torch.Generator") -> "torch.Tensor":
    """DrQ random shift: (B, C, H, W, 3) uint8, each sample padded by ``pad`` (edge pixels repeated)
    and cropped back at an offset drawn from ``gen`` (the same offset for all its cameras)."""
    if pad <= 0:
        return images
    B, C, H, W, _ = images.shape
    x = images.permute(0, 1, 4, 2, 3).flatten(1, 2).float()  # (B, C*3, H, W)
    x = torch.nn.functional.pad(x, (pad, pad, pad, pad), mode="replicate")
    off = torch.randint(0, 2 * pad + 1, (B, 2), generator=gen)
    out = torch.stack([x[b, :, off[b, 0]:off[b, 0] + H, off[b, 1]:off[b, 1] + W] for b in range(B)])
    return out.view(B, C, 3, H, W).permute(0, 1, 3, 4, 2).round().to(torch.uint8)


# ---- observation features (obs.features) -----------------------------------------------------------------
@dataclass(frozen=True)
class ObsFeatures:
    """What the policy observes of the state vector, before normalisation.

    ``obs.features = "relative"``: each declared point's position minus the hand's, appended to the
    observation vector (robomimic's object-to-eef convention), where a network would otherwise have to
    learn the difference of two absolute positions from their normalised coordinates. ``hand`` and
    ``points`` are offsets of 3-d positions in the vector (``Suite.positions``). A point whose three
    values are all zero is a padded slot (a scene without that object): its relative position is zero.
    ``obs.drop``: the ``drop`` blocks, (offset, length) of the vector (``Suite.state_blocks``), left out
    (after the relative positions were taken from the whole vector). A pure function of the one vector,
    applied by ``Normalizer.obs`` in training and evaluation alike."""

    hand: int
    points: tuple[int, ...]
    drop: tuple[tuple[int, int], ...] = ()

    def dim(self, d: int) -> int:
        return d + 3 * len(self.points) - sum(n for _, n in self.drop)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        hand = x[..., self.hand:self.hand + 3]
        rel = []
        for p in self.points:
            pos = x[..., p:p + 3]
            rel.append(np.where(np.any(pos != 0, axis=-1, keepdims=True), pos - hand, 0).astype(x.dtype))
        if self.drop:
            keep = np.ones(x.shape[-1], dtype=bool)
            for off, n in self.drop:
                keep[off:off + n] = False
            x = x[..., keep]
        return np.concatenate([x, *rel], axis=-1)

    def state_dict(self) -> dict:
        return {"hand": self.hand, "points": list(self.points)} | (
            {"drop": [list(b) for b in self.drop]} if self.drop else {})

    @classmethod
    def from_state_dict(cls, d: dict) -> "ObsFeatures":
        return cls(int(d["hand"]), tuple(int(p) for p in d["points"]),
                   tuple((int(o), int(n)) for o, n in d.get("drop", ())))  # no "drop": written before it existed


def obs_features(cfg, suite) -> ObsFeatures | None:
    """The feature map of ``cfg.obs.features`` and ``cfg.obs.drop`` on ``suite``'s state vector (None when
    neither is set); the config's ``check`` made sure the suite declares its positions and the blocks named
    (``harness.protocol.config.check_obs_features``, ``check_obs_drop``)."""
    if cfg.obs.features == "none" and not cfg.obs.drop:
        return None
    hand, points = suite.positions if cfg.obs.features == "relative" else (0, ())
    blocks = {name: (off, n) for name, off, n in suite.state_blocks}
    drop = tuple(sorted(blocks[b.strip()] for b in cfg.obs.drop.split(","))) if cfg.obs.drop else ()
    return ObsFeatures(hand, tuple(points), drop)


@dataclass
class Normalizer:
    """Per-dimension standardisation of observations (after ``features``, when set) and [-1, 1] scaling of
    actions, fitted on the training demos; the one path every observation takes into a policy."""

    obs_mean: np.ndarray  # (D,) of the featured vector
    obs_std: np.ndarray  # (D,)
    act_min: np.ndarray  # (A,)
    act_max: np.ndarray  # (A,)
    features: ObsFeatures | None = None

    @classmethod
    def fit(cls, episodes: list[Episode], features: ObsFeatures | None = None) -> "Normalizer":
        obs = np.concatenate([e.obs for e in episodes]).astype(np.float64)
        if features is not None:
            obs = features(obs)
        act = np.concatenate([e.actions for e in episodes]).astype(np.float64)
        std = obs.std(0)
        lo, hi = act.min(0), act.max(0)
        same = (hi - lo) < 1e-6
        lo, hi = np.where(same, lo - 1, lo), np.where(same, hi + 1, hi)
        return cls(obs.mean(0).astype(np.float32), np.maximum(std, 1e-3).astype(np.float32),
                   lo.astype(np.float32), hi.astype(np.float32), features)

    def obs(self, x):
        if self.features is not None:
            x = self.features(x)
        return (x - self.obs_mean) / self.obs_std

    def act(self, a):
        return 2 * (a - self.act_min) / (self.act_max - self.act_min) - 1

    def unact(self, a):
        return (a + 1) / 2 * (self.act_max - self.act_min) + self.act_min

    def state_dict(self) -> dict:
        out = {k: torch.as_tensor(v) for k, v in vars(self).items() if k != "features"}
        return out | ({"features": self.features.state_dict()} if self.features is not None else {})

    @classmethod
    def from_state_dict(cls, d: dict) -> "Normalizer":
        feats = ObsFeatures.from_state_dict(d["features"]) if d.get("features") else None
        return cls(**{k: np.asarray(v, dtype=np.float32) for k, v in d.items() if k != "features"}, features=feats)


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

    ``task`` indexes ``task_ids`` (and the text-embedding table built from their instructions). With an
    ``images`` store, a sample's observation is ``{"state": (D,), "images": (C, s, s, 3) uint8}``, its
    frames read from the store when a batch is made (never all in memory).
    """

    def __init__(self, episodes: list[Episode], task_ids: tuple[str, ...], horizon: int, norm: Normalizer,
                 images: ImageStore | None = None):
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
        self.images = images
        if images is not None:  # each sample's frame in the store
            self.frame = torch.as_tensor(np.concatenate([e.frame0 + np.arange(len(e.actions)) for e in episodes]))

    def __len__(self) -> int:
        return len(self.obs)

    def obs_at(self, idx: torch.Tensor):
        """The observations of samples ``idx``: (B, D), or {"state": (B, D), "images": (B, C, s, s, 3)}."""
        if self.images is None:
            return self.obs[idx]
        return {"state": self.obs[idx], "images": self.images.read(self.frame[idx].numpy())}

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"obs": self.obs_at(idx), "task": self.task[idx], "actions": self.actions[idx],
                "episode": self.episode[idx], "t": self.t[idx], "index": idx}

    def action_batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """Only the action chunks (the tokenizer's batches: no observation is read)."""
        return {"actions": self.actions[idx]}


def ambiguity(ds: ChunkDataset, obs_tol: float = 0.02, act_tol: float = 0.25, block: int = 2048,
              skip_adjacent: bool = False) -> dict:
    """How far the training targets are a function of what the policy observes: per task, the share of
    samples that have a *twin* (another sample of the same task, any demo, any step) whose normalised
    observation is within ``obs_tol`` rms of theirs while the target differs by more than ``act_tol``
    rms (normalised action units, range [-1, 1]), for the next action alone and for the whole chunk.

    A demonstrator that acts on a hidden counter or phase (a grasp held for a fixed number of steps)
    shows up here: the same observation is labelled "hold" many times and "move on" once. Metaworld's
    experts, functions of their observation, give about 0 (docs/ceilings.md). Returns {task: {"n",
    "next_action", "chunk"}} with the shares in [0, 1].

    ``skip_adjacent``: a sample's twins exclude the steps just before and after it in its own demo. A
    demonstrator that switches when an observed quantity crosses a threshold (a finger velocity falling
    under 0.01 m/s) has near-identical observations with different actions at the one step of the switch:
    a discontinuous function of the observation, not hidden state. A hidden counter that holds k steps
    at rest still shows, in the twins 2…k steps apart (tests/test_observable.py)."""
    out = {}
    D = ds.obs.shape[1]
    HA = ds.actions.shape[1] * ds.actions.shape[2]
    for i, tid in enumerate(ds.task_ids):
        sel = torch.nonzero(ds.task == i).flatten()
        if len(sel) == 0:
            continue
        o = ds.obs[sel].double()
        a1 = ds.actions[sel, 0].double()
        ac = ds.actions[sel].reshape(len(sel), -1).double()
        bad_next = torch.zeros(len(sel), dtype=torch.bool)
        bad_chunk = torch.zeros(len(sel), dtype=torch.bool)
        for s in range(0, len(sel), block):
            near = torch.cdist(o[s:s + block], o) / D ** 0.5 <= obs_tol  # (b, n) rms distance
            near[torch.arange(near.shape[0]), torch.arange(s, s + near.shape[0])] = False  # not itself
            if skip_adjacent:
                ep, t = ds.episode[sel], ds.t[sel]
                near &= ~((ep[s:s + block, None] == ep[None]) & ((t[s:s + block, None] - t[None]).abs() <= 1))
            far_next = torch.cdist(a1[s:s + block], a1) / a1.shape[1] ** 0.5 > act_tol
            far_chunk = torch.cdist(ac[s:s + block], ac) / HA ** 0.5 > act_tol
            bad_next[s:s + block] = (near & far_next).any(1)
            bad_chunk[s:s + block] = (near & far_chunk).any(1)
        out[tid] = {"n": len(sel), "next_action": float(bad_next.double().mean()),
                    "chunk": float(bad_chunk.double().mean())}
    return out
