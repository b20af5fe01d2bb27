"""CFM: conditional flow matching on raw normalised action chunks (paper Sec. III-B, Eqs. 2-4).

The matched-protocol continuous baseline: the same DiT as VQActFlow and Discrete Policy, but the
sequence is the action chunk itself, H positions of A features (in_dim = out_dim = A), and no
tokenizer is involved.

Training (Eqs. 2-3): x_1 = a_{1:H} (B, H, A) normalised to [-1, 1]; x_0 ~ N(0, I), t ~ U(0, 1),
x_t = (1 - t) x_0 + t x_1; the DiT regresses the velocity x_1 - x_0 in L2, with the language
condition dropped to the null embedding with probability ``train.cond_drop``.

Inference (Eq. 4): Euler integration of v~ = v_null + w (v_c - v_null) (CFG on the velocity, one
batched forward per step) from x_0 ~ N(0, I); the end point is the chunk (not clipped, like the
tokenizer's decoder output; the executor/env handle the action range).

The loss and the sampler are ``methods/common/velocity.py`` (our own, on ``methods/common/flow.py``),
not the ``flow_matching`` library (``CondOTProbPath`` + ``ODESolver``) that the authors' CFM
baseline uses: that library is not installed, is licensed CC BY-NC, and every method here must share
one time convention, one Euler grid and one CFG formula.
"""
from __future__ import annotations

import torch

from methods.base import Guidance, Method, PolicySpec
from methods.common.dit import DiT, Conditioner
from methods.common.vision import make_obs_encoder
from methods.common.flow import randn_rows
from methods.common.velocity import sample_velocity, velocity_loss


class CFM(Method):
    name = "cfm"
    guidance = "velocity"
    uses_tokenizer = False

    def __init__(self, spec: PolicySpec, cfg, tokenizer=None):
        super().__init__(spec, cfg)
        self.cond_drop = cfg.train.cond_drop
        H, A = spec.horizon, spec.action_dim
        self.conditioner = Conditioner(spec.obs_dim, spec.text_dim, cfg.model,
                                       make_obs_encoder(spec, cfg, cfg.model.d_model, cfg.model.obs_tokens))
        self.net = DiT(in_dim=A, out_dim=A, seq_len=H, cfg=cfg.model)  # one position per action step

    def context(self, obs: torch.Tensor, text: torch.Tensor, drop=None) -> torch.Tensor:
        return self.conditioner(obs, text, drop)  # (B, C, d)

    # ---- training: Eqs. 2-3 on action chunks ----------------------------------------------------
    def loss(self, batch):
        x1 = batch["actions"]  # (B, H, A)
        B = x1.shape[0]
        ctx = self.context(batch["obs"], batch["text"], Conditioner.drop_mask(B, self.cond_drop, batch["text"].device))
        return velocity_loss(self.net, x1, ctx)

    # ---- inference: Eq. 4 -----------------------------------------------------------------------
    @torch.no_grad()
    def predict_chunk(self, obs, text, guidance: Guidance, generators):
        ctx = self.context(obs, text)
        ctx_null = self.conditioner.null_context(obs, text) if guidance.cfg_weight != 1.0 else None
        x0 = randn_rows(generators, (self.spec.horizon, self.spec.action_dim), text.device)  # (B, H, A)
        return sample_velocity(self.net, ctx, ctx_null, x0, guidance)  # (B, H, A)
