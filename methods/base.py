"""The interface every method implements (DESIGN.md §3), and nothing more.

A method learns (``loss``) and predicts action chunks (``predict_chunk``). It never steps an env and
never queues actions: the harness's chunk executor does that the same way for every method. The
harness also owns normalisation (methods see normalised observations and actions), seeding, the
optimiser loop, checkpoints and evaluation.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn


@dataclass(frozen=True)
class Guidance:
    """Inference-time settings of one evaluation, shared by every method (none of them retrains anything).

    cfg_weight w: ``h~ = h_null + w (h_c - h_null)`` on the method's guided output (Eqs. 4 / 9); w = 1 is
    the plain conditional model. critic_lambda: lambda_max of Eq. 12 (0 = off). critic_step: "eq11"
    (Eq. 11 as written) or "unit" (the tangent gradient normalised per position). critic: a trained
    critic with ``.guide(p, t, obs, text, lambda_max, step) -> p~``, or None. temperature: tau of
    p = softmax(h~ / tau) for the methods guided on logits (not in the paper; 1 leaves Eq. 10 as written).
    """

    cfg_weight: float = 1.0  # w
    critic_lambda: float = 0.0  # lambda_max of Eq. 12
    euler_steps: int = 10  # N
    critic: Any = None
    critic_step: str = "eq11"
    temperature: float = 1.0  # tau: p = softmax(h~ / tau) (methods guided on logits); 1 = the paper's sampler


@dataclass(frozen=True)
class PolicySpec:
    """What a method is told about the data it will see."""

    obs_dim: int  # the state vector's size (always present: "image" mode still has it for the critic's data)
    action_dim: int
    horizon: int  # H
    text_dim: int
    task_ids: tuple[str, ...]
    obs_mode: str = "state"  # "state" | "image" | "image+state" (obs.mode)
    cameras: tuple[str, ...] = ()  # image observations: camera names, in the order of obs["images"]
    image_size: int = 0


@dataclass(frozen=True)
class Stage:
    """A training stage a method runs BEFORE its policy stage (VQ-BeT's residual VQ), as its own stage:
    the harness (``pipeline.train_stages``) trains ``module.loss(batch)`` through the shared trainer for
    ``steps`` optimiser steps on the policy's training batches, with its own warm-up and cosine schedule,
    stores it under ``<run>/stages/<name>/``, then calls ``module.freeze()`` (no gradients, no further
    updates of any kind). The policy stage then trains the rest of the method for exactly train.steps
    steps, as every other method's policy stage."""

    name: str  # folder name under <run>/stages/, e.g. "rvq"
    module: nn.Module  # a submodule of the method, with loss(batch) -> (loss, metrics) and freeze()
    steps: int


class GuidanceError(ValueError):
    pass


class Method(nn.Module):
    name: ClassVar[str]
    guidance: ClassVar[str | None] = None  # "logits" (VQActFlow), "velocity" (CFM, DP) or None
    supports_critic: ClassVar[bool] = False
    uses_tokenizer: ClassVar[bool] = False
    Options: ClassVar[type | None] = None  # dataclass of the method's own [methods.<name>] options
    # read by the registry for plugin methods (built-ins declare them in harness/protocol/registry.py):
    label: ClassVar[str] = ""  # display name in tables and figures
    critic_module: ClassVar[str | None] = None  # module with Critic, ContrastiveData, accuracy, NEGATIVES
    # bump when what a method learns from the same options changes (its training, its stages); in the
    # training key only when it is not "1", so methods never bumped keep their keys (harness/protocol/store.py)
    version: ClassVar[str] = "1"

    def __init__(self, spec: PolicySpec, cfg, tokenizer=None):
        super().__init__()
        self.spec = spec

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor | float]]:
        """Training loss on one batch: obs (B, D), text (B, Dt), actions (B, H, A), task, episode, t.
        Metrics: name -> a detached 0-d tensor (no ``.item()``: the trainer reads them on the host only when
        it logs, so a GPU step does not wait) or a float."""
        raise NotImplementedError

    def predict_chunk(self, obs: torch.Tensor, text: torch.Tensor, guidance: Guidance,
                      generators: list[torch.Generator]) -> torch.Tensor:
        """(B, D) normalised obs, (B, Dt) text → (B, H, A) normalised actions."""
        raise NotImplementedError

    def trace_chunk(self, obs: torch.Tensor, text: torch.Tensor, guidance: Guidance,
                    generators: list[torch.Generator]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``predict_chunk``'s actions (bit-identical) plus what the method can show of how it chose them,
        for recordings: {name: tensor with a leading batch dim}. Methods with an explicit preference over
        action codes return it per integration step (VQActFlow: ``probs`` (B, N, L, K), ...). The
        default shows nothing."""
        return self.predict_chunk(obs, text, guidance, generators), {}

    def stages(self) -> list[Stage]:
        """The stages trained before the policy stage, in order (``Stage``); most methods have none."""
        return []

    def reset(self) -> None:
        """Called at the start of every evaluation episode (stateless methods do nothing)."""

    @classmethod
    def check_guidance(cls, guidance: Guidance) -> None:
        """Reject guidance the method does not have, with the reason (before any work is done)."""
        if guidance.cfg_weight != 1.0 and cls.guidance is None:
            raise GuidanceError(
                f"method {cls.name!r} has no classifier-free guidance (the paper reports it without): "
                f"drop --cfg-weight or use w = 1"
            )
        if guidance.critic_lambda != 0.0 and not cls.supports_critic:
            raise GuidanceError(f"method {cls.name!r} has no critic guidance: drop --critic-lambda")
        if guidance.temperature != 1.0 and cls.guidance != "logits":
            raise GuidanceError(f"method {cls.name!r} samples no code logits, so eval.temperature does not apply: "
                                f"drop --set eval.temperature (or set it to 1)")
