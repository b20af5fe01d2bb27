"""VQActFlow: variational flow matching over VQ-VAE action tokens (paper Sec. IV-B, IV-C).

Training (Eqs. 3, 5, 6): the frozen tokenizer gives z_q (B, L, d_e) and indices k* (B, L); the flow runs
on x_1 = z_q / s (``latent_scale``, methods/common/latent.py: s = 1 by default, the codebook's rms with
``codebook_rms``);
x_0 ~ N(0, I), t ~ U(0, 1), x_t = (1 - t) x_0 + t x_1; the DiT predicts logits h (B, L, K) and the
loss is the cross-entropy to k*, summed over the L positions.

Inference (Eqs. 7-10): at each Euler step p = softmax(h~) with h~ = h_null + w (h_c - h_null)
(CFG on logits, one batched forward; ``eval.temperature`` tau, not in the paper, makes it softmax(h~ / tau));
optional critic guidance (Eqs. 11-12) adjusts p; the posterior mean mu = p @ (E / s) gives the velocity v = (mu - x) / (1 - t). The end point is quantised position-wise
to the nearest code of E / s and decoded by the tokenizer.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from methods.base import Guidance, Method, PolicySpec
from methods.common.dit import DiT, Conditioner
from methods.common.vision import make_obs_encoder
from methods.common.flow import guided_parts, ot_path, randn_rows, time_grid
from methods.common.latent import CodeLatent
from methods.common.simplex import entropy_weight
from methods.vqactflow.options import VQActFlowOptions


@dataclass
class ChunkSample:
    actions: torch.Tensor  # (B, H, A) normalised
    codes: torch.Tensor  # (B, L) chosen code indices
    probs: torch.Tensor  # (B, N, L, K) code probabilities used at every Euler step (after guidance)
    trace: dict | None = None  # with sample(trace=True): what recordings show, per Euler step


class VQActFlow(Method):
    name = "vqactflow"
    guidance = "logits"
    supports_critic = True
    uses_tokenizer = True
    Options = VQActFlowOptions

    def __init__(self, spec: PolicySpec, cfg, tokenizer):
        super().__init__(spec, cfg)
        self.tokenizer = tokenizer.freeze()
        self.latent = CodeLatent(self.tokenizer, cfg.method_options(VQActFlowOptions).latent_scale)
        self.cond_drop = cfg.train.cond_drop
        L, d_e, K = tokenizer.seq_len, tokenizer.embed_dim, tokenizer.codebook_size
        self.conditioner = Conditioner(spec.obs_dim, spec.text_dim, cfg.model,
                                       make_obs_encoder(spec, cfg, cfg.model.d_model, cfg.model.obs_tokens))
        self.net = DiT(in_dim=d_e, out_dim=K, seq_len=L, cfg=cfg.model)

    def context(self, obs: torch.Tensor, text: torch.Tensor, drop=None) -> torch.Tensor:
        return self.conditioner(obs, text, drop)  # (B, C, d)

    # ---- training: Eq. 6 -------------------------------------------------------------------------
    def loss(self, batch):
        with torch.no_grad():
            zq, k_star = self.tokenizer.codes(batch["actions"])  # (B, L, d_e), (B, L)
            x1 = self.latent.target(zq)  # z_q / s
        B = x1.shape[0]
        x0 = torch.randn_like(x1)
        t = torch.rand(B, device=x1.device)
        xt = ot_path(x0, x1, t)
        ctx = self.context(batch["obs"], batch["text"], Conditioner.drop_mask(B, self.cond_drop, x1.device))
        logits = self.net(xt, t, ctx)  # (B, L, K)
        ce = F.cross_entropy(logits.transpose(1, 2), k_star, reduction="none")  # (B, L)
        loss = ce.sum(1).mean()
        acc = (logits.argmax(-1) == k_star).float().mean()
        return loss, {"ce": loss.detach(), "code_acc": acc}

    # ---- inference: Eqs. 7-10 (+ 11-12 via the critic) -------------------------------------------
    @torch.no_grad()
    def sample(self, obs, text, guidance: Guidance, generators, trace: bool = False) -> ChunkSample:
        """trace: also return, per Euler step, the conditional probabilities (what w = 1 would use),
        the probabilities after CFG and before the critic, their entropy, lambda(t) and the critic's
        score (the same arithmetic as without trace, so the same actions)."""
        tok = self.tokenizer
        E = self.latent.codebook()  # (K, d_e): E / s, the codes in flow space
        B, N = text.shape[0], guidance.euler_steps
        ctx = self.context(obs, text)
        ctx_null = self.conditioner.null_context(obs, text) if guidance.cfg_weight != 1.0 else None
        x = randn_rows(generators, (tok.seq_len, tok.embed_dim), text.device)  # x_0 (B, L, d_e), CPU-drawn noise
        probs, extra = [], {"cond": [], "cfg": [], "entropy": [], "lambda": [], "critic_score": []}
        for t in time_grid(N):
            tb = torch.full((B,), t, device=text.device)
            h, h_c = guided_parts(self.net, x, tb, ctx, ctx_null, guidance.cfg_weight)  # (B, L, K), Eq. 9
            p = (h if guidance.temperature == 1.0 else h / guidance.temperature).softmax(-1)  # Eq. 10 (tau = 1)
            if trace:
                extra["cond"].append(h_c.softmax(-1))
                extra["cfg"].append(p)
            if guidance.critic_lambda > 0:
                if trace:
                    extra["lambda"].append(entropy_weight(p, guidance.critic_lambda)[..., 0])  # (B, L)
                    extra["critic_score"].append(guidance.critic(obs, text, p, tb))  # (B,)
                with torch.enable_grad():
                    p = guidance.critic.guide(p, t, obs, text, guidance.critic_lambda, guidance.critic_step)  # Eqs. 11-12
            if trace:
                extra["entropy"].append(torch.special.entr(p.clamp(min=0)).sum(-1))  # (B, L)
            probs.append(p)
            mu = p @ E  # posterior mean, Eq. 7: (B, L, d_e)
            v = (mu - x) / (1 - t)  # Eq. 8
            x = x + v / N
        codes = self.latent.nearest(x)  # (B, L)
        actions = tok.decode(tok.embed(codes))
        out = ChunkSample(actions, codes, torch.stack(probs, dim=1))
        if trace:
            out.trace = {k: torch.stack(v, dim=1) for k, v in extra.items() if v}  # (B, N, ...)
            out.trace |= {"probs": out.probs, "codes": codes}
        return out

    def trace_chunk(self, obs, text, guidance, generators):
        s = self.sample(obs, text, guidance, generators, trace=True)
        return s.actions, s.trace

    def predict_chunk(self, obs, text, guidance, generators):
        return self.sample(obs, text, guidance, generators).actions
