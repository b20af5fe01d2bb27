"""Image observations (methods/common/vision.py, harness/stages/data.py): the encoder, the image cache, the
augmentation, rendering, every method on images, and a tiny image policy that learns."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from harness.cli import main
from harness.protocol import store
from harness.protocol.config import resolve
from harness.protocol.registry import METHODS, make_suite
from harness.stages.evaluator import read_rows
from methods.base import Guidance
from methods.common.vision import ObsEncoder, ResNet18

ROOT = Path(__file__).resolve().parents[1]
IMG = ["obs.mode=image", "obs.image_size=32", "data.n_demos=12", "model.d_model=64", "model.layers=1", "model.heads=2",
       "tokenizer.codebook_size=32", "tokenizer.channels=32", "tokenizer.steps=20", "train.steps=6", "train.batch_size=16",
       "methods.vqbet.gpt_width=64", "methods.vqbet.vq_steps=2", "methods.mtact.d_model=64", "methods.mtact.dim_ff=128"]


def test_resnet18_has_timms_parameter_count_and_image_tokens_have_their_shapes():
    assert sum(p.numel() for p in ResNet18(classifier=True).parameters()) == 11_689_512
    x = {"state": torch.randn(2, 4), "images": torch.randint(0, 256, (2, 3, 64, 64, 3), dtype=torch.uint8)}
    enc = ObsEncoder(4, cameras=3, d=32, trunk="conv", tokens=4, state_tokens=2)
    assert enc(x).shape == (2, 3 * 4 + 2, 32) and enc.out_features == 14 * 32
    assert ResNet18()(torch.zeros(1, 3, 128, 128)).shape == (1, 512, 4, 4)
    with pytest.raises(ValueError, match="square"):
        ObsEncoder(4, 1, 32, tokens=3)



@pytest.mark.parametrize("trunk", ["conv", "resnet18"])
def test_every_convolution_runs_channels_last(trunk):
    """The frames arrive as uint8 HWC; their NCHW view is channels-last in memory, so every Conv2d gets
    and gives channels-last tensors (the layout cuDNN and oneDNN prefer; bench/memory_format.py). A
    ``.contiguous()`` in ObsEncoder.forward would silently turn that off: this guards it."""
    enc = ObsEncoder(4, cameras=2, d=32, trunk=trunk)
    seen = []
    for m in enc.trunk.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.register_forward_hook(lambda m, i, o: seen.append(
                (i[0].is_contiguous(memory_format=torch.channels_last), o.is_contiguous(memory_format=torch.channels_last))))
    enc({"state": torch.zeros(2, 4), "images": torch.randint(0, 256, (2, 2, 32, 32, 3), dtype=torch.uint8)})
    assert len(seen) == (4 if trunk == "conv" else 20) and all(i and o for i, o in seen), seen

def _cfg(*extra, method="vqactflow"):
    return resolve("cpu", suite="pointmass-goal", method=method, overrides=IMG + list(extra))


@pytest.fixture(scope="module")
def img_root(tmp_path_factory):
    return tmp_path_factory.mktemp("images")


@pytest.fixture(scope="module")
def data(img_root):
    from harness.stages.pipeline import build_data

    return build_data(_cfg(), img_root, progress=False)


def test_the_image_cache_round_trips_and_streams(data, img_root):
    import h5py

    (path,) = (img_root / "cache" / "demos").glob("*.h5")
    ds = data.train
    idx = torch.tensor([5, 0, 5, 17])
    b = ds.batch(idx)
    assert b["obs"]["images"].shape == (4, 1, 32, 32, 3) and b["obs"]["images"].dtype == torch.uint8
    with h5py.File(path) as f:  # byte-identical frames, read in any order with repeats
        want = f["top"][:][ds.frame[idx].numpy()]
        assert f["top"].chunks == (1, 32, 32, 3) and f["top"].compression == "lzf"
    assert np.array_equal(b["obs"]["images"][:, 0].numpy(), want)
    assert torch.equal(b["obs"]["state"], ds.obs[idx])


def test_a_truncated_image_cache_is_named_moved_aside_and_rebuilt(data, img_root, capsys, tmp_path):
    import shutil

    shutil.copytree(img_root / "cache", tmp_path / "cache")  # its own root: the fixture's store stays open
    img_root = tmp_path
    (path,) = (img_root / "cache" / "demos").glob("*.h5")
    good = store.file_record(path)["sha256"]
    path.write_bytes(path.read_bytes()[:1000])
    args = ["train", "--results", str(img_root), "--suite", "pointmass-goal", "--quiet"]
    for s in IMG + ["train.steps=2"]:
        args += ["--set", s]
    assert main(args + ["--no-rebuild"]) == 2
    assert f"image cache {path} is unreadable" in capsys.readouterr().err
    assert main(args) == 0
    assert f"image cache {path} is unreadable" in capsys.readouterr().err and (path.parent / (path.name + ".corrupt")).exists()
    assert store.file_record(path)["sha256"] == good  # rebuilt by replaying the demos: the same frames


def test_augmentation_is_the_same_for_every_method_of_a_seed_and_off_at_evaluation(img_root, data):
    from harness.stages.pipeline import build_data

    other = build_data(_cfg(method="discrete_policy"), img_root, progress=False)
    idx = torch.arange(8)
    a, b = data.make_batch(idx, step=3), other.make_batch(idx, step=3)
    assert torch.equal(a["obs"]["images"], b["obs"]["images"])  # same seed and step: same shifts
    plain = data.train.batch(idx)["obs"]["images"]
    assert not torch.equal(a["obs"]["images"], plain)  # shifted during training
    assert not torch.equal(data.make_batch(idx, step=4)["obs"]["images"], a["obs"]["images"])
    seed1 = build_data(_cfg("train.seed=1"), img_root, progress=False).make_batch(idx, step=3)
    assert not torch.equal(seed1["obs"]["images"], a["obs"]["images"])
    assert torch.equal(data.make_batch(idx)["obs"]["images"], plain)  # no step (not training): no shift


def test_rendering_is_real_fresh_after_reset_and_the_same_across_processes():
    suite = make_suite("pointmass-goal")
    env = suite.make_camera_env("top-left", ("top",), 32)
    obs, _ = env.reset(seed=1, options={"init_index": 0})
    first = obs["top"]
    assert first.shape == (32, 32, 3) and first.std() > 10  # not blank
    for _ in range(5):
        obs, *_ = env.step(np.array([-1.0, 1.0]))
    assert not np.array_equal(obs["top"], first)
    obs, _ = env.reset(seed=1, options={"init_index": 0})
    assert np.array_equal(obs["top"], first)  # not stale after reset
    pytest.importorskip("metaworld")
    code = ("import numpy as np, hashlib; from harness.protocol.registry import make_suite; s = make_suite('metaworld-goal');"
            "e = s.make_camera_env('faucet-open', ('corner2',), 48); o, _ = e.reset(seed=3, options={'init_index': 1});"
            "print(hashlib.sha256(o['corner2'].tobytes()).hexdigest(), float(o['corner2'].std()))")
    outs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
            for _ in range(2)]
    assert outs[0] == outs[1] and float(outs[0].split()[1]) > 10


@pytest.mark.parametrize("name", METHODS.names())
def test_every_method_trains_and_predicts_on_images(name, img_root):
    from harness.stages.pipeline import ensure_policy, load_policy

    cfg = _cfg("obs.mode=image+state", method=name)
    policy = load_policy(ensure_policy(cfg, img_root, progress=False))
    assert policy.method.spec.cameras == ("top",) and policy.method.spec.obs_mode == "image+state"
    env = make_suite("pointmass-goal").make_camera_env("top-right", ("top",), 32)
    obs, _ = env.reset(seed=0, options={"init_index": 0})
    one = {k: np.asarray(v)[None] for k, v in obs.items()}
    a = policy.act(one, ["top-right"], Guidance(euler_steps=3), [torch.Generator().manual_seed(0)])
    assert a.shape == (1, cfg.data.horizon, 2) and np.isfinite(a).all()


def test_bf16_autocast_trains_and_acts_on_images_and_is_in_the_keys(img_root):
    """The GPU path's mixed precision, exercised on the CPU (torch.autocast bf16 runs there too): training
    and acting under bf16 give finite results, the weights stay fp32, and bf16 is in the training key."""
    from harness.stages.pipeline import ensure_policy, load_policy, method_class

    cfg = _cfg("obs.mode=image+state", "train.autocast=\"bf16\"")
    policy = load_policy(ensure_policy(cfg, img_root, progress=False)).to("cpu", "bf16")
    assert all(p.dtype == torch.float32 for p in policy.method.parameters())
    cls = method_class(cfg)
    assert store.train_preimage(cfg, cls)["train"]["autocast"] == "bf16"
    assert "autocast" not in store.train_preimage(_cfg("obs.mode=image+state"), cls)["train"]
    env = make_suite("pointmass-goal").make_camera_env("top-right", ("top",), 32)
    obs, _ = env.reset(seed=0, options={"init_index": 0})
    one = {k: np.asarray(v)[None] for k, v in obs.items()}
    a = policy.act(one, ["top-right"], Guidance(cfg_weight=2.0, euler_steps=3), [torch.Generator().manual_seed(0)])
    assert a.shape == (1, cfg.data.horizon, 2) and np.isfinite(a).all()


def test_the_image_protocol_is_in_the_keys_and_the_fingerprint_only_when_used():
    from harness.stages.pipeline import method_class

    state, image = resolve("cpu", suite="pointmass-goal"), _cfg()
    cls = method_class(state)
    assert "obs" not in store.train_preimage(state, cls) and store.train_preimage(image, cls)["obs"]["mode"] == "image"
    dig = {"data": "d", "split": "s", "normalisation": "n", "text": "t"}
    assert "obs" not in store.fingerprint_fields(state, "1", dig, "i")
    assert store.fingerprint_fields(image, "1", dig, "i")["obs"]["encoder"] == "conv"
    assert store.fingerprint_fields(_cfg("obs.encoder=\"resnet18\""), "1", dig, "i") != store.fingerprint_fields(image, "1", dig, "i")


def test_a_tiny_image_policy_learns_pointmass_through_the_cli(tmp_path, tiny_run, results_root):
    """Images only (32 x 32 top view, no state): the instructed corner in at least 32 of 40 episodes
    (chance 25 %), so an image path that lost a fifth of its success fails. The random shift is 2 px, the
    cpu preset's 4 px at 64 px scaled to this frame: at 4 px on 32 px (an eighth of the frame, and the
    point's position IS the state) the same 500 steps gave 37/40 on an AMD machine and 21/40 on an Intel
    one (final loss 4.46); at 2 px, 40/40 (loss 1.65) and at 0 px 40/40 (Intel, 2026-12-17)."""
    import shutil

    from tests.conftest import TINY

    root = tmp_path / "root"
    shutil.copytree(results_root, root, ignore=shutil.ignore_patterns("runs"))  # demos, text, the tokenizer
    args = ["eval", "--results", str(root), "--suite", "pointmass-goal", "--quiet"]
    for s in TINY + ["obs.mode=image", "obs.image_size=32", "obs.aug_shift=2", "eval.workers=1"]:  # from images
        args += ["--set", s]
    assert main(args) == 0
    (ev,) = (root / "runs" / "pointmass-goal" / "vqactflow").glob("*/eval/*/episodes.csv")
    rows = read_rows(ev)
    rate = sum(int(r["success"]) for r in rows) / len(rows)
    assert len(rows) == 40 and rate >= 0.8, rate


def test_demo_frames_replay_the_demonstrators_own_actions_not_their_float32_record(tmp_path):
    """Regression (libero-goal's image setting, 2026-12-18): the demonstrators execute float64 actions and
    the demos store them as float32, so a replay of the recorded actions left a contact-rich simulator's
    trajectory at step 1 ("diverged at step 1") and no frames could be rendered. Here the dynamics see the
    rounding directly (x += 1e6 (a - float32(a))): replaying the recorded actions diverges, re-running
    the demonstrator reproduces every state bit for bit. A demonstrator that no longer gives the
    recorded actions is a one-line error, not frames of another trajectory."""
    from harness.stages.pipeline import ensure_images
    from suites.base import Episode
    from suites.pointmass import PointmassEnv, PointmassGoal

    class Sensitive(PointmassEnv):
        def step(self, action):
            a = np.asarray(action, np.float64)
            self.pos = self.pos + 1e6 * (a - a.astype(np.float32))
            return super().step(a)

    class Float64:
        def __init__(self, inner, shift):
            self.inner, self.shift = inner, shift

        def act(self):
            return self.inner.act().astype(np.float64) + self.shift  # not representable in float32

    class Rounding(PointmassGoal):
        name, shift = "pointmass-rounding", 1e-3 / 3

        def make_env(self, task_id):
            self.task(task_id)
            return Sensitive(task_id)

        def demonstrator(self, env, task_id, env_seed):
            return Float64(super().demonstrator(env, task_id, env_seed), self.shift)

        def generate_demos(self, n_per_task, seed, progress=True, noise=0.0):
            out = []
            for task in self.tasks[:2]:
                env_seed, k = self.demo_init(task.id, 0, seed)
                env = self.make_env(task.id)
                obs, _ = env.reset(seed=env_seed, options={"init_index": k})
                demo, O, A = self.demonstrator(env, task.id, env_seed), [], []
                for _ in range(12):  # as every suite's rollout: execute a, record float32(a)
                    a = demo.act()
                    O.append(obs)
                    A.append(a.astype(np.float32))
                    obs, *_ = env.step(a)
                out.append(Episode(task.id, np.stack(O), np.stack(A), True, start=(env_seed, k)))
            return out

    suite = Rounding()
    cfg = resolve("cpu", suite="pointmass-goal", overrides=["obs.mode=image", "obs.image_size=16", "data.n_demos=1"])
    episodes = suite.generate_demos(1, cfg.data.demo_seed)
    images, _ = ensure_images(cfg, tmp_path, suite, episodes, progress=False)
    assert images is not None
    env = suite.make_env(episodes[0].task_id)  # what the old replay did: the recorded actions
    env.reset(seed=episodes[0].start[0], options={"init_index": episodes[0].start[1]})
    assert not np.array_equal(env.step(episodes[0].actions[0])[0], episodes[0].obs[1])

    class Drifted(Rounding):
        shift = 2e-3  # another demonstrator version: other actions from the same starts

    with pytest.raises(store.ArtefactError, match="gave another action at step 0"):
        ensure_images(cfg, tmp_path / "drifted", Drifted(), episodes, progress=False)


def test_a_stopped_demo_render_resumes_where_it_stopped_and_gives_the_same_frames(tmp_path):
    """The image cache is one file written at the end (LIBERO's 500 demos take about 1.5 h here), so each
    rendered demo is also kept on its own (``<cache>.parts/<demo digest>.npz``): a render stopped after
    two demos re-renders only the others, the cache equals an uninterrupted build frame for frame, and
    the parts are removed once the cache is whole."""
    import h5py

    from harness.stages.pipeline import ensure_demos, ensure_images
    from suites.pointmass import PointmassGoal

    resets = []

    class Counting(PointmassGoal):
        stop_after = None

        def make_camera_env(self, task_id, cameras=(), image_size=64, vector="state"):
            env = super().make_camera_env(task_id, cameras, image_size, vector)
            inner_reset = env.reset

            def reset(**kw):
                if self.stop_after is not None and len(resets) >= self.stop_after:
                    raise KeyboardInterrupt  # the session ends mid-render
                resets.append(1)
                return inner_reset(**kw)

            env.reset = reset
            return env

    cfg = resolve("cpu", suite="pointmass-goal", overrides=["obs.mode=image", "obs.image_size=16", "data.n_demos=2"])
    _, episodes, _ = ensure_demos(cfg, tmp_path / "a", progress=False)
    stopped = Counting()
    stopped.stop_after = 2
    with pytest.raises(KeyboardInterrupt):
        ensure_images(cfg, tmp_path / "a", stopped, episodes, progress=False)
    (parts,) = (tmp_path / "a" / "cache" / "demos").glob("*.parts")
    assert len(list(parts.glob("*.npz"))) == 2 and not list(parts.parent.glob("*.h5"))
    resets.clear()
    ensure_images(cfg, tmp_path / "a", Counting(), episodes, progress=False)
    assert len(resets) == len(episodes) - 2  # only the demos not rendered before
    assert not parts.exists()
    resets.clear()
    ensure_images(cfg, tmp_path / "b", Counting(), episodes, progress=False)  # uninterrupted
    assert len(resets) == len(episodes)
    ((a,), (b,)) = [list((tmp_path / r / "cache" / "demos").glob("*.h5")) for r in ("a", "b")]
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert np.array_equal(fa["top"][:], fb["top"][:]) and fa["top"].shape[0] == sum(len(e.actions) for e in episodes)
