"""Velocity-regression flow matching, shared by Discrete Policy and CFM (paper Eqs. 2-4).

Both baselines learn a velocity field v_theta(x_t, t, c) by L2 regression on the OT path and sample
by Euler integration with CFG applied to the velocity. They differ only in the space x lives in
(codebook embeddings z_q (B, L, d_e) for Discrete Policy, raw normalised action chunks (B, H, A) for
CFM) and in what happens to the end point, so that is all their policy files say; the loss and the
sampler are here, written once.

These are our own few lines on top of ``methods/common/flow.py`` rather than the ``flow_matching``
library (``CondOTProbPath`` + ``ODESolver``): that library is not installed here, it is licensed
CC BY-NC, and the harness must use one path / one Euler grid / one CFG convention for every method
(t = 0 noise, t = 1 data, t_i = i / N, ``null + w (cond - null)``).
"""
from __future__ import annotations

import torch
import torch.nn as nn

from methods.common.flow import Guidance, euler, guided_forward, ot_path


def velocity_loss(net: nn.Module, x1: torch.Tensor, ctx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 2 on the OT path (Eq. 3): E || v_theta(x_t, t, c) - (x_1 - x_0) ||^2.

    x1 (B, L, d) data, ctx (B, C, d_model) context (already with conditioning dropout applied).
    x_0 ~ N(0, I), t ~ U(0, 1) come from the global torch RNG (seeded by the trainer). The squared
    error is averaged over all elements (the usual MSE scale; the sum would only rescale the lr).
    """
    x0 = torch.randn_like(x1)
    t = torch.rand(x1.shape[0], device=x1.device)
    xt = ot_path(x0, x1, t)  # (B, L, d)
    v = net(xt, t, ctx)  # (B, L, d)
    loss = (v - (x1 - x0)).pow(2).mean()
    return loss, {"mse": loss.item()}


@torch.no_grad()
def sample_velocity(net: nn.Module, ctx: torch.Tensor, ctx_null: torch.Tensor | None, x0: torch.Tensor,
                    guidance: Guidance) -> torch.Tensor:
    """Integrate dx/dt = v~(x, t) from x0 (B, L, d) at t = 0 to t = 1 with ``guidance.euler_steps``
    Euler steps, v~ = v_null + w (v_c - v_null) (Eq. 4, one batched forward per step; only the
    conditional pass when w = 1 or ``ctx_null`` is None). Returns the end point x_1 (B, L, d)."""
    B, w = x0.shape[0], guidance.cfg_weight

    def velocity(x: torch.Tensor, t: float) -> torch.Tensor:
        return guided_forward(net, x, torch.full((B,), t, device=x.device), ctx, ctx_null, w)

    return euler(x0, velocity, guidance.euler_steps)
