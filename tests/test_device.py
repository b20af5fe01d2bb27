"""Device placement, checked without a GPU: every method's training step and inference on PyTorch's
``meta`` device. A meta tensor has a device but no data, so any tensor a method makes on the CPU and
mixes with the model's (a missing ``device=``) raises, as it would on a GPU, and any host read of a
value (``.item()``, ``int(tensor)``: a GPU sync) raises too. The sampling noise is drawn on the CPU by
design (the episode's generator, so results do not depend on the device) and moved to the model's."""
from __future__ import annotations

import pytest
import torch

from harness.protocol.config import resolve
from harness.protocol.registry import METHODS
from harness.stages.tokenizer import VQVAE
from methods.base import Guidance, PolicySpec

SMALL = ["model.d_model=64", "model.layers=1", "model.heads=2", "tokenizer.codebook_size=32", "tokenizer.channels=32",
         "methods.vqbet.gpt_width=64", "methods.mtact.d_model=64", "methods.mtact.dim_ff=128"]
META = torch.device("meta")


def _method(name: str, mode: str):
    extra = [f'obs.mode="{mode}"', "obs.image_size=32"] if mode != "state" else []
    cfg = resolve("cpu", suite="pointmass-goal", method=name, overrides=SMALL + extra)
    spec = PolicySpec(4, 2, 16, 384, ("a", "b"), obs_mode=mode, cameras=("top",) if mode != "state" else (),
                      image_size=32 if mode != "state" else 0)
    cls = METHODS.load(name)
    torch.manual_seed(0)
    return cls(spec, cfg, VQVAE(2, 16, cfg.tokenizer) if cls.uses_tokenizer else None)


def _obs(mode: str, B: int, device):
    state = torch.randn(B, 4, device=device)
    if mode == "state":
        return state
    return {"state": state, "images": torch.zeros(B, 1, 32, 32, 3, dtype=torch.uint8, device=device)}


@pytest.mark.parametrize("mode", ["state", "image+state"])
@pytest.mark.parametrize("name", METHODS.names())
def test_training_step_and_inference_keep_every_tensor_on_the_models_device(name, mode):
    m = _method(name, mode).to(META)
    B = 3
    batch = {"obs": _obs(mode, B, META), "text": torch.randn(B, 384, device=META),
             "actions": torch.rand(B, 16, 2, device=META)}
    if name == "vqbet":
        # VQ-BeT's residual VQ (its own stage, k-means initialised on data) and its code sampling from
        # probabilities copied to the CPU (the episode's generator) do not work on data-less meta tensors,
        # so its heads are checked
        logits, offsets = m.heads(batch["obs"], batch["text"])
        assert logits.device == META and offsets.device == META
        return
    loss, metrics = m.loss(batch)
    assert loss.device == META and all(not isinstance(v, torch.Tensor) or v.device == META for v in metrics.values())
    loss.backward()
    assert all(p.grad is None or p.grad.device == META for p in m.parameters())
    m.eval()
    with torch.no_grad():
        a = m.predict_chunk(batch["obs"], batch["text"], Guidance(cfg_weight=2.0, euler_steps=2),
                            [torch.Generator().manual_seed(i) for i in range(B)])
    assert a.device == META and a.shape == (B, 16, 2)


def test_metrics_are_read_on_the_host_only_by_the_trainer():
    """No method's loss calls .item(): its metrics are 0-d tensors on the model's device (or floats)."""
    for name in METHODS.names():
        m = _method(name, "state")
        batch = {"obs": _obs("state", 4, "cpu"), "text": torch.randn(4, 384), "actions": torch.rand(4, 16, 2)}
        losses = []
        for stage in m.stages():  # the stages before the policy's (VQ-BeT's residual VQ), then frozen
            losses.append(stage.module.loss(batch))
            stage.module.freeze()
        losses.append(m.loss(batch))
        for _, metrics in losses:
            assert metrics and all(isinstance(v, float) or (isinstance(v, torch.Tensor) and v.dim() == 0 and not v.requires_grad)
                                   for v in metrics.values()), (name, metrics)
