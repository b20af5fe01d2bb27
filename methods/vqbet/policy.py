"""VQ-BeT (Lee et al., ICML 2024): residual-VQ action codes predicted by a GPT, plus a continuous offset.

A Table I baseline. It has its OWN residual VQ-VAE, as in the public code (jayLEE0301/vq_bet_official
``vqvae/vqvae.py``, ``vq_behavior_transformer/bet.py``; LeRobot ``policies/vqbet``): the harness's shared
flat tokenizer is not used (``uses_tokenizer = False``). The residual VQ is its own stage (``stages()``,
``methods.base.Stage``), trained by the shared trainer before the policy stage, as VQActFlow's tokenizer
is: the GPT then trains for exactly train.steps steps under the shared warm-up and schedule, like every
other method's policy stage (a matched budget), and the total compute is vq_steps + train.steps.

Stage 1, ``vq_steps`` optimiser steps of ``ResidualVQVAE.loss`` (default 1000; official
``VqVae.vqvae_update``), its own warm-up and cosine schedule (harness/stages/pipeline.py ``train_stages``):
    e = Enc(a)  (B, d),  a = the chunk a_{t:t+H} flattened to (B, H*A)
    residual VQ with G = 2 layers of C codes: r_1 = e, k_g = argmin_k ||r_g - E_g[k]||, r_{g+1} = r_g - E_g[k_g],
    z_q = sum_g E_g[k_g];  codebooks E_g updated by EMA (vector_quantize_pytorch.ResidualVQ)
    loss = |a - Dec(z_q)|_1 + 5 * commitment
Stage 2, the policy stage (``VQBeT.loss``): Enc, RVQ and Dec are frozen (no gradients, no EMA updates,
always in eval mode) and give the target codes k (B, G). A causal GPT reads [language token, observation
token]; its output h at the observation token feeds
    the code head    → logits (B, G, C)          (layer 1 = "primary", layer 2 = "secondary" code)
    the offset head  → offsets (B, G, C, H*A)
    k~_g ~ Cat(softmax(logits_g))                          (sampled, as the reference does in training)
    a^ = Dec(sum_g E_g[k~_g]) (detached) + sum_g offsets[g, k~_g]
    loss = 5 * focal(logits_1, k_1) + 0.5 * focal(logits_2, k_2) + w_off * |a - a^|_1,  focal gamma = 2
Inference: the same a^ with k~_g ~ Cat(softmax(logits_g / T)), T = 0.1 (LeRobot ``bet_softmax_temperature``),
drawn by ``torch.multinomial`` from generators[b] for row b, so an episode's codes never depend on the
batch it shares. No CFG (``guidance = None``; ``Method.check_guidance`` rejects w != 1).

Deviations from the references, and why:
- Language. The public VQ-BeT has no language input. Its goal-conditioned mode (``GOAL_SPEC.concat``)
  prepends goal tokens to the observation tokens and reads the GPT outputs after them; here the frozen
  instruction embedding, projected to one token, takes the place of that goal token. The paper does
  not say how VQActFlow conditioned its VQ-BeT (it reports 24.1 % on LIBERO-90).
- Observation window 1: the harness gives a method the current observation only (reference: 5 or 10
  past observations). One chunk of H actions is predicted per call (reference: action windows 1-5,
  LeRobot 3 prediction tokens x 5 actions), executed by the shared chunk executor.
- Codebook upkeep: k-means initialisation and dead-code replacement are on (``kmeans_init``,
  ``dead_code_ratio``), as in the shared tokenizer and the authors' own vqflow VQ-VAE; with LeRobot's
  setting (both off) about half of the 2 x 16 codes stay unused on the small demo sets here and the
  chunk reconstruction error is ~1.5x larger (0.13 vs 0.09 L1 after 300 steps on pointmass-goal).
  ``--set methods.vqbet.kmeans_init=false --set methods.vqbet.dead_code_ratio=0`` restores it.
- Offset weight 100 (``offset_weight``): the official kitchen value. LeRobot uses 10000 on min-max
  [-1, 1] actions together with gradient clip 10 and lr 1e-4; with the shared trainer (clip 1.0,
  train.lr) an offset term of ~1-5 % of the action range then weighs about as much as the primary
  focal term, instead of drowning it. The official PushT value is 10.
- Optimiser: each stage gets the shared trainer's AdamW at train.lr / train.weight_decay with its own
  warm-up + cosine schedule (reference: separate VQ lr 1e-3 / wd 1e-4 and GPT lr 1e-4..5.5e-5). Before
  method version 2 both stages shared one schedule of train.steps: the RVQ took the first third and the
  GPT the remaining two thirds, starting past the warm-up (docs/protocol.md).
- Sizes. CPU defaults are small; the references use RVQ latent 512 (official) / 256 (LeRobot), encoder
  hidden 128, GPT 6 layers x 6 heads x 120 (official) or 8 x 8 x 512 with dropout 0.1 (LeRobot), heads'
  MLP hidden 1024, 20000 RVQ steps; a config file sets them in its [methods.vqbet] table.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from vector_quantize_pytorch import ResidualVQ

from methods.base import Guidance, Method, PolicySpec, Stage
from methods.common.vision import make_obs_encoder
from methods.vqbet.options import VQBeTOptions

G = 2  # residual VQ layers: the reference fixes two (primary and secondary code)


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (the reference's ``MLP`` / ``EncoderMLP``)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers += [nn.Linear(a, b)] + ([nn.ReLU()] if i < len(sizes) - 2 else [])
    return nn.Sequential(*layers)


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float) -> torch.Tensor:
    """Mean over rows of -(1 - p_k)^gamma log p_k, p = softmax(logits) (B, C), k = target (B,)."""
    logp = F.log_softmax(logits, dim=-1).gather(-1, target[:, None]).squeeze(-1)  # (B,)
    return (-((1 - logp.exp()) ** gamma) * logp).mean()


class ResidualVQVAE(nn.Module):
    """Stage 1: the MLP chunk encoder, the G-layer residual VQ (EMA codebooks) and the MLP decoder."""

    def __init__(self, horizon: int, action_dim: int, o: VQBeTOptions):
        super().__init__()
        self.horizon, self.action_dim = horizon, action_dim
        self.encoder = mlp([horizon * action_dim, o.enc_hidden, o.enc_hidden, o.latent_dim])
        self.rvq = ResidualVQ(dim=o.latent_dim, num_quantizers=G, codebook_size=o.codebook_size, decay=o.ema_decay,
                              kmeans_init=o.kmeans_init, dead_code_threshold_ratio=o.dead_code_ratio)
        self.decoder = mlp([o.latent_dim, o.enc_hidden, o.enc_hidden, horizon * action_dim])
        self.commitment = o.commitment
        self.frozen = False

    def loss(self, batch):
        a = batch["actions"]  # (B, H, A)
        z_q, _, commit = self.quantise(a)
        recon = (a - self.decode(z_q)).abs().mean()
        return recon + self.commitment * commit.sum(), {"vq_l1": recon.detach(), "vq_commit": commit.detach().sum()}

    def freeze(self) -> "ResidualVQVAE":
        self.frozen = True
        self.requires_grad_(False)
        return self.train(False)

    def train(self, mode: bool = True):
        # frozen: never again in training mode (no EMA update, no dead-code replacement), whatever the parent does
        return super().train(mode and not self.frozen)

    def quantise(self, actions: torch.Tensor):
        """(B, H, A) → z_q (B, d), codes (B, G), commitment (G,)."""
        e = self.encoder(actions.flatten(1))[:, None]  # (B, 1, d): one "position" per chunk
        z_q, codes, commit = self.rvq(e, freeze_codebook=self.frozen)
        return z_q[:, 0], codes[:, 0], commit

    def centroids(self, codes: torch.Tensor) -> torch.Tensor:
        """(B, G) codes → sum_g E_g[k_g] (B, d)."""
        E = self.rvq.codebooks  # (G, C, d)
        return sum(E[g][codes[:, g]] for g in range(G))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z).view(-1, self.horizon, self.action_dim)  # (B, H, A)


class VQBeT(Method):
    name = "vqbet"
    guidance = None
    uses_tokenizer = False
    Options = VQBeTOptions
    version = "2"  # 2: the residual VQ is its own stage of vq_steps before the GPT's train.steps (was: inside them)

    def __init__(self, spec: PolicySpec, cfg, tokenizer=None):
        super().__init__(spec, cfg)
        o = self.opts = cfg.method_options(VQBeTOptions)
        o.check(cfg)
        d = o.gpt_width
        self.vq = ResidualVQVAE(spec.horizon, spec.action_dim, o)  # stage 1
        # ---- stage 2: GPT over [language, observation token(s)] + code and offset heads ----
        self.text_token = nn.Linear(spec.text_dim, d)
        self.vision = make_obs_encoder(spec, cfg, d, state_tokens=1)  # None with state observations
        self.obs_token = nn.Linear(spec.obs_dim, d) if self.vision is None else None
        n_seq = 2 if self.vision is None else 1 + self.vision.n_tokens
        self.pos = nn.Parameter(torch.zeros(1, n_seq, d))
        nn.init.normal_(self.pos, std=0.02)
        block = nn.TransformerEncoderLayer(d, o.gpt_heads, 4 * d, o.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.gpt = nn.TransformerEncoder(block, o.gpt_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        self.register_buffer("causal", nn.Transformer.generate_square_subsequent_mask(n_seq), persistent=False)
        self.code_head = mlp([d, o.head_hidden, o.head_hidden, G * o.codebook_size])
        self.offset_head = mlp([d, o.head_hidden, o.head_hidden, G * o.codebook_size * spec.horizon * spec.action_dim])

    def stages(self) -> list[Stage]:
        return [Stage("rvq", self.vq, self.opts.vq_steps)]

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Also reads a method-version-1 ``model.pt`` (RVQ at the top level, with its step counter)."""
        if "vq_calls" in state_dict:
            top = ("encoder.", "rvq.", "decoder.")
            state_dict = {("vq." + k if k.startswith(top) else k): v for k, v in state_dict.items() if k != "vq_calls"}
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    # ---- the GPT and its heads -----------------------------------------------------------------------
    def heads(self, obs, text: torch.Tensor):
        """→ code logits (B, G, C), offsets (B, G, C, H*A) from the GPT output at the last observation token."""
        B, C = text.shape[0], self.opts.codebook_size
        if self.vision is None:
            x = torch.stack([self.text_token(text), self.obs_token(obs)], dim=1) + self.pos  # (B, 2, d)
        else:  # [language, image (and state) tokens of the shared encoder]
            x = torch.cat([self.text_token(text)[:, None], self.vision(obs)], dim=1) + self.pos  # (B, 1 + n, d)
        h = self.gpt(x, mask=self.causal, is_causal=True)[:, -1]  # (B, d)
        return self.code_head(h).view(B, G, C), self.offset_head(h).view(B, G, C, -1)

    def chunk(self, codes: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """a^ = Dec(sum_g E_g[k_g]) + sum_g offsets[g, k_g]: (B, G) codes, (B, G, C, H*A) → (B, H, A)."""
        B = codes.shape[0]
        with torch.no_grad():
            decoded = self.vq.decode(self.vq.centroids(codes))  # the frozen decoder's part carries no gradient
        rows, layers = torch.arange(B, device=codes.device)[:, None], torch.arange(G, device=codes.device)[None]
        off = offsets[rows, layers, codes].sum(1)  # (B, H*A)
        return decoded + off.view_as(decoded)

    # ---- training ----------------------------------------------------------------------------------
    def loss(self, batch):
        """The policy stage's loss; the residual VQ must be trained and frozen first (``stages()``)."""
        if not self.vq.frozen:
            raise RuntimeError("VQ-BeT's residual VQ is not trained: run its stage first (harness/stages/pipeline.py "
                               "train_stages), then the policy stage")
        a = batch["actions"]  # (B, H, A)
        o = self.opts
        with torch.no_grad():
            _, k, _ = self.vq.quantise(a)  # target codes (B, G) from the frozen RVQ
        logits, offsets = self.heads(batch["obs"], batch["text"])
        with torch.no_grad():
            k_sampled = torch.multinomial(logits.softmax(-1).flatten(0, 1), 1).view(-1, G)  # (B, G)
        offset_l1 = (a - self.chunk(k_sampled, offsets)).abs().mean()
        primary = focal_loss(logits[:, 0], k[:, 0], o.focal_gamma)
        secondary = focal_loss(logits[:, 1], k[:, 1], o.focal_gamma)
        loss = o.primary_weight * primary + o.secondary_weight * secondary + o.offset_weight * offset_l1
        acc = (logits.argmax(-1) == k).float().mean(0)
        return loss, {"focal_primary": primary.detach(), "focal_secondary": secondary.detach(),
                      "offset_l1": offset_l1.detach(), "acc_primary": acc[0], "acc_secondary": acc[1]}

    # ---- inference ---------------------------------------------------------------------------------
    @torch.no_grad()
    def predict_chunk(self, obs, text, guidance: Guidance, generators):
        logits, offsets = self.heads(obs, text)  # (B, G, C), (B, G, C, H*A)
        probs = (logits / self.opts.temperature).softmax(-1)
        # row b: one code per RVQ layer (the G rows of probs[b]) from the episode's own generator
        # on the CPU, with the episode's CPU generator, wherever the model runs
        codes = torch.stack([torch.multinomial(probs[b].float().cpu(), 1, generator=g)[:, 0]
                             for b, g in enumerate(generators)]).to(probs.device)
        return self.chunk(codes, offsets)  # (B, H, A)
