"""Recorded LIBERO demos with images and proprioception (docs/suites-libero.md, "Recorded demonstrations"):
files written in both published layouts from real rollouts of the live env (``suites/libero_fixtures.py``)
come back with exactly the fields, resolution and orientation the live env observes; frames missing from a
file are rendered from its MuJoCo states; `harness sweep cfg` trains and evaluates on them end to end; the
training arrays equal those of the same episodes collected live; bad files are one line.

Everything here needs LIBERO (skipped cleanly without it). Two camera envs (the first two libero-goal
tasks, 32 px) are built once for the module and stand in for every env the harness asks for, so the run
builds no other env; evaluation episodes are cut to a few steps (``max_steps``) to keep the run short."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

h5py = pytest.importorskip("h5py")
pytest.importorskip("pyarrow")
pytest.importorskip("libero")
pytest.importorskip("robosuite")
pytest.importorskip("imageio")

from harness.cli import main  # noqa: E402
from harness.protocol.config import resolve  # noqa: E402
from suites.base import DemoFileError, Episode  # noqa: E402
from suites.libero import LiberoGoal, LiberoSuite  # noqa: E402
from suites.libero_data import Reconstructor, RecordedFrames, load_demos  # noqa: E402
from suites.libero_fixtures import record_live_demos, write_lerobot, write_libero_hdf5  # noqa: E402

GOAL = LiberoGoal()
TASKS = GOAL.task_ids[:2]  # open the middle drawer (also the suite's first task: its fingerprint frame), bowl on stove
CAMS = ("agentview", "wrist")
SIZE = 32
STEPS = 8


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """Two camera envs, two scripted demos of each task recorded live, and the files written from them."""
    envs = {t: GOAL.make_env(t, cameras=CAMS, image_size=SIZE) for t in TASKS}
    demos = record_live_demos(GOAL, TASKS, n_per_task=2, steps=STEPS, envs=envs, size=SIZE)
    root = tmp_path_factory.mktemp("recorded")
    files = {"hdf5": root / "hdf5", "lerobot": root / "lerobot", "video": root / "video"}
    write_libero_hdf5(files["hdf5"], GOAL, demos)
    write_lerobot(files["lerobot"], GOAL, demos)
    write_lerobot(files["video"], GOAL, demos, video=True)
    return {"envs": envs, "demos": demos, "files": files, "root": root}


class _View:
    """One of the module's envs as the harness asked for it (cameras, size, observation vector): the
    settings are put on the shared env before each reset, step and render, so views never mix."""

    def __init__(self, env, cameras, size, vector):
        self.env, self.cameras, self.image_size, self.vector = env, tuple(cameras), int(size), vector

    def __getattr__(self, name):
        return getattr(self.env, name)

    def _apply(self):
        self.env.cameras, self.env.image_size, self.env.vector = self.cameras, self.image_size, self.vector
        return self.env

    def reset(self, **kw):
        return self._apply().reset(**kw)

    def step(self, action):
        return self._apply().step(action)

    def render(self, camera="agentview"):
        return self._apply().render(camera)

    def render_digest(self):
        return self._apply().render_digest()


@pytest.fixture()
def harness_envs(live, monkeypatch):
    """Every env the harness makes is a view of one of the module's two, so no test builds another."""
    def make_env(self, task_id, cameras=(), image_size=SIZE, vector="state"):
        return _View(live["envs"][task_id], cameras, image_size, vector)

    monkeypatch.setattr(LiberoSuite, "make_env", make_env)
    yield live
    for env in live["envs"].values():
        env.cameras, env.image_size, env.vector = CAMS, SIZE, "state"


def _reconstructor(live) -> Reconstructor:
    rc = Reconstructor(GOAL)
    for t, env in live["envs"].items():
        rc.envs[t] = rc.envs[(t, CAMS, SIZE)] = env
    return rc


# ---- the files hold what the live env observed ----------------------------------------------------------
@pytest.mark.parametrize("layout", ["hdf5", "lerobot"])
def test_files_hold_the_live_fields_and_orientation(live, layout):
    """Read back, every demo's proprioception, actions and frames are the live env's, pixel for pixel (the
    frames are upright as the live env renders them). In the files they are stored as each format does:
    HDF5 the raw OpenGL buffer (upside down: rows reversed), LeRobot that buffer turned 180 degrees."""
    src = live["files"][layout]
    eps = load_demos(src, GOAL, per_task=5, layout=layout, vector="proprio")
    demos = live["demos"]
    assert [e.task_id for e in eps] == [d.task_id for d in demos]
    frames = RecordedFrames(src, layout, GOAL, CAMS, SIZE)
    try:
        for e, d in zip(eps, demos):
            assert e.obs.shape == (len(d.actions), 8)
            np.testing.assert_array_equal(e.obs, d.proprio)  # ee_pos, ee_ori (axis-angle), gripper_states
            np.testing.assert_array_equal(e.actions, d.actions.astype(np.float32))
            got = frames(e)
            for c in CAMS:
                assert got[c].shape == (len(d.actions), SIZE, SIZE, 3)
                np.testing.assert_array_equal(got[c], d.frames[c])
        assert frames.rendered == 0  # all frames came from the files
    finally:
        frames.close()
    d = demos[0]
    live_frame = d.frames["agentview"][0]
    assert not np.array_equal(live_frame, live_frame[::-1]) and not np.array_equal(live_frame, live_frame[:, ::-1])
    if layout == "hdf5":
        with h5py.File(src / f"{d.task_id}_demo.hdf5") as f:
            stored = f["data/demo_0/obs/agentview_rgb"][0]
            np.testing.assert_array_equal(f["data/demo_0/obs/ee_ori"][()], d.proprio[:, 3:6].astype(np.float64))
        np.testing.assert_array_equal(stored, live_frame[::-1])  # upside down
    else:
        import imageio.v3 as iio
        import pyarrow.parquet as pq

        t = pq.read_table(src / "data" / "chunk-000" / "episode_000000.parquet").to_pydict()
        stored = iio.imread(t["observation.images.image"][0]["bytes"])
        np.testing.assert_array_equal(stored, live_frame[:, ::-1])  # the raw buffer turned 180 degrees
        assert len(t["observation.state"][0]) == 8


@pytest.mark.parametrize("v3", [False, True], ids=["v2", "v3"])
def test_video_columns_decode_to_the_frames(live, v3, tmp_path):
    """A LeRobot folder whose cameras are mp4 videos decodes (imageio-ffmpeg) to the live frames within
    the codec's loss: x264 at quality 10 on 32 px frames leaves a mean absolute error of a few levels
    (measured 1-3 of 255) and a few tens at sharp edges; the orientation is right (a flipped frame is
    off by far more). v2: one mp4 per episode; v3: one per camera, each episode from its from_timestamp
    (a wrong offset would give another episode's frames)."""
    src = write_lerobot(tmp_path / "v3", GOAL, live["demos"], video=True, v3=True) if v3 else live["files"]["video"]
    eps = load_demos(src, GOAL, per_task=5, vector="proprio")
    frames = RecordedFrames(src, "lerobot", GOAL, CAMS, SIZE)
    try:
        for e, d in zip(eps, live["demos"]):
            got = frames(e)
            for c in CAMS:
                err = np.abs(got[c].astype(int) - d.frames[c]).mean()
                flipped = np.abs(got[c].astype(int) - d.frames[c][:, ::-1]).mean()
                assert err < 6 and flipped > 2 * err, (c, err, flipped)
    finally:
        frames.close()


# ---- frames rendered from MuJoCo states ------------------------------------------------------------------
def test_frames_are_rendered_from_states_where_files_hold_none(live, tmp_path):
    """A file with MuJoCo states but no frames: the cameras are rendered from the states at the configured
    size. Rendered in the env that recorded it (same fixture poses), a demo's frames equal the live ones
    pixel for pixel; with the fixture poses taken from the file's model_file (MJCF text, positions printed
    to ~1e-6 m) a few edge pixels differ (measured 24-54 of 1024 per 32 px frame): at most 8 % here.
    A file with neither frames at that size nor states is a one-line error naming the size to set."""
    rc = _reconstructor(live)
    env = live["envs"][TASKS[1]]
    (fresh,) = record_live_demos(GOAL, TASKS[1:], n_per_task=1, steps=4, envs=live["envs"], size=SIZE, seed=5)
    for d in (fresh,):
        d.model_xml = ""  # no model file: the env's own fixtures, which are this rollout's (no reset since)
    write_libero_hdf5(tmp_path / "bare", GOAL, [fresh], frames=False, proprio=False)
    with h5py.File(tmp_path / "bare" / f"{TASKS[1]}_demo.hdf5", "a") as f:
        del f["data/demo_0"].attrs["model_file"]
    (ep,) = load_demos(tmp_path / "bare", GOAL, vector="proprio")  # proprioception rebuilt from the states too
    np.testing.assert_array_equal(ep.obs, fresh.proprio)
    frames = RecordedFrames(tmp_path / "bare", "hdf5", GOAL, CAMS, SIZE, reconstructor=rc)
    got = frames(ep)
    frames.close()
    assert frames.rendered == 1 and env.cameras == CAMS
    for c in CAMS:
        np.testing.assert_array_equal(got[c], fresh.frames[c])
    # every fixture demo, fixtures from the model file
    write_libero_hdf5(tmp_path / "noframes", GOAL, live["demos"], frames=False)
    eps = load_demos(tmp_path / "noframes", GOAL, vector="proprio")
    frames = RecordedFrames(tmp_path / "noframes", "hdf5", GOAL, CAMS, SIZE, reconstructor=rc)
    for e, d in zip(eps, live["demos"]):
        got = frames(e)
        for c in CAMS:
            differ = (got[c] != d.frames[c]).any(-1).mean()
            assert differ <= 0.08, (c, differ)
    frames.close()
    assert frames.rendered == len(eps)
    # LeRobot frames at another size and no states: nothing to render from
    frames = RecordedFrames(live["files"]["lerobot"], "lerobot", GOAL, CAMS, 64)
    with pytest.raises(DemoFileError, match=r"agentview at 32x32.*no MuJoCo states.*set obs.image_size=32") as exc:
        frames(load_demos(live["files"]["lerobot"], GOAL, vector="proprio")[0])
    frames.close()
    assert "\n" not in str(exc.value) and "episode_000000.parquet" in str(exc.value)


# ---- through the CLI ------------------------------------------------------------------------------------
def _args(root, demos, *extra):
    sets = [f"data.demos={demos}", "obs.mode=image+proprio", f"obs.image_size={SIZE}", "obs.aug_shift=0",
            "obs.tokens=1", "data.n_demos=2", "data.val_every=0", "model.d_model=32", "model.layers=1",
            "model.heads=2", "tokenizer.codebook_size=16", "tokenizer.channels=16", "tokenizer.steps=2",
            "train.steps=2", "train.batch_size=8", "train.warmup=0", "eval.episodes=1", "eval.workers=1", *extra]
    return ["--results", str(root), "--suite", "libero-goal", "--quiet", *[a for s in sets for a in ("--set", s)]]


@pytest.mark.parametrize("layout", ["hdf5", "lerobot"])
def test_sweep_cfg_runs_end_to_end_on_recorded_files(harness_envs, layout, tmp_path, monkeypatch, capsys):
    """`harness sweep cfg --suite libero-goal --set data.demos=<files> --set obs.mode=image+proprio` trains
    a tiny image+proprio policy on the files and evaluates it on exactly the tasks they cover, with the
    live env giving the same fields (8-d proprioception and both cameras at the files' size)."""
    monkeypatch.setattr(LiberoGoal, "max_steps", 3)  # episodes of 3 steps: a smoke run
    root = tmp_path / "results"
    assert main(["sweep", "cfg", "--methods", "vqactflow", "--weights", "1", *_args(root, harness_envs["files"][layout])]) == 0
    capsys.readouterr()
    rows = [r for p in root.glob("runs/libero-goal/vqactflow/*/eval/*/episodes.csv") for r in _csv(p)]
    assert sorted(r["task"] for r in rows) == sorted(TASKS)  # the covered tasks only, one episode each
    (run,) = root.glob("runs/libero-goal/vqactflow/*")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["demo_tasks"] == list(TASKS)
    (ev,) = run.glob("eval/*/eval.json")
    fields = json.loads(ev.read_text())["fingerprint_fields"]
    assert fields["eval_tasks"] == list(TASKS) and fields["obs"]["mode"] == "image+proprio"
    import torch

    spec = torch.load(run / "model.pt", weights_only=True)["spec"]
    assert spec["obs_dim"] == 8 and spec["obs_mode"] == "image+state" and tuple(spec["cameras"]) == CAMS


def _csv(path):
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))


def test_training_arrays_equal_those_of_the_live_episodes(harness_envs, tmp_path):
    """The pipeline's training arrays from the files (HDF5 and LeRobot) equal, element for element, the
    arrays built from the same episodes as the live env observed them (its proprio vectors, its frames)."""
    import torch

    from harness.stages.data import (
        ChunkDataset,
        ImageStore,
        Normalizer,
        split_episodes,
        write_images,
    )
    from harness.stages.pipeline import build_data

    demos = harness_envs["demos"]
    live_eps = [Episode(d.task_id, d.proprio, d.actions.astype(np.float32)) for d in demos]
    at = 0
    for e in live_eps:
        e.frame0, at = at, at + len(e.actions)
    by_id = {id(e): d for e, d in zip(live_eps, demos)}
    write_images(tmp_path / "live.h5", live_eps, lambda e: by_id[id(e)].frames, CAMS, SIZE)
    train, _ = split_episodes(live_eps, 10)
    norm = Normalizer.fit(train)
    for layout in ("hdf5", "lerobot"):
        cfg = resolve("cpu", suite="libero-goal", overrides=[
            f"data.demos={harness_envs['files'][layout]}", "obs.mode=image+proprio", f"obs.image_size={SIZE}",
            "data.n_demos=2", "data.val_every=10"])
        want = ChunkDataset(train, GOAL.task_ids, cfg.data.horizon, norm, ImageStore(tmp_path / "live.h5", CAMS, SIZE))
        idx = torch.arange(len(want))
        data = build_data(cfg, tmp_path / f"results-{layout}", progress=False)
        got = data.train
        assert len(got) == len(want) and data.spec.obs_dim == 8
        for name in ("obs", "task", "actions", "episode", "t"):
            assert torch.equal(getattr(got, name), getattr(want, name)), (layout, name)
        assert torch.equal(got.obs_at(idx)["images"], want.obs_at(idx)["images"]), layout
    # the same files under another folder: the demo cache (content-addressed) is reused with the first
    # folder's sources, and the frames are still found in the files read now
    import shutil

    moved = shutil.copytree(harness_envs["files"]["hdf5"], tmp_path / "elsewhere")
    root = tmp_path / "results-moved"
    build_data(resolve("cpu", suite="libero-goal", overrides=[f"data.demos={harness_envs['files']['hdf5']}",
                                                             "obs.mode=proprio", "data.n_demos=2"]), root, progress=False)
    cfg = resolve("cpu", suite="libero-goal", overrides=[f"data.demos={moved}", "obs.mode=image+proprio",
                                                        f"obs.image_size={SIZE}", "data.n_demos=2"])
    data = build_data(cfg, root, progress=False)
    assert torch.equal(data.train.obs_at(idx)["images"], want.obs_at(idx)["images"])


# ---- bad files are one line ------------------------------------------------------------------------------
def test_malformed_frames_are_one_line_errors(live, tmp_path):
    """Frames of the wrong length or type, undecodable image bytes, a missing video file: each a
    DemoFileError naming the file and the problem."""
    import shutil

    demos = live["demos"][:1]
    bad = write_libero_hdf5(tmp_path / "short", GOAL, demos)[0]
    with h5py.File(bad, "a") as f:
        del f["data/demo_0/obs/agentview_rgb"]
        f["data/demo_0/obs/agentview_rgb"] = np.zeros((3, SIZE, SIZE, 3), np.uint8)
    with pytest.raises(DemoFileError, match=r"agentview_rgb frames have shape \(3, 32, 32, 3\), expected \(8, H, W, 3\)"):
        load_demos(bad, GOAL, vector="proprio")
    f2 = write_libero_hdf5(tmp_path / "float", GOAL, demos)[0]
    with h5py.File(f2, "a") as f:
        del f["data/demo_0/obs/agentview_rgb"]
        f["data/demo_0/obs/agentview_rgb"] = np.zeros((STEPS, SIZE, SIZE, 3), np.float32)
    (ep,) = load_demos(f2, GOAL, vector="proprio")
    with pytest.raises(DemoFileError, match="is float32, expected uint8 frames"):
        RecordedFrames(f2, "hdf5", GOAL, CAMS, SIZE)(ep)
    f3 = write_libero_hdf5(tmp_path / "prop", GOAL, demos)[0]
    with h5py.File(f3, "a") as f:
        del f["data/demo_0/obs/ee_ori"]
        f["data/demo_0/obs/ee_ori"] = np.zeros((STEPS, 4))
    with pytest.raises(DemoFileError, match=r"proprioception has shape \(8, 9\), expected \(8, 8\)"):
        load_demos(f3, GOAL, vector="proprio")
    lr = write_lerobot(tmp_path / "lr", GOAL, demos)
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = lr / "data" / "chunk-000" / "episode_000000.parquet"
    t = pq.read_table(p)
    i = t.schema.get_field_index("observation.images.image")
    junk = pa.array([{"bytes": b"not a png", "path": None}] * len(t), t.schema.field(i).type)
    pq.write_table(t.set_column(i, "observation.images.image", junk), p)
    (ep,) = load_demos(lr, GOAL, vector="proprio")
    with pytest.raises(DemoFileError, match="an image cannot be decoded") as exc:
        RecordedFrames(lr, "lerobot", GOAL, CAMS, SIZE)(ep)
    assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)
    vid = tmp_path / "vid"
    shutil.copytree(live["files"]["video"], vid)
    (ep,) = load_demos(vid, GOAL, per_task=1, vector="proprio")[:1]
    shutil.rmtree(vid / "videos" / "chunk-000" / "observation.images.wrist_image")
    with pytest.raises(DemoFileError, match="missing video file"):
        RecordedFrames(vid, "lerobot", GOAL, CAMS, SIZE)(ep)
