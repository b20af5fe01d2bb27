"""VQ-VAE tokenizer (paper Sec. IV-A): shapes, frozen behaviour, reconstruction on pointmass."""
import torch

from harness.protocol.config import resolve
from harness.stages.pipeline import build_data, ensure_tokenizer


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


def test_the_loss_scale_weights_each_dimension_by_its_spread_and_joins_the_key_only_when_used():
    """tokenizer.loss_scale = std: the reconstruction error of a dimension is divided by its standard
    deviation over the training chunks (weights normalised to mean 1), so a binary gripper dimension
    (std about 1) does not outweigh the motion (std 0.1–0.4: robosuite-bimanual's tokenizer decoded the
    arms' mean motion, docs/results.md). The weights are not saved; at none the keys are as before."""
    import torch

    from harness.protocol import store
    from harness.protocol.config import resolve
    from harness.stages.tokenizer import VQVAE

    torch.manual_seed(0)
    cfg = resolve("cpu", suite="pointmass-goal")
    tok = VQVAE(2, 16, cfg.tokenizer).eval()  # eval: the two forwards below see the same codebook
    a = torch.stack([torch.randn(500, 16) * 0.1, torch.randn(500, 16) * 1.0], -1)  # (N, H, A): spreads 0.1, 1
    tok.set_loss_scale(a, "std")
    w = tok.loss_weight
    assert torch.allclose(w.mean(), torch.tensor(1.0)) and 9.0 < float(w[0] / w[1]) < 11.0
    loss, metrics = tok.loss({"actions": a[:64]})
    err = (tok.decode(tok.vq(tok.encode(a[:64]))[0]) - a[:64]).abs()
    assert abs(float(metrics["recon_l1"]) - float(err.mean())) < 1e-4  # the logged error stays unweighted
    assert "loss_weight" not in tok.state_dict()
    tok.set_loss_scale(a, "none")
    assert torch.equal(tok.loss_weight, torch.ones(2))
    std = resolve("cpu", suite="pointmass-goal", overrides=['tokenizer.loss_scale="std"'])
    assert "loss_scale" not in store.tokenizer_preimage(cfg)["tokenizer"]
    assert store.key_of(store.tokenizer_preimage(std)) != store.key_of(store.tokenizer_preimage(cfg))
