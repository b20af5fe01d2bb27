"""MT-ACT (Bharadhwaj et al., RoboAgent 2023): ACT's CVAE transformer with language conditioning.

A Table I baseline, after the public code (robopen/roboagent ``detr/models/detr_vae.py``,
``transformer.py``, ``resnet_film.py``) and LeRobot ``policies/act``. No tokenizer, no CFG
(``guidance = None``; ``Method.check_guidance`` rejects w != 1).

CVAE encoder (training only), a transformer encoder over [CLS, proprio token, H action tokens]:
    (mu, log sigma^2) = Linear(out_CLS)  (B, 2 z_dim),   z = mu + sigma * eps,  eps ~ N(0, I)
Decoder: a transformer encoder over the memory tokens
    [z token, proprio token, n observation-feature tokens, language token]
and a transformer decoder whose H learned queries cross-attend to that memory → a^ (B, H, A).
    loss = |a - a^|_1 (mean over chunk elements) + kl_weight * KL(N(mu, sigma^2) || N(0, I)) (sum over z, mean over B)
Inference: z = 0 (the prior mean), so a chunk is a deterministic function of (o, c); the generators
are not used. Temporal ensembling (k = 0.01 in ACT / MT-ACT) is not part of this file: it is the shared
chunk executor's option (``--set eval.temporal_ensemble=0.01 --set eval.n_exec=1``), the same for every
method.

Language, and what stands in for FiLM. MT-ACT uses a 384-d sentence embedding twice: (a) as FiLM
(gamma, beta from a linear map of the embedding, applied as (1 + gamma) * x + beta) inside ResNet-18
blocks 1-3, so the instruction modulates the camera features, and (b) projected (Linear 384 → d) to an
extra encoder token. This suite is state-based, so there is no ResNet to modulate. Here the observation
vector goes through a 2-layer MLP (the "observation-feature" network that plays the camera backbone's
role and emits the n observation-feature tokens), and FiLM from the instruction embedding is applied
after each of its two hidden linear layers, before the ReLU, in the reference's (1 + gamma) x + beta
form (zero-initialised, so it starts as the identity). As in ACT, a separate un-modulated linear
proprio token carries the raw state, and (b) is kept as is: the language token. The CVAE encoder sees
no language (as in MT-ACT: [CLS, qpos, actions]).

Other deviations: learned positional embeddings added once to the inputs (DETR/ACT add fixed sinusoids
to q and k in every layer); the shared trainer's AdamW, lr and schedule (reference lr 1e-5, batch 64);
no padding mask (the harness pads chunks past an episode's end by repeating the last action).
Sizes: CPU defaults are small; the references use d_model 512, 8 heads, feed-forward 3200, dropout
0.1, latent 32, kl_weight 10, 4 encoder layers (also the CVAE encoder's depth), 7 decoder layers
(roboagent) or 1 (LeRobot, matching the original ACT, which used only its first decoder layer),
chunk 20 (roboagent) / 100 (LeRobot); a config file sets them in its [methods.mtact] table.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from methods.base import Guidance, Method, PolicySpec
from methods.common.vision import make_obs_encoder
from methods.mtact.options import MTACTOptions


def transformer_layer(o: MTACTOptions, decoder: bool = False) -> nn.Module:
    """A post-norm ReLU layer, as DETR / ACT (normalize_before = False)."""
    cls = nn.TransformerDecoderLayer if decoder else nn.TransformerEncoderLayer
    return cls(o.d_model, o.heads, o.dim_ff, o.dropout, activation="relu", batch_first=True)


def encoder(o: MTACTOptions, layers: int) -> nn.TransformerEncoder:
    return nn.TransformerEncoder(transformer_layer(o), layers, enable_nested_tensor=False)


def learned(*shape: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(*shape) * 0.02)


class FiLMObsMLP(nn.Module):
    """obs (B, D), text (B, Dt) → n observation-feature tokens (B, n, d), FiLM'd by the instruction.

    h_1 = ReLU((1 + gamma_1) * W_1 o + beta_1), h_2 = ReLU((1 + gamma_2) * W_2 h_1 + beta_2),
    tokens = W_3 h_2, with (gamma_l, beta_l) = Linear_l(text) (resnet_film's FiLM form).
    """

    def __init__(self, obs_dim: int, text_dim: int, d: int, n_tokens: int):
        super().__init__()
        self.n = n_tokens
        self.lin = nn.ModuleList([nn.Linear(obs_dim, d), nn.Linear(d, d)])
        self.film = nn.ModuleList([nn.Linear(text_dim, 2 * d) for _ in self.lin])
        for f in self.film:  # start as the identity modulation
            nn.init.zeros_(f.weight)
            nn.init.zeros_(f.bias)
        self.out = nn.Linear(d, n_tokens * d)

    def forward(self, obs: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        h = obs
        for lin, film in zip(self.lin, self.film):
            gamma, beta = film(text).chunk(2, dim=-1)  # (B, d) each
            h = torch.relu((1 + gamma) * lin(h) + beta)
        return self.out(h).view(obs.shape[0], self.n, -1)  # (B, n, d)


class FiLMTokens(nn.Module):
    """Image observations: the shared encoder's tokens (B, n, d), FiLM'd by the instruction,
    (1 + gamma) x + beta with (gamma, beta) = Linear(text), zero-initialised (the identity at start)."""

    def __init__(self, vision: nn.Module, text_dim: int, d: int):
        super().__init__()
        self.vision = vision
        self.film = nn.Linear(text_dim, 2 * d)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def forward(self, obs, text: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(text).chunk(2, dim=-1)  # (B, d) each
        return (1 + gamma[:, None]) * self.vision(obs) + beta[:, None]  # (B, n, d)


def state_of(obs):
    """The state vector of an observation batch: (B, D), or the dict's "state"."""
    return obs["state"] if isinstance(obs, dict) else obs


class MTACT(Method):
    name = "mtact"
    guidance = None
    uses_tokenizer = False
    Options = MTACTOptions

    def __init__(self, spec: PolicySpec, cfg, tokenizer=None):
        super().__init__(spec, cfg)
        o = self.opts = cfg.method_options(MTACTOptions)
        D, Dt, H, A, d = spec.obs_dim, spec.text_dim, spec.horizon, spec.action_dim, o.d_model
        self.use_state = spec.obs_mode != "image"  # the proprio tokens see the state unless images only
        # ---- CVAE encoder q(z | o, a): [CLS, proprio, a_1..a_H] ----
        self.vae_cls = learned(1, 1, d)
        self.vae_proprio = nn.Linear(D, d) if self.use_state else None
        self.vae_action = nn.Linear(A, d)
        self.vae_pos = learned(1, 1 + self.use_state + H, d)
        self.vae_encoder = encoder(o, o.vae_layers)
        self.latent = nn.Linear(d, 2 * o.latent_dim)  # → (mu, log sigma^2)
        # ---- decoder p(a | z, o, c): memory [z, proprio, obs features, language] + H queries ----
        self.z_token = nn.Linear(o.latent_dim, d)
        self.proprio = nn.Linear(D, d) if self.use_state else None
        vision = make_obs_encoder(spec, cfg, d, state_tokens=0)  # images: the shared encoder's tokens,
        if vision is None:  # FiLM'd by the instruction ((1 + gamma) x + beta, as resnet_film)
            self.obs_features = FiLMObsMLP(D, Dt, d, o.obs_tokens)
            n_obs = o.obs_tokens
        else:
            self.obs_features = FiLMTokens(vision, Dt, d)
            n_obs = vision.n_tokens
        self.text_token = nn.Linear(Dt, d)
        self.memory_pos = learned(1, 2 + self.use_state + n_obs, d)
        self.encoder = encoder(o, o.enc_layers)
        self.queries = learned(1, H, d)
        self.decoder = nn.TransformerDecoder(transformer_layer(o, decoder=True), o.dec_layers, norm=nn.LayerNorm(d))
        self.action_head = nn.Linear(d, A)

    def posterior(self, obs, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (B, D) or its dict, (B, H, A) → mu, logvar (B, z_dim) from the CVAE encoder's CLS output."""
        B = actions.shape[0]
        parts = [self.vae_cls.expand(B, -1, -1)]
        if self.use_state:
            parts.append(self.vae_proprio(state_of(obs))[:, None])
        x = torch.cat(parts + [self.vae_action(actions)], 1)
        h = self.vae_encoder(x + self.vae_pos)[:, 0]  # (B, d)
        return self.latent(h).chunk(2, dim=-1)

    def decode(self, z: torch.Tensor, obs, text: torch.Tensor) -> torch.Tensor:
        """z (B, z_dim), obs (B, D) or its dict, text (B, Dt) → a^ (B, H, A)."""
        B = z.shape[0]
        parts = [self.z_token(z)[:, None]]
        if self.use_state:
            parts.append(self.proprio(state_of(obs))[:, None])
        memory = torch.cat(parts + [self.obs_features(obs, text), self.text_token(text)[:, None]], dim=1)  # (B, 3 + n, d)
        memory = self.encoder(memory + self.memory_pos)
        h = self.decoder(self.queries.expand(B, -1, -1), memory)  # (B, H, d)
        return self.action_head(h)  # (B, H, A)

    # ---- training: L1 + kl_weight * KL ---------------------------------------------------------------
    def loss(self, batch):
        obs, text, a = batch["obs"], batch["text"], batch["actions"]
        mu, logvar = self.posterior(obs, a)
        z = mu + (0.5 * logvar).exp() * torch.randn_like(mu)
        l1 = (a - self.decode(z, obs, text)).abs().mean()
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
        loss = l1 + self.opts.kl_weight * kl
        return loss, {"l1": l1.detach(), "kl": kl.detach()}

    # ---- inference: z = prior mean ---------------------------------------------------------------------
    @torch.no_grad()
    def predict_chunk(self, obs, text, guidance: Guidance, generators):
        z = text.new_zeros(text.shape[0], self.opts.latent_dim)
        return self.decode(z, obs, text)  # (B, H, A), deterministic
