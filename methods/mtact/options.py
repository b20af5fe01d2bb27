"""``[methods.mtact]`` options (``--set methods.mtact.<key>=<value>``); a light module (no torch). The
`cpu` defaults are small; the `paper` preset sets roboagent's MT-ACT sizes (harness/presets/paper.toml)."""
from __future__ import annotations

from dataclasses import dataclass

from harness.protocol.config import ConfigError
from harness.protocol.config import setting as _o


@dataclass(frozen=True)
class MTACTOptions:
    """[methods.mtact] in the TOML config (``--set methods.mtact.<key>=<value>``)."""

    latent_dim: int = _o(32, "CVAE latent size (reference 32)", ge=1)
    kl_weight: float = _o(10.0, "weight of the KL term (reference 10)", ge=0.0)
    d_model: int = _o(128, "transformer width (reference 512); divisible by heads", ge=1)
    heads: int = _o(4, "attention heads (reference 8)", ge=1)
    dim_ff: int = _o(512, "feed-forward width (reference 3200)", ge=1)
    vae_layers: int = _o(2, "CVAE encoder layers (reference 4)", ge=1)
    enc_layers: int = _o(2, "decoder-side transformer encoder layers (reference 4)", ge=1)
    dec_layers: int = _o(2, "transformer decoder layers (roboagent 7, LeRobot 1)", ge=1)
    obs_tokens: int = _o(2, "observation-feature tokens emitted by the FiLM'd observation MLP", ge=1)
    dropout: float = _o(0.1, "dropout in the transformers (reference 0.1)", ge=0.0, lt=1.0)

    def check(self, cfg) -> None:
        """Cross-field checks against the run config (one-line ConfigError)."""
        if self.d_model % self.heads:
            raise ConfigError(f"methods.mtact.d_model={self.d_model} is not divisible by heads={self.heads}")
