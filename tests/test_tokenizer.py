"""VQ-VAE tokenizer (paper Sec. IV-A): shapes, frozen behaviour, reconstruction on pointmass."""
import torch

from harness.config import resolve
from harness.pipeline import build_data, ensure_tokenizer


def test_reconstruction_on_pointmass_below_threshold(results_root):
    """Pointmass chunks are smooth 2-D velocity profiles; 400 steps of a 32-code, 32-channel VQ-VAE must
    reconstruct held-out chunks with MSE below 0.05 in normalised units (actions span [-1, 1], so
    predicting the mean action gives ≈ 0.3: the threshold asks for a >6x reduction), use at least a
    quarter of the codebook, and give a shared artefact that a second call loads instead of retraining."""
    from tests.conftest import TINY

    cfg = resolve("cpu", suite="pointmass-goal", overrides=TINY)
    data = build_data(cfg, results_root, progress=False)
    tok, report = ensure_tokenizer(cfg, results_root, data, progress=False)
    baseline = ((data.val.actions - data.train.actions.mean((0, 1))) ** 2).mean().item()
    assert report["val"]["recon_mse"] < 0.05 < baseline
    assert report["train"]["codes_used"] >= cfg.tokenizer.codebook_size // 4
    assert report["train"]["perplexity"] > 4
    zq, idx = tok.codes(data.val.actions[:8])
    L = cfg.data.horizon // 2**cfg.tokenizer.stages
    assert zq.shape == (8, L, cfg.tokenizer.embed_dim) and idx.shape == (8, L)
    assert tok.decode(zq).shape == (8, cfg.data.horizon, 2)
    again, report2 = ensure_tokenizer(cfg, results_root, data, progress=False)
    assert report2 == report and torch.equal(again.codebook, tok.codebook)
