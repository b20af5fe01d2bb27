"""Discrete Policy (Wu et al., ICRA 2025) as the VQActFlow paper re-implements it (Sec. II, V).

The SAME frozen VQ-VAE and the SAME DiT as VQActFlow; only the objective and the target of guidance
differ. Discrete Policy generates in the continuous codebook-embedding space and returns to the
discrete codes only at the very end:

Training: the frozen tokenizer gives z_q (B, L, d_e) and the flow runs on x_1 = z_q / s (``latent_scale``,
methods/common/latent.py, the same as VQActFlow's; s = the codebook's rms by default); x_0 ~ N(0, I), t ~ U(0, 1),
x_t = (1 - t) x_0 + t x_1 (Eq. 3); the language condition is dropped to the null embedding with
probability ``train.cond_drop``. The DiT (out_dim = d_e) regresses, in L2,
  - ``target = "endpoint"`` (default): the codebook embedding itself, ||x^_1 - z_q / s||^2 (the paper's
    "L2 regression toward codebook embeddings", Sec. IV-B), so that Discrete Policy and VQActFlow
    differ only by L2 versus cross-entropy;
  - ``target = "velocity"``: the OT velocity x_1 - x_0 (Eq. 2; protocol 1's default).

Inference: Euler integration from x_0 ~ N(0, I) of v = (x~_1 - x) / (1 - t) (endpoint; VQActFlow's
velocity of Eq. 8 with the regressed end point in place of the posterior mean), resp. of v~ (velocity),
with CFG on the network output, one batched forward per step (Eq. 4); the end point is quantised
position-wise to the nearest code of E / s (Eq. 1) and decoded by the tokenizer. (The original uses latent
*diffusion*; the paper's re-implementation, followed here, uses flow matching on the shared backbone.)
"""
from __future__ import annotations

import torch

from methods.base import Guidance, Method, PolicySpec
from methods.common.dit import DiT, Conditioner
from methods.common.vision import make_obs_encoder
from methods.common.flow import randn_rows
from methods.common.velocity import fm_loss, fm_sample
from methods.common.latent import CodeLatent
from methods.discrete_policy.options import DiscretePolicyOptions


class DiscretePolicy(Method):
    name = "discrete_policy"
    guidance = "velocity"
    uses_tokenizer = True
    Options = DiscretePolicyOptions

    def __init__(self, spec: PolicySpec, cfg, tokenizer):
        super().__init__(spec, cfg)
        self.target = cfg.method_options(DiscretePolicyOptions).target
        self.tokenizer = tokenizer.freeze()
        self.latent = CodeLatent(self.tokenizer, cfg.method_options(DiscretePolicyOptions).latent_scale)
        self.cond_drop = cfg.train.cond_drop
        L, d_e = tokenizer.seq_len, tokenizer.embed_dim
        self.conditioner = Conditioner(spec.obs_dim, spec.text_dim, cfg.model,
                                       make_obs_encoder(spec, cfg, cfg.model.d_model, cfg.model.obs_tokens))
        self.net = DiT(in_dim=d_e, out_dim=d_e, seq_len=L, cfg=cfg.model)  # x^_1 (or a velocity) in embedding space

    def context(self, obs: torch.Tensor, text: torch.Tensor, drop=None) -> torch.Tensor:
        return self.conditioner(obs, text, drop)  # (B, C, d)

    # ---- training: L2 toward z_q (or Eq. 2) in codebook-embedding space ---------------------------
    def loss(self, batch):
        with torch.no_grad():
            zq, _ = self.tokenizer.codes(batch["actions"])  # z_q (B, L, d_e)
            x1 = self.latent.target(zq)  # z_q / s (methods/common/latent.py)
        B = x1.shape[0]
        ctx = self.context(batch["obs"], batch["text"], Conditioner.drop_mask(B, self.cond_drop, batch["text"].device))
        return fm_loss(self.target, self.net, x1, ctx)

    # ---- inference: Euler with CFG (Eq. 4), then nearest code (Eq. 1) and decode ---------------
    @torch.no_grad()
    def predict_chunk(self, obs, text, guidance: Guidance, generators):
        tok = self.tokenizer
        ctx = self.context(obs, text)
        ctx_null = self.conditioner.null_context(obs, text) if guidance.cfg_weight != 1.0 else None
        x0 = randn_rows(generators, (tok.seq_len, tok.embed_dim), text.device)  # (B, L, d_e)
        x1 = fm_sample(self.target, self.net, ctx, ctx_null, x0, guidance)  # (B, L, d_e), continuous
        codes = self.latent.nearest(x1)  # (B, L): the only discrete step (nearest code of E / s)
        return tok.decode(tok.embed(codes))  # (B, H, A)
