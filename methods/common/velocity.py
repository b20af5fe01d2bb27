"""L2 flow matching, shared by Discrete Policy and CFM (paper Eqs. 2-4), in two parameterisations.

- velocity: the network regresses the OT velocity x_1 - x_0 (Eq. 2 on the path of Eq. 3) and the
  sampler integrates it (CFM; Discrete Policy with ``target = "velocity"``);
- endpoint: the network regresses the clean end point x_1 itself, ||x^_1 - x_1||^2, and the sampler
  integrates v = (x^_1 - x) / (1 - t) (Discrete Policy's default: "L2 regression toward codebook
  embeddings"). This is VQActFlow's sampler with its posterior mean mu = p @ E (Eqs. 7-8) replaced by
  the regressed x^_1, so the two methods differ only by L2 versus cross-entropy.

CFG is applied to the network output (Eq. 4): v~ = v_null + w (v_c - v_null), resp. x~_1 = x_null +
w (x_c - x_null); at fixed (x, t) the velocity is affine in x^_1, so the latter is CFG on the velocity too.
They differ only in the space x lives in (codebook embeddings z_q (B, L, d_e) for Discrete Policy, raw
normalised action chunks (B, H, A) for CFM) and in what happens to the end point, so that is all their
policy files say; the losses and samplers are here, written once.

These are our own few lines on top of ``methods/common/flow.py`` rather than the ``flow_matching``
library (``CondOTProbPath`` + ``ODESolver``): that library is not installed here, it is licensed
CC BY-NC, and the harness must use one path / one Euler grid / one CFG convention for every method
(t = 0 noise, t = 1 data, t_i = i / N, ``null + w (cond - null)``).
"""
from __future__ import annotations

import torch
import torch.nn as nn

from methods.base import Guidance
from methods.common.flow import euler, guided_forward, ot_path

TARGETS = ("endpoint", "velocity")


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
    return loss, {"mse": loss.detach()}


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


def endpoint_loss(net: nn.Module, x1: torch.Tensor, ctx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """E || f_theta(x_t, t, c) - x_1 ||^2 on the OT path, summed over the positions and features of a
    sample (as VQActFlow's cross-entropy is summed over positions) and averaged over the batch.

    x1 (B, L, d) data, ctx (B, C, d_model); x_0 ~ N(0, I), t ~ U(0, 1) from the global torch RNG."""
    x0 = torch.randn_like(x1)
    t = torch.rand(x1.shape[0], device=x1.device)
    xt = ot_path(x0, x1, t)  # (B, L, d)
    x1_hat = net(xt, t, ctx)  # (B, L, d)
    sq = (x1_hat - x1).pow(2)
    return sq.flatten(1).sum(1).mean(), {"sq_err": sq.detach().mean()}


@torch.no_grad()
def sample_endpoint(net: nn.Module, ctx: torch.Tensor, ctx_null: torch.Tensor | None, x0: torch.Tensor,
                    guidance: Guidance) -> torch.Tensor:
    """Integrate dx/dt = (x~_1(x, t) - x) / (1 - t) from x0 (B, L, d) at t = 0 to t = 1 with
    ``guidance.euler_steps`` Euler steps on t_i = i / N (1 - t >= 1 / N), x~_1 the CFG-combined
    end-point prediction (one batched forward per step). Returns x_1 (B, L, d)."""
    B, w = x0.shape[0], guidance.cfg_weight

    def velocity(x: torch.Tensor, t: float) -> torch.Tensor:
        x1_hat = guided_forward(net, x, torch.full((B,), t, device=x.device), ctx, ctx_null, w)
        return (x1_hat - x) / (1 - t)

    return euler(x0, velocity, guidance.euler_steps)


def fm_loss(target: str, net: nn.Module, x1: torch.Tensor, ctx: torch.Tensor):
    """The L2 loss of parameterisation ``target`` (one of TARGETS)."""
    return (endpoint_loss if target == "endpoint" else velocity_loss)(net, x1, ctx)


def fm_sample(target: str, net: nn.Module, ctx, ctx_null, x0, guidance: Guidance) -> torch.Tensor:
    """The sampler of parameterisation ``target`` (one of TARGETS)."""
    return (sample_endpoint if target == "endpoint" else sample_velocity)(net, ctx, ctx_null, x0, guidance)
