"""MyPolicy: an example method plugin for the VQActFlow harness, in one file.

A deterministic behaviour-cloning MLP: (normalised observation, instruction embedding) → an action
chunk (B, H, A), trained with an L2 loss on the harness's chunks. It implements the method interface
of ``methods/base.py`` and nothing else: the harness trains it with its shared trainer, executes its
chunks with the shared executor and gives it the same matched protocol, keys and fingerprint as the
built-in methods. It has no guidance (``guidance = None``): ``--cfg-weight`` is refused for it.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from methods.base import Guidance, Method, PolicySpec


class MyPolicy(Method):
    """deterministic MLP chunk policy (behaviour cloning, L2)"""

    name = "my-policy"
    label = "My policy"
    guidance = None
    uses_tokenizer = False

    def __init__(self, spec: PolicySpec, cfg, tokenizer=None):
        super().__init__(spec, cfg)
        d = cfg.model.d_model
        self.net = nn.Sequential(nn.Linear(spec.obs_dim + spec.text_dim, d), nn.SiLU(), nn.Linear(d, d), nn.SiLU(),
                                 nn.Linear(d, spec.horizon * spec.action_dim))

    def _chunk(self, obs: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, text], -1)).view(-1, self.spec.horizon, self.spec.action_dim)  # (B, H, A)

    def loss(self, batch):
        err = (self._chunk(batch["obs"], batch["text"]) - batch["actions"]).pow(2).mean()
        return err, {"mse": err.item()}

    @torch.no_grad()
    def predict_chunk(self, obs, text, guidance: Guidance, generators):
        return self._chunk(obs, text)
