"""The contrastive codebook critic and critic guidance (paper Sec. IV-D, Eqs. 11-12).

Critic C(o, c, p, t) → scalar feasibility score:
  o (B, D) normalised obs → the POLICY's frozen observation encoder (``conditioner.obs``, no gradient)
  c (B, Dt) frozen text embedding;  [enc(o), c] → fusion MLP → one conditioning token (B, 1, d)
  p (B, L, K) simplex positions → Linear(K, d) + learned positional embedding + sinusoidal(t) → (B, L, d)
  [cond; codes] → pre-norm transformer encoder → mean pool over the L + 1 tokens → MLP head → (B,)

Training (InfoNCE, demonstrations only, after the policy): every positive (o, c, codes of the demo
chunk from the policy's frozen tokenizer) is scored against one negative of each of the seven kinds
of ``NEGATIVES``; all eight inputs of a row are noised to the same t ~ U(t_min, t_max) by
p_t = (1 - t) / K + t onehot(codes); logits = C / temperature; cross-entropy with the positive at
index 0. A negative that equals its positive (a shuffle of a constant sequence, a swapped chunk with
the same codes, a "wrong" language of the same task) is not a violation and is masked out.

Guidance (Eqs. 11-12), in ``Critic.guide``:
  g = dC/dp,  lambda = lambda_max (1 - H(p^(l)) / log K) per position l,
  p~ = Proj_simplex[p + lambda (g - mean_k g)]              (step "eq11", the paper's)
  p~ = Proj_simplex[p + lambda (g - mean_k g) / ||g - mean_k g||]   (step "unit", a scale-free variant)

This file holds the model and its maths only; the stage that trains and stores a critic is
``harness.stages.pipeline.ensure_critic``.
"""
from __future__ import annotations

import copy

import torch
import torch.nn as nn
import torch.nn.functional as F

from harness.protocol.config import CriticConfig
from methods.common.dit import TimestepEmbedder
from methods.common.simplex import entropy_weight, project_simplex, tangent
from methods.common.vision import ObsEncoder, obs_map

NEGATIVES = ("temporal_shuffle", "code_replacement", "wrong_observation", "cross_demo_swap",
             "temporal_shift", "wrong_language", "wrong_vision")
CRITIC_VERSION = "1"  # bump when the meaning of the critic's inputs or training changes


class Critic(nn.Module):
    def __init__(self, obs_encoder: nn.Module, obs_feat: int, text_dim: int, seq_len: int, codebook_size: int,
                 cfg: CriticConfig):
        super().__init__()
        d, K = cfg.d_model, codebook_size
        self.cfg, self.K, self.L = cfg, K, seq_len
        self.obs_encoder = obs_encoder.requires_grad_(False)  # the policy's, frozen
        self.fuse = nn.Sequential(nn.Linear(obs_feat + text_dim, d), nn.SiLU(), nn.Linear(d, d))
        self.inp = nn.Linear(K, d)
        nn.init.normal_(self.inp.weight, std=1.0)  # Linear(onehot_k) = an embedding lookup: init like nn.Embedding
        self.pos = nn.Parameter(torch.zeros(1, seq_len, d))
        nn.init.normal_(self.pos, std=0.02)
        self.time = TimestepEmbedder(d)  # sinusoidal features of t → MLP
        layer = nn.TransformerEncoderLayer(d, cfg.heads, 4 * d, dropout=0.0, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.head = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 1))

    @classmethod
    def for_method(cls, method, text_dim: int, cfg: CriticConfig) -> "Critic":
        """A fresh critic around a trained VQActFlow's frozen observation encoder (a copy, never
        updated) and its tokenizer's sizes (L, K)."""
        enc = copy.deepcopy(method.conditioner.obs)
        obs_feat = enc.out_features if isinstance(enc, ObsEncoder) else enc[-1].out_features
        tok = method.tokenizer
        return cls(enc, obs_feat, text_dim, tok.seq_len, tok.codebook_size, cfg)

    def check_encoder(self, method) -> None:
        """Raise ValueError unless the frozen observation encoder equals ``method``'s."""
        mine = self.obs_encoder.state_dict()
        for name, w in method.conditioner.obs.state_dict().items():
            if not torch.equal(w, mine[name]):
                raise ValueError(f"the critic's frozen observation encoder differs from the policy's ({name})")

    def train(self, mode: bool = True):
        super().train(mode)
        self.obs_encoder.train(False)
        return self

    def forward(self, obs: torch.Tensor, text: torch.Tensor, p: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """obs (B, D), text (B, Dt), p (B, L, K) on the simplex, t (B,) → (B,) scores."""
        with torch.no_grad():
            f = self.obs_encoder(obs).flatten(1)  # (B, n * d_policy), frozen
        cond = self.fuse(torch.cat([f, text], -1))[:, None]  # (B, 1, d)
        x = self.inp(p) + self.pos + self.time(t)[:, None]  # (B, L, d)
        h = self.encoder(torch.cat([cond, x], 1))  # (B, L + 1, d)
        return self.head(h.mean(1)).squeeze(-1)  # (B,)

    # ---- training: InfoNCE over [positive, 7 negatives] ------------------------------------------
    def noised(self, codes: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """(..., L) codes, t broadcastable to (...) → (..., L, K): p_t = (1 - t) / K + t onehot."""
        tt = t[..., None, None]
        return (1 - tt) / self.K + tt * F.one_hot(codes, self.K).float()

    def scores(self, batch: dict, t: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 8) scores of [positive, *NEGATIVES] and (B, 8) validity; t (B,) defaults to U(t_min, t_max)."""
        obs, text, codes, valid = candidates(batch, self.K, self.cfg.replace_frac)  # (B, 8, ·)
        B, M = valid.shape
        if t is None:
            t = self.cfg.t_min + (self.cfg.t_max - self.cfg.t_min) * torch.rand(B, device=valid.device)
        tt = t[:, None].expand(B, M)  # one t per positive and its negatives
        s = self(obs_map(lambda v: v.flatten(0, 1), obs), text.flatten(0, 1), self.noised(codes, tt).flatten(0, 1),
                 tt.flatten())
        return s.view(B, M), valid

    def loss(self, batch):
        s, valid = self.scores(batch)
        logits = (s / self.cfg.temperature).masked_fill(~valid, float("-inf"))
        loss = F.cross_entropy(logits, torch.zeros(len(s), dtype=torch.long, device=s.device))
        with torch.no_grad():
            beats = (s[:, :1] > s[:, 1:]) | ~valid[:, 1:]  # (B, 7)
            metrics = {"loss": loss.detach(), "top1": beats.all(1).float().mean()}
        return loss, metrics

    # ---- guidance: Eqs. 11-12 -----------------------------------------------------------------------
    def guide(self, p: torch.Tensor, t: float, obs: torch.Tensor, text: torch.Tensor, lambda_max: float,
              step: str = "eq11") -> torch.Tensor:
        """(B, L, K) probabilities at flow time t → p~ = Proj_simplex[p + lambda(p) d].

        step "eq11": d = Pi_T(dC/dp), Eq. 11 as written; "unit": d = Pi_T(dC/dp) / ||Pi_T(dC/dp)||_2 per
        position, so lambda_max is the largest L2 step on the simplex whatever the critic's scale.
        lambda(p) = lambda_max (1 - H(p^(l)) / log K) is taken per position l. lambda_max = 0 returns
        ``p`` itself. Rows never interact, so a row's result does not depend on the rest of the batch.
        """
        if lambda_max == 0:
            return p
        x = p.detach().float().requires_grad_(True)
        with torch.enable_grad():
            score = self(obs, text, x, torch.full((p.shape[0],), float(t), device=p.device))
            (g,) = torch.autograd.grad(score.sum(), x)  # rows are independent: sum gives per-row grads
        lam = entropy_weight(x.detach(), lambda_max)  # (B, L, 1)
        d = tangent(g)  # (B, L, K)
        if step == "unit":
            d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        elif step != "eq11":
            raise ValueError(f"unknown critic step {step!r}: eq11 or unit")
        return project_simplex(x.detach() + lam * d).to(p.dtype)


# ---- negatives -------------------------------------------------------------------------------------
def _partner(B: int, device=None) -> torch.Tensor:
    """A random derangement of 0..B-1 (row i is paired with another row); identity when B = 1."""
    perm = torch.randperm(B, device=device)
    out = torch.empty(B, dtype=torch.long, device=device)
    out[perm] = perm.roll(-1)
    return out


def _differs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a != b).flatten(1).any(1)


def candidates(batch: dict, K: int, replace_frac: float):
    """[positive, *NEGATIVES] inputs of every row: obs (B, 8, D), text (B, 8, Dt), codes (B, 8, L), valid (B, 8).

    batch: obs (B, D), text (B, Dt), task (B,), codes (B, L), and from ``ContrastiveData``: codes_swap
    (a chunk of another demo), codes_shift (the same demo at another timestep), obs_vision (another
    observation of the same task). Randomness comes from the global torch RNG (seeded and checkpointed
    by the shared trainer).
    """
    obs, text, task, codes = batch["obs"], batch["text"], batch["task"], batch["codes"]
    state = obs["state"] if isinstance(obs, dict) else obs  # what "differs" compares
    B, L = codes.shape
    dev = codes.device
    rows = torch.arange(B, device=dev)
    yes = torch.ones(B, dtype=torch.bool, device=dev)
    # temporal shuffle: a random permutation of the L positions, forced to differ (swap two distinct
    # codes) unless the sequence is constant, where no permutation is a violation
    shuf = codes.gather(1, torch.rand(B, L, device=dev).argsort(1))
    const = (codes == codes[:, :1]).all(1)
    fix = ~_differs(shuf, codes) & ~const
    if fix.any():
        j = (codes != codes[:, :1]).float().argmax(1)
        swapped = codes.clone()
        swapped[rows, 0], swapped[rows, j] = codes[rows, j], codes[rows, 0]
        shuf = torch.where(fix[:, None], swapped, shuf)
    # random code replacement: round(replace_frac L) >= 1 positions get a uniformly drawn *other* code
    n = max(1, round(replace_frac * L))
    where = torch.rand(B, L, device=dev).argsort(1)[:, :n]
    repl = codes.scatter(1, where, (codes.gather(1, where) + torch.randint(1, K, (B, n), device=dev)) % K)
    # wrong observation: the observation of another row of the batch
    j_obs = _partner(B, dev)
    # wrong language, correct vision: the text of a row of another task when the batch has one
    other_task = task[None, :] != task[:, None]  # (B, B)
    j_txt = torch.where(other_task, torch.rand(B, B, device=dev), torch.full((B, B), -1.0, device=dev)).argmax(1)
    txt_wrong = text[j_txt]

    vis = batch["obs_vision"]
    if isinstance(obs, dict):
        obs_c = {k: torch.stack([v, v, v, v[j_obs], v, v, v, vis[k]], 1) for k, v in obs.items()}
        vis_state = vis["state"]
    else:
        obs_c = torch.stack([obs, obs, obs, obs[j_obs], obs, obs, obs, vis], 1)
        vis_state = vis
    text_c = torch.stack([text, text, text, text, text, text, txt_wrong, text], 1)
    codes_c = torch.stack([codes, shuf, repl, codes, batch["codes_swap"], batch["codes_shift"], codes, codes], 1)
    valid = torch.stack([yes, ~const, yes, _differs(state[j_obs], state), _differs(batch["codes_swap"], codes),
                         _differs(batch["codes_shift"], codes), _differs(txt_wrong, text),
                         _differs(vis_state, state)], 1)
    return obs_c, text_c, codes_c, valid


class ContrastiveData:
    """A ChunkDataset plus its frozen-tokenizer codes and the dataset-level negative draws.

    ``batch(idx)`` adds codes (B, L); codes_swap: a uniformly drawn chunk of any OTHER demo;
    codes_shift: the same demo at a uniformly drawn other timestep; obs_vision: an observation of
    another demo of the SAME task (so codes and language still agree; only the scene is wrong).
    """

    def __init__(self, ds, text_table: torch.Tensor, tokenizer, chunk: int = 4096):
        self.ds, self.text = ds, text_table
        with torch.no_grad():
            self.codes = torch.cat([tokenizer.codes(ds.actions[i:i + chunk])[1] for i in range(0, len(ds), chunk)])
        N, ep = len(ds), ds.episode
        self.ep_len = torch.bincount(ep)[ep]  # (N,) length of each sample's episode
        self.ep_start = torch.arange(N) - ds.t  # (N,) samples of an episode are contiguous, t = 0..T-1
        by_task = torch.argsort(ds.task * N + torch.arange(N))  # indices grouped by task, in order
        counts = torch.bincount(ds.task, minlength=len(text_table))
        starts = counts.cumsum(0) - counts
        self.by_task, self.task_start, self.task_count = by_task, starts[ds.task], counts[ds.task]
        pos = torch.empty(N, dtype=torch.long)
        pos[by_task] = torch.arange(N) - starts[ds.task[by_task]]
        self.pos_in_task = pos  # (N,) rank of each sample among its task's samples

    def __len__(self) -> int:
        return len(self.ds)

    def batch(self, idx: torch.Tensor) -> dict:
        b = self.ds.batch(idx)
        b["text"] = self.text[b["task"]]
        b["codes"] = self.codes[idx]
        N, B = len(self.ds), len(idx)
        T, s = self.ep_len[idx], self.ep_start[idx]
        u = torch.rand(B, 3)
        # the same episode at a different timestep
        shift = 1 + (u[:, 0] * (T - 1)).long().clamp(max=(T - 2).clamp(min=0))
        b["codes_shift"] = self.codes[s + (b["t"] + shift) % T]
        # any sample outside the episode's block [s, s + T)
        out = (u[:, 1] * (N - T)).long().clamp(max=(N - T - 1).clamp(min=0))
        b["codes_swap"] = self.codes[(s + T + out) % N]
        # a sample of the same task outside the episode (the episode is a contiguous run of the task's list)
        n, first = self.task_count[idx], self.pos_in_task[s]
        rest = (n - T).clamp(min=1)
        k = (first + T + (u[:, 2] * rest).long().clamp(max=rest - 1)) % n
        b["obs_vision"] = self.ds.obs_at(self.by_task[self.task_start[idx] + k])
        return b


# ---- diagnostics -------------------------------------------------------------------------------------
@torch.no_grad()
def accuracy(critic: Critic, data: ContrastiveData, seed: int = 0, repeats: int = 4, batch_size: int = 512) -> list[dict]:
    """Per negative kind: how often the positive scores above the negative, over ``repeats`` draws of
    every sample of ``data``; at t ~ U(t_min, t_max) (as trained) and at t = 1 (clean codes)."""
    critic.eval()
    wins = {k: torch.zeros(2) for k in ("all",) + NEGATIVES}
    count = {k: 0 for k in wins}
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        for _ in range(repeats):
            for i in range(0, len(data), batch_size):
                batch = data.batch(torch.arange(i, min(i + batch_size, len(data))))
                state = torch.get_rng_state()
                s_noisy, valid = critic.scores(batch)
                torch.set_rng_state(state)  # the same negatives for the clean pass
                s_clean, _ = critic.scores(batch, t=torch.ones(len(valid)))
                for c, s in enumerate((s_noisy, s_clean)):
                    beats = s[:, :1] > s[:, 1:]  # (B, 7)
                    wins["all"][c] += (beats | ~valid[:, 1:]).all(1).sum()
                    for k, name in enumerate(NEGATIVES):
                        wins[name][c] += (beats[:, k] & valid[:, k + 1]).sum()
                count["all"] += len(valid)
                for k, name in enumerate(NEGATIVES):
                    count[name] += int(valid[:, k + 1].sum())
    return [{"negative": k, "acc_noised": float(wins[k][0]) / max(1, count[k]),
             "acc_clean": float(wins[k][1]) / max(1, count[k]), "n": count[k]} for k in wins]


def guidance_scale(critic: Critic, data: ContrastiveData, t: float = 0.9, n: int = 256) -> float:
    """Median per-position norm of Pi_T(dC/dp) at flow time t on demo codes: the size of the step
    lambda = 1 takes before the simplex projection (to read a lambda sweep against)."""
    idx = torch.arange(min(n, len(data)))
    b = data.batch(idx)
    p = critic.noised(b["codes"], torch.full((len(idx),), t)).requires_grad_(True)
    with torch.enable_grad():
        (g,) = torch.autograd.grad(critic(b["obs"], b["text"], p, torch.full((len(idx),), t)).sum(), p)
    return float(tangent(g).norm(dim=-1).median())
