"""Flow-matching pieces shared by VQActFlow, Discrete Policy and CFM (DESIGN.md §4).

Time convention: t = 0 is Gaussian noise, t = 1 is data. The OT path (Eq. 3) is
``x_t = (1 - t) x_0 + t x_1`` with velocity ``x_1 - x_0``. Integration uses Euler steps on the uniform
grid t_i = i / N, i = 0..N-1, so 1 / (1 - t) is never evaluated at t = 1.

CFG (Eqs. 4 and 9): ``h~ = h_null + w (h_c - h_null)``; w = 1 is plain conditional sampling. (The
``flow_matching`` library's examples write ``(1 + s) cond - s uncond``: s = w - 1.)
"""
from __future__ import annotations

from typing import Callable

import torch


def ot_path(x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Eq. 3: x_t = (1 - t) x0 + t x1 with t (B,) broadcast over the trailing dims."""
    tt = t.view(-1, *([1] * (x0.dim() - 1)))
    return (1 - tt) * x0 + tt * x1


def time_grid(n_steps: int) -> list[float]:
    """t_i = i / N, i = 0..N-1 (the left ends of the Euler steps)."""
    return [i / n_steps for i in range(n_steps)]


def cfg_combine(cond: torch.Tensor, null: torch.Tensor, w: float) -> torch.Tensor:
    """Eqs. 4 / 9: null + w (cond - null). At w = 1 it returns ``cond`` itself (exactly)."""
    if w == 1.0:
        return cond
    return null + w * (cond - null)


def guided_forward(net: Callable, x: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor,
                   ctx_null: torch.Tensor | None, w: float) -> torch.Tensor:
    """One network evaluation with CFG: the conditional and null passes run as ONE batched forward.

    ``net(x, t, ctx)`` → prediction (logits or velocity). With w = 1 (or no null context) only the
    conditional pass runs.
    """
    return guided_parts(net, x, t, ctx, ctx_null, w)[0]


def guided_parts(net: Callable, x: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor,
                 ctx_null: torch.Tensor | None, w: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``guided_forward``'s (guided, conditional) outputs, from the same single batched forward (the
    conditional output is what w = 1 would use: recordings show what CFG changed)."""
    if w == 1.0 or ctx_null is None:
        out = net(x, t, ctx)
        return out, out
    out = net(torch.cat([x, x]), torch.cat([t, t]), torch.cat([ctx, ctx_null]))
    cond, null = out.chunk(2)
    return cfg_combine(cond, null, w), cond


def euler(x0: torch.Tensor, velocity: Callable[[torch.Tensor, float], torch.Tensor], n_steps: int) -> torch.Tensor:
    """Integrate dx/dt = velocity(x, t) from t = 0 to 1 with N uniform Euler steps."""
    x, dt = x0, 1.0 / n_steps
    for t in time_grid(n_steps):
        x = x + dt * velocity(x, t)
    return x


def randn_rows(generators: list[torch.Generator] | None, shape: tuple[int, ...], device=None) -> torch.Tensor:
    """(B, *shape) standard normal noise, row b drawn from ``generators[b]``.

    Each evaluation episode owns one generator, so its noise never depends on which other episodes
    share the batch (results are independent of batch size and worker count)."""
    if generators is None:
        raise ValueError("randn_rows needs one torch.Generator per row")
    return torch.stack([torch.randn(shape, generator=g) for g in generators]).to(device)


def rand_rows(generators: list[torch.Generator], shape: tuple[int, ...]) -> torch.Tensor:
    """(B, *shape) uniform [0, 1) noise, row b drawn from ``generators[b]``."""
    return torch.stack([torch.rand(shape, generator=g) for g in generators])
