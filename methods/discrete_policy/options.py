"""``[methods.discrete_policy]`` options (``--set methods.discrete_policy.<key>=<value>``); a light
module (no torch)."""
from __future__ import annotations

from dataclasses import dataclass

from harness.protocol.config import setting as _o
from methods.common.latent_options import LATENT_SCALE_HELP, LATENT_SCALES


@dataclass(frozen=True)
class DiscretePolicyOptions:
    """[methods.discrete_policy] in the TOML config."""

    target: str = _o("endpoint", "what the DiT regresses in L2: endpoint = the codebook embedding x_1 = z_q "
                                 "(the paper's 'L2 regression toward codebook embeddings'; velocity (x^_1 - x) / (1 - t) "
                                 "at inference), velocity = the OT velocity x_1 - x_0 (protocol 1's default)",
                     ("endpoint", "velocity"))
    latent_scale: str = _o("none", LATENT_SCALE_HELP, LATENT_SCALES)
