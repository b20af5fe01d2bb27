"""``[methods.vqbet]`` options (``--set methods.vqbet.<key>=<value>``); a light module (no torch), so
a config validates without building the model. The `cpu` defaults are small; the `paper` preset sets
LeRobot's reference sizes (harness/presets/paper.toml)."""
from __future__ import annotations

from dataclasses import dataclass

from harness.protocol.config import ConfigError
from harness.protocol.config import setting as _o


@dataclass(frozen=True)
class VQBeTOptions:
    """[methods.vqbet] in the TOML config (``--set methods.vqbet.<key>=<value>``)."""

    codebook_size: int = _o(16, "codes per residual-VQ layer C (reference vqvae_n_embed = 16)", ge=2)
    latent_dim: int = _o(64, "residual-VQ latent width (official 512, LeRobot 256)", ge=1)
    enc_hidden: int = _o(128, "hidden width of the MLP chunk encoder / decoder (reference 128)", ge=1)
    vq_steps: int = _o(1000, "optimiser steps of the residual-VQ stage, trained and frozen BEFORE the train.steps of the "
                       "GPT (LeRobot 20000)", ge=1)
    commitment: float = _o(5.0, "weight of the RVQ commitment loss in stage 1 (official 5)", ge=0.0)
    ema_decay: float = _o(0.8, "EMA decay of the RVQ codebooks (vector_quantize_pytorch / LeRobot 0.8)", gt=0.0, lt=1.0)
    kmeans_init: bool = _o(True, "initialise the RVQ codebooks by k-means on the first batch (LeRobot: off)")
    dead_code_ratio: float = _o(0.1, "replace codes with EMA cluster size < this fraction of the mean (LeRobot: off)", ge=0.0)
    gpt_layers: int = _o(2, "GPT blocks (official 6, LeRobot 8)", ge=1)
    gpt_width: int = _o(128, "GPT width n_embd (official 120, LeRobot 512); divisible by gpt_heads", ge=1)
    gpt_heads: int = _o(4, "GPT attention heads (official 6, LeRobot 8)", ge=1)
    dropout: float = _o(0.1, "dropout in the GPT (LeRobot 0.1)", ge=0.0, lt=1.0)
    head_hidden: int = _o(256, "hidden width of the code and offset MLP heads (reference 1024)", ge=1)
    focal_gamma: float = _o(2.0, "focal-loss gamma of the code heads (reference 2)", ge=0.0)
    primary_weight: float = _o(5.0, "weight of the primary (layer-1) code loss (reference 5)", ge=0.0)
    secondary_weight: float = _o(0.5, "weight of the secondary (layer-2) code loss (reference 0.5)", ge=0.0)
    offset_weight: float = _o(100.0, "weight of the L1 offset loss on [-1, 1] actions (official kitchen 100)", ge=0.0)
    temperature: float = _o(0.1, "softmax temperature of the code sampling at inference (LeRobot 0.1)", gt=0.0)

    def check(self, cfg) -> None:
        """Cross-field checks against the run config (one-line ConfigError)."""
        if self.gpt_width % self.gpt_heads:
            raise ConfigError(f"methods.vqbet.gpt_width={self.gpt_width} is not divisible by gpt_heads={self.gpt_heads}")
