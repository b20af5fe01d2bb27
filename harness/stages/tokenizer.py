"""Stage 1: the VQ-VAE action tokenizer (paper Sec. IV-A), trained once per (dataset, K, S, seed),
frozen, stored as its own artefact and shared by every method that uses it.

Encoder E: temporal 1-D CNN, S stride-2 stages, (B, H, A) → z (B, L, d_e) with L = H / 2^S.
Quantiser: EMA codebook of size K with k-means init and dead-code replacement
(``vector_quantize_pytorch.VectorQuantize``), commitment loss (Eq. 1).
Decoder D: temporal CNN with S transposed-conv upsampling stages, (B, L, d_e) → (B, H, A), so each
output step depends on a local neighbourhood of codes.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from harness.protocol.config import TokenizerConfig


def _block(c: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(c, c, 3, padding=1), nn.GroupNorm(8, c), nn.SiLU())


class VQVAE(nn.Module):
    def __init__(self, action_dim: int, horizon: int, cfg: TokenizerConfig):
        super().__init__()
        from vector_quantize_pytorch import VectorQuantize

        c, S = cfg.channels, cfg.stages
        self.action_dim, self.horizon, self.stages = action_dim, horizon, S
        self.codebook_size, self.embed_dim = cfg.codebook_size, cfg.embed_dim
        self.seq_len = horizon // 2**S
        enc = [nn.Conv1d(action_dim, c, 1)]
        for _ in range(S):
            enc += [_block(c), _block(c), nn.Conv1d(c, c, 4, stride=2, padding=1)]
        enc += [_block(c), nn.Conv1d(c, cfg.embed_dim, 1)]
        self.encoder = nn.Sequential(*enc)
        dec = [nn.Conv1d(cfg.embed_dim, c, 1), _block(c)]
        for _ in range(S):
            dec += [nn.ConvTranspose1d(c, c, 4, stride=2, padding=1), _block(c), _block(c)]
        dec += [nn.Conv1d(c, action_dim, 1)]
        self.decoder = nn.Sequential(*dec)
        self.vq = VectorQuantize(
            dim=cfg.embed_dim, codebook_size=cfg.codebook_size, decay=cfg.ema_decay,
            kmeans_init=cfg.kmeans_init, kmeans_iters=10, dead_code_threshold_ratio=cfg.dead_code_ratio,
            commitment_weight=cfg.commitment,
        )
        self.frozen = False
        # per-dimension weights of the reconstruction loss (tokenizer.loss_scale; set before training by
        # ``set_loss_scale``, never saved: the decoded actions do not depend on them)
        self.register_buffer("loss_weight", torch.ones(action_dim), persistent=False)

    def set_loss_scale(self, actions: torch.Tensor, mode: str) -> None:
        """``mode`` "std": weight each action dimension's reconstruction error by 1 / its standard deviation
        over ``actions`` (N, H, A), floored at 1e-3 and normalised to mean 1; "none": all 1."""
        if mode == "none":
            self.loss_weight.fill_(1.0)
            return
        if mode != "std":
            raise ValueError(f"tokenizer.loss_scale={mode!r}: expected none or std")
        w = 1.0 / actions.reshape(-1, actions.shape[-1]).double().std(0).clamp_min(1e-3)
        self.loss_weight.copy_((w / w.mean()).float())

    # ---- stage-1 training ------------------------------------------------------------------------
    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        a = batch["actions"]  # (B, H, A)
        z = self.encode(a)  # (B, L, d_e)
        zq, idx, commit = self.vq(z)
        recon = self.decode(zq)
        err = (recon - a).abs()
        rec = (err * self.loss_weight).mean()
        return rec + commit, {"recon_l1": err.mean().detach(), "commit": commit.detach()}

    def freeze(self) -> "VQVAE":
        self.frozen = True
        for p in self.parameters():
            p.requires_grad_(False)
        return self.train(False)

    def train(self, mode: bool = True):
        # a frozen tokenizer never updates its EMA codebook, whatever the enclosing module does
        return super().train(mode and not self.frozen)

    # ---- the interface methods use -----------------------------------------------------------------
    @property
    def codebook(self) -> torch.Tensor:
        """(K, d_e) code embeddings e_k."""
        return self.vq.codebook

    def encode(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, H, A) normalised actions → (B, L, d_e) continuous latents z."""
        return self.encoder(actions.transpose(1, 2)).transpose(1, 2)

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, d_e) → (B, L) indices of the nearest code in L2 (Eq. 1)."""
        d = torch.cdist(x.reshape(-1, x.shape[-1]), self.codebook)  # (B*L, K)
        return d.argmin(-1).view(x.shape[:-1])

    def codes(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, H, A) → (z_q (B, L, d_e), indices (B, L)), with the frozen codebook."""
        idx = self.nearest(self.encode(actions))
        return self.embed(idx), idx

    def embed(self, idx: torch.Tensor) -> torch.Tensor:
        """(B, L) indices → (B, L, d_e) embeddings e_k."""
        return F.embedding(idx, self.codebook)

    def decode(self, zq: torch.Tensor) -> torch.Tensor:
        """(B, L, d_e) → (B, H, A) normalised actions."""
        return self.decoder(zq.transpose(1, 2)).transpose(1, 2)

    # ---- diagnostics -------------------------------------------------------------------------------
    @torch.no_grad()
    def report(self, actions: torch.Tensor, batch_size: int = 4096) -> dict:
        """Reconstruction error and codebook usage on ``actions`` (N, H, A) (normalised units)."""
        mse, l1, counts = 0.0, 0.0, torch.zeros(self.codebook_size)
        for i in range(0, len(actions), batch_size):
            a = actions[i : i + batch_size]
            zq, idx = self.codes(a)
            r = self.decode(zq)
            mse += F.mse_loss(r, a, reduction="sum").item()
            l1 += F.l1_loss(r, a, reduction="sum").item()
            counts += torch.bincount(idx.flatten(), minlength=self.codebook_size).float()
        n = actions.numel()
        p = counts / counts.sum()
        entropy = -(p[p > 0] * p[p > 0].log()).sum().item()
        return {
            "recon_mse": mse / n, "recon_l1": l1 / n, "perplexity": math.exp(entropy),
            "codes_used": int((counts > 0).sum()), "dead_codes": int((counts == 0).sum()),
            "codebook_size": self.codebook_size, "samples": len(actions),
        }
