"""``[methods.vqactflow]`` options (``--set methods.vqactflow.<key>=<value>``); a light module (no torch)."""
from __future__ import annotations

from dataclasses import dataclass

from harness.protocol.config import setting as _o
from methods.common.latent_options import LATENT_SCALE_HELP, LATENT_SCALES


@dataclass(frozen=True)
class VQActFlowOptions:
    """[methods.vqactflow] in the TOML config."""

    latent_scale: str = _o("none", LATENT_SCALE_HELP, LATENT_SCALES)
