"""The probability-simplex pieces of critic guidance (paper Eqs. 11-12), vectorised over (..., K).

- ``project_simplex(v)``: the exact Euclidean projection argmin_{w in Δ} ||w - v||_2 per position,
  by the sort-and-threshold algorithm (Held et al. 1974; Duchi et al. 2008, Fig. 1): sort u = v
  descending, rho = max{j : u_j - (sum_{i<=j} u_i - 1) / j > 0}, theta = (sum_{i<=rho} u_i - 1) / rho,
  w = max(v - theta, 0). O(K log K) per position.
- ``tangent(g)``: Pi_T[g] = g - mean_k(g), the component of g that keeps sum_k p_k fixed.
- ``entropy_weight(p, lambda_max)``: Eq. 12, lambda = lambda_max (1 - H(p) / log K) with
  H(p) = -sum_k p_k log p_k (0 log 0 = 0), evaluated on the last axis (one weight per position).
"""
from __future__ import annotations

import math

import torch


def project_simplex(v: torch.Tensor) -> torch.Tensor:
    """(..., K) → (..., K): Euclidean projection of every position onto {w >= 0, sum w = 1}."""
    K = v.shape[-1]
    u, _ = torch.sort(v, dim=-1, descending=True)  # (..., K)
    css = u.cumsum(-1) - 1.0  # (..., K): sum_{i<=j} u_i - 1
    j = torch.arange(1, K + 1, dtype=v.dtype, device=v.device)  # (K,)
    support = (u - css / j) > 0  # (..., K): true for j = 1..rho (a prefix; j = 1 always qualifies)
    rho = torch.where(support, j, torch.zeros_like(j)).amax(-1, keepdim=True).clamp(min=1).long()  # (..., 1)
    theta = css.gather(-1, rho - 1) / rho.to(v.dtype)  # (..., 1)
    return (v - theta).clamp(min=0)


def tangent(g: torch.Tensor) -> torch.Tensor:
    """(..., K) → (..., K): g - mean_k(g), so the update sums to zero at every position."""
    return g - g.mean(-1, keepdim=True)


def entropy_weight(p: torch.Tensor, lambda_max: float) -> torch.Tensor:
    """(..., K) probabilities → (..., 1) guidance weights, Eq. 12: 0 for uniform p, lambda_max for one-hot p."""
    K = p.shape[-1]
    H = torch.special.entr(p.clamp(min=0)).sum(-1, keepdim=True)  # (..., 1), entr(x) = -x log x, entr(0) = 0
    return lambda_max * (1 - H / math.log(K)).clamp(0.0, 1.0)
