"""The DiT backbone shared by VQActFlow, Discrete Policy and CFM (matched protocol), and the
observation + language conditioner every method uses.

DiT block (Peebles & Xie 2023, adaLN-zero): the flow-time embedding modulates three sub-layers —
self-attention over the sequence positions, cross-attention to the context tokens (observation and
text), and an MLP — each with its own shift, scale and zero-initialised gate.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from harness.protocol.config import ModelConfig


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) flow times in [0, 1] → (B, dim) sinusoidal features (t scaled by 1000 as in DiT)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = 1000.0 * t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class TimestepEmbedder(nn.Module):
    def __init__(self, d: int, freq_dim: int = 256):
        super().__init__()
        self.freq_dim = freq_dim
        self.mlp = nn.Sequential(nn.Linear(freq_dim, d), nn.SiLU(), nn.Linear(d, d))

    def forward(self, t: torch.Tensor) -> torch.Tensor:  # (B,) → (B, d)
        return self.mlp(timestep_embedding(t, self.freq_dim))


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    def __init__(self, d: int, heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.cross = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm3 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        hidden = int(d * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(d, hidden), nn.GELU(approximate="tanh"), nn.Dropout(dropout), nn.Linear(hidden, d))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 9 * d))
        nn.init.zeros_(self.ada[-1].weight)
        nn.init.zeros_(self.ada[-1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        # x (B, L, d) sequence, c (B, d) time embedding, ctx (B, C, d) context tokens
        s1, g1, b1, s2, g2, b2, s3, g3, b3 = self.ada(c).chunk(9, dim=-1)
        h = modulate(self.norm1(x), b1, s1)
        x = x + g1[:, None] * self.attn(h, h, h, need_weights=False)[0]
        h = modulate(self.norm2(x), b2, s2)
        x = x + g2[:, None] * self.cross(h, ctx, ctx, need_weights=False)[0]
        h = modulate(self.norm3(x), b3, s3)
        return x + g3[:, None] * self.mlp(h)


class DiT(nn.Module):
    """f(x_t, t, context) for a sequence of ``seq_len`` positions of ``in_dim`` features.

    x (B, L, in_dim), t (B,), ctx (B, C, d_model) → (B, L, out_dim).
    """

    def __init__(self, in_dim: int, out_dim: int, seq_len: int, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.inp = nn.Linear(in_dim, d)
        self.pos = nn.Parameter(torch.zeros(1, seq_len, d))
        nn.init.normal_(self.pos, std=0.02)
        self.time = TimestepEmbedder(d)
        self.blocks = nn.ModuleList(DiTBlock(d, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.layers))
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.final_ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.out = nn.Linear(d, out_dim)
        for m in (self.final_ada[-1], self.out):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        h = self.inp(x) + self.pos  # (B, L, d)
        c = self.time(t)  # (B, d)
        for block in self.blocks:
            h = block(h, c, ctx)
        shift, scale = self.final_ada(c).chunk(2, dim=-1)
        return self.out(modulate(self.final_norm(h), shift, scale))  # (B, L, out_dim)


class Conditioner(nn.Module):
    """Observation and language → context tokens (B, n_obs + 1, d_model).

    The observation: state (B, D) through an MLP to ``obs_tokens`` tokens, or, with ``vision`` (the
    shared ``methods.common.vision.ObsEncoder``), the image (and state) tokens it emits. The frozen text
    embedding is projected to one token; ``drop`` (B,) bool replaces it with a learned null embedding
    (the CFG unconditional branch, trained by conditioning dropout).
    """

    def __init__(self, obs_dim: int, text_dim: int, cfg: ModelConfig, vision: nn.Module | None = None):
        super().__init__()
        d, n = cfg.d_model, cfg.obs_tokens
        if vision is None:
            self.n_obs = n
            self.obs = nn.Sequential(nn.Linear(obs_dim, d), nn.SiLU(), nn.Linear(d, n * d))
        else:
            self.n_obs = vision.n_tokens
            self.obs = vision
        self.text = nn.Linear(text_dim, d)
        self.null = nn.Parameter(torch.zeros(d))
        nn.init.normal_(self.null, std=0.02)
        self.token_type = nn.Parameter(torch.zeros(1, self.n_obs + 1, d))
        nn.init.normal_(self.token_type, std=0.02)

    def forward(self, obs, text: torch.Tensor, drop: torch.Tensor | None = None) -> torch.Tensor:
        B = text.shape[0]
        o = self.obs(obs).view(B, self.n_obs, -1)  # (B, n, d)
        c = self.text(text)  # (B, d)
        if drop is not None:
            c = torch.where(drop[:, None], self.null.expand_as(c), c)
        return torch.cat([o, c[:, None]], dim=1) + self.token_type  # (B, n + 1, d)

    def null_context(self, obs, text: torch.Tensor) -> torch.Tensor:
        return self(obs, text, torch.ones(text.shape[0], dtype=torch.bool, device=text.device))

    @staticmethod
    def drop_mask(batch_size: int, p: float, device=None) -> torch.Tensor:
        return torch.rand(batch_size, device=device) < p
