"""The flow space of the methods that flow in codebook space (VQActFlow, Discrete Policy): the code
embeddings divided by one scalar s, the same in training and sampling (docs/protocol.md, "Latent scale").

Why: the flow starts from x_0 ~ N(0, I). The trained codebooks have an rms per dimension of about 0.16
(metaworld-goal, K = 128, d_e = 32), so on the OT path x_t = (1 - t) x_0 + t x_1 the code's signal
equals the noise only at t ~ 0.86 and for most t the network sees noise. Latent diffusion models rescale
their latents to unit variance for this reason; the paper does not say how codes are scaled.

- ``codebook_rms`` (the default): s = sqrt(mean(E^2)), the codebook's rms over all entries, so the
  scaled codebook E / s has unit rms per dimension. s is a pure function of the frozen codebook, so a
  saved policy recomputes exactly the same s.
- ``none``: s = 1, the behaviour before 2026-12-17.

A method uses the three maps below and nothing else: ``target`` (z_q → x_1 = z_q / s, the training
target), ``codebook`` (E / s, what posterior means are taken over) and ``nearest`` (the code nearest to
a flow-space point x, i.e. to x s in embedding space). A code's flow-space embedding maps back to the
same code exactly (tests/test_vqactflow_math.py).
"""
from __future__ import annotations

import torch

from methods.common.latent_options import LATENT_SCALES


class CodeLatent:
    """The flow space of one frozen tokenizer under one latent-scale mode."""

    def __init__(self, tokenizer, mode: str):
        if mode not in LATENT_SCALES:
            raise ValueError(f"latent_scale {mode!r} is not one of {', '.join(LATENT_SCALES)}")
        self.tokenizer, self.mode = tokenizer, mode

    def scale(self) -> torch.Tensor:
        """s (a 0-d tensor), recomputed from the frozen codebook at every call (cheap: K x d_e)."""
        E = self.tokenizer.codebook
        if self.mode == "none":
            return torch.ones((), dtype=E.dtype, device=E.device)
        s = E.pow(2).mean().sqrt()
        if not s > 0:
            raise ValueError("latent_scale=codebook_rms: the tokenizer's codebook is all zeros (an untrained "
                             "VQ-VAE: train it first, harness/stages/pipeline.py ensure_tokenizer)")
        return s

    def codebook(self) -> torch.Tensor:
        """(K, d_e) the code embeddings in flow space, E / s."""
        return self.tokenizer.codebook / self.scale()

    def target(self, zq: torch.Tensor) -> torch.Tensor:
        """(B, L, d_e) z_q → x_1 = z_q / s."""
        return zq / self.scale()

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, d_e) flow-space points → (B, L) indices of the nearest code of E / s in L2 (Eq. 1 in
        flow space: the same argmin as the nearest code of x s to E, without the round trip's rounding)."""
        d = torch.cdist(x.reshape(-1, x.shape[-1]), self.codebook())
        return d.argmin(-1).view(x.shape[:-1])
