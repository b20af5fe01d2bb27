import numpy as np
import pytest

from harness.stages.text import TextEncoderError, embed


def test_minilm_offline_normalised_and_cached(tmp_path, monkeypatch):
    texts = ["move to the top left corner", "open the faucet", "move to the top left corner"]
    v = embed(texts, "minilm", cache_dir=tmp_path)
    assert v.shape == (3, 384) and v.dtype == np.float32
    assert np.allclose(np.linalg.norm(v, axis=1), 1, atol=1e-5)
    assert np.array_equal(v[0], v[2]) and not np.allclose(v[0], v[1])
    # second call comes from the cache: the encoder is never loaded
    import harness.stages.text as text

    monkeypatch.setattr(text, "_encode_minilm", lambda _: (_ for _ in ()).throw(AssertionError("loaded")))
    assert np.array_equal(embed(texts, "minilm", cache_dir=tmp_path), v)


def test_clip_without_local_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(TextEncoderError, match="needs a local CLIP ViT-B/32 folder"):
        embed(["x"], "clip-b32", "", cache_dir=tmp_path)
    with pytest.raises(TextEncoderError, match="no such folder"):
        embed(["x"], "clip-b32", str(tmp_path / "nope"), cache_dir=tmp_path)
