"""Small recorded-demo files in LIBERO's published layouts, written from real rollouts of the live env
(docs/suites-libero.md, "Recorded demonstrations"): what the tests and a researcher's smoke run read back
through ``--set data.demos=PATH``. Nothing is downloaded.

* ``record_live_demos`` rolls the suite's scripted demonstrator (or small random actions where a task has
  none) out in a camera env and keeps, per step, everything either layout holds: the action, the flattened
  MuJoCo state, the harness state, LIBERO's 8-d proprioception, the live (upright) frames and the raw
  OpenGL frames robosuite's camera observables return.
* ``write_libero_hdf5`` writes one ``{task}_demo.hdf5`` per task as LIBERO's ``scripts/create_dataset.py``
  does: ``data/demo_N/{actions, states, rewards, dones, obs/{agentview_rgb, eye_in_hand_rgb, ee_pos,
  ee_ori, ee_states, gripper_states, joint_states}}`` with the raw (upside-down) frames, ``model_file``.
* ``write_lerobot`` writes a LeRobot v2.1 folder as the published LIBERO copies are laid out: ``action``,
  the 8-d ``observation.state``, ``observation.images.image`` / ``observation.images.wrist_image`` (PNG
  image columns, or mp4 videos with ``video=True``) holding the raw frames rotated 180 degrees, the task
  text in ``meta/tasks.jsonl``; optionally the MuJoCo states (``observation.environment_state``).

``python -m suites.libero_fixtures OUT --suite libero-goal --tasks 2 --demos 2 --steps 20 --size 128``
writes ``OUT/hdf5`` and ``OUT/lerobot`` (and ``OUT/lerobot_video`` with ``--video``).
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .base import stable_seed

CAMERA_KEYS = {"agentview": ("agentview_rgb", "observation.images.image"),
               "wrist": ("eye_in_hand_rgb", "observation.images.wrist_image")}  # harness -> (HDF5, LeRobot)


@dataclass
class LiveDemo:
    """One rollout of the live env, step by step (T steps: the observation before each action)."""

    task_id: str
    actions: np.ndarray  # (T, 7)
    states: np.ndarray  # (T, 1 + nq + nv) LIBERO's flattened MuJoCo state
    state_obs: np.ndarray  # (T, obs_dim) the harness state
    proprio: np.ndarray  # (T, 8) ee_pos, ee_ori (axis-angle), gripper_states
    joints: np.ndarray  # (T, 7) arm joint positions (LIBERO's obs/joint_states)
    frames: dict = field(default_factory=dict)  # {camera: (T, s, s, 3) uint8} as the live env observed them (upright)
    raw: dict = field(default_factory=dict)  # {camera: (T, s, s, 3) uint8} the raw OpenGL buffer (upside down)
    model_xml: str = ""
    start: tuple[int, int] = (0, -1)


def model_xml(env) -> str:
    """The MJCF of ``env``'s scene with its current values (its fixtures' poses), as LIBERO's files store it.
    ``sim.model.get_xml()`` is MuJoCo's mj_saveLastXML (the LAST XML parsed in the process): parsing this
    env's XML again first makes it this env's."""
    import mujoco

    mujoco.MjModel.from_xml_string(env.raw.model.get_xml())
    return env.raw.sim.model.get_xml()


def record_live_demos(suite, tasks, n_per_task: int = 2, steps: int = 20, seed: int = 0, envs=None,
                      cameras=("agentview", "wrist"), size: int = 128) -> list[LiveDemo]:
    """``n_per_task`` rollouts of at most ``steps`` steps of each task, from the suite's training starts
    (``demo_init``). ``envs`` (optional ``{task: env}``) are camera envs to use (else one is built per task).
    The scripted demonstrator acts where the task has one, else seeded small random actions."""
    out = []
    for tid in tasks:
        env = (envs or {}).get(tid) or suite.make_env(tid, cameras=tuple(cameras), image_size=size)
        for i in range(n_per_task):
            env_seed, k = suite.demo_init(tid, i, seed)
            obs, _ = env.reset(seed=env_seed, options={"init_index": k})
            try:
                demo = suite.demonstrator(env, tid, env_seed)
            except NotImplementedError:
                demo = None
            rng = np.random.default_rng(stable_seed("fixture", tid, i, seed))
            rec = {k: [] for k in ("a", "s", "o", "p", "j")}
            frames = {c: [] for c in cameras}
            raw = {c: [] for c in cameras}
            xml = model_xml(env)
            for _ in range(steps):
                a = demo.act() if demo is not None else np.concatenate([rng.uniform(-0.3, 0.3, 6), [-1.0]])
                if a is None:
                    break
                rec["s"].append(env.libero.get_sim_state().copy())
                rec["o"].append(np.asarray(obs["state"], np.float32))
                rec["p"].append(env.proprio())
                d = env.raw.sim.data
                rec["j"].append(np.array(d.qpos[env._arm._ref_joint_pos_indexes], np.float64))
                for c in cameras:
                    frames[c].append(obs[c])
                    raw[c].append(env.raw_frame(c))
                rec["a"].append(np.asarray(a, np.float64))
                obs, *_ = env.step(a)
            out.append(LiveDemo(tid, np.array(rec["a"]), np.array(rec["s"]), np.array(rec["o"]), np.array(rec["p"]),
                                np.array(rec["j"]), {c: np.stack(v) for c, v in frames.items()},
                                {c: np.stack(v) for c, v in raw.items()}, xml, (env_seed, k)))
    return out


def _bddl_language(suite, task_id: str) -> str:
    """The task's BDDL ``:language`` (what LIBERO's ``problem_info`` holds), else the instruction."""
    return suite.bddl_languages().get(task_id, suite.task(task_id).instruction)


def write_libero_hdf5(folder, suite, demos: list[LiveDemo], frames: bool = True, proprio: bool = True,
                      states: bool = True) -> list[Path]:
    """One ``{task}_demo.hdf5`` per task in ``folder``, in LIBERO's layout (module docstring). ``frames``,
    ``proprio``, ``states``: leave those datasets out (files that hold fewer fields)."""
    import h5py

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for tid in dict.fromkeys(d.task_id for d in demos):
        path = folder / f"{tid}_demo.hdf5"
        mine = [d for d in demos if d.task_id == tid]
        with h5py.File(path, "w") as f:
            data = f.create_group("data")
            data.attrs["problem_info"] = json.dumps({"problem_name": "libero_tabletop_manipulation",
                                                     "domain_name": "robosuite",
                                                     "language_instruction": _bddl_language(suite, tid)})
            data.attrs["bddl_file_name"] = f"libero/libero/bddl_files/{suite.benchmark}/{tid}.bddl"
            data.attrs["env_name"] = "Libero_Tabletop_Manipulation"
            data.attrs["num_demos"] = len(mine)
            for i, d in enumerate(mine):
                g = data.create_group(f"demo_{i}")
                T = len(d.actions)
                g.create_dataset("actions", data=d.actions)
                if states:
                    g.create_dataset("states", data=d.states)
                g.create_dataset("rewards", data=np.zeros(T, np.uint8))
                g.create_dataset("dones", data=(np.arange(T) == T - 1).astype(np.uint8))
                o = g.create_group("obs")
                if proprio:
                    o.create_dataset("ee_pos", data=d.proprio[:, :3].astype(np.float64))
                    o.create_dataset("ee_ori", data=d.proprio[:, 3:6].astype(np.float64))
                    o.create_dataset("ee_states", data=d.proprio[:, :6].astype(np.float64))
                    o.create_dataset("gripper_states", data=d.proprio[:, 6:8].astype(np.float64))
                    o.create_dataset("joint_states", data=d.joints)
                if frames:
                    for c, img in d.raw.items():  # the raw OpenGL buffer, as robosuite's observables give it
                        o.create_dataset(CAMERA_KEYS[c][0], data=img)
                g.attrs["num_samples"] = T
                g.attrs["model_file"] = d.model_xml
        paths.append(path)
    return paths


def write_lerobot(root, suite, demos: list[LiveDemo], video: bool = False, states: bool = False,
                  fps: int = 20, v3: bool = False) -> Path:
    """A LeRobot v2.1 folder at ``root`` (module docstring); ``video``: mp4 videos (imageio-ffmpeg, lossy)
    instead of PNG image columns; ``states``: add the MuJoCo states as ``observation.environment_state``;
    ``v3``: LeRobot v3's layout instead (every episode in one parquet file and, with ``video``, one mp4 per
    camera, each episode's first frame at ``meta/episodes``' ``videos/<key>/from_timestamp``)."""
    import imageio.v2 as iio2
    import imageio.v3 as iio
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    (root / "meta").mkdir(parents=True, exist_ok=True)
    texts = list(dict.fromkeys(suite.task(d.task_id).instruction for d in demos))
    size = next(iter(demos[0].raw.values())).shape[1:3] if demos and demos[0].raw else (0, 0)
    cams = list(demos[0].raw) if demos else []
    feats = {"action": {"dtype": "float32", "shape": [7]}, "observation.state": {"dtype": "float32", "shape": [8]}}
    for c in cams:
        feats[CAMERA_KEYS[c][1]] = {"dtype": "video" if video else "image", "shape": [int(size[0]), int(size[1]), 3],
                                    "names": ["height", "width", "rgb"]}
    info = {"codebase_version": "v3.0" if v3 else "v2.1", "robot_type": "panda", "fps": fps,
            "total_episodes": len(demos), "chunks_size": 1000, "features": feats,
            "data_path": ("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet" if v3 else
                          "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"),
            "video_path": (None if not video else "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
                           if v3 else "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    (root / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n"
                                                       for i, t in enumerate(texts)))
    (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    index = 0
    tables, writers, episodes_meta = [], {}, []
    for e, d in enumerate(demos):
        T = len(d.actions)
        cols = {"action": pa.array(list(d.actions.astype(np.float32)), pa.list_(pa.float32(), 7)),
                "observation.state": pa.array(list(d.proprio.astype(np.float32)), pa.list_(pa.float32(), 8)),
                "timestamp": pa.array(np.arange(T, dtype=np.float32) / fps), "episode_index": pa.array([e] * T, pa.int64()),
                "frame_index": pa.array(range(T), pa.int64()), "index": pa.array(range(index, index + T), pa.int64()),
                "task_index": pa.array([texts.index(suite.task(d.task_id).instruction)] * T, pa.int64())}
        index += T
        if states:
            cols["observation.environment_state"] = pa.array(list(d.states.astype(np.float32)), pa.list_(pa.float32()))
        episodes_meta.append({"episode_index": e, "length": T, **{
            f"videos/{CAMERA_KEYS[c][1]}/{k}": v for c in d.raw for k, v in
            (("chunk_index", 0), ("file_index", 0), ("from_timestamp", (index - T) / fps))}})
        for c, img in d.raw.items():
            turned = np.ascontiguousarray(img[:, ::-1, ::-1])  # LeRobot's LIBERO copies: the raw frame turned 180 degrees
            key = CAMERA_KEYS[c][1]
            if video and v3:  # one file per camera, the episodes one after another
                if key not in writers:
                    out = root / "videos" / key / "chunk-000" / "file-000.mp4"
                    out.parent.mkdir(parents=True, exist_ok=True)
                    writers[key] = iio2.get_writer(str(out), format="ffmpeg", fps=fps, codec="libx264", quality=10,
                                                   macro_block_size=1)
                for frame in turned:
                    writers[key].append_data(frame)
            elif video:
                out = root / "videos" / "chunk-000" / key / f"episode_{e:06d}.mp4"
                out.parent.mkdir(parents=True, exist_ok=True)
                with iio2.get_writer(str(out), format="ffmpeg", fps=fps, codec="libx264", quality=10,
                                     macro_block_size=1) as w:
                    for frame in turned:
                        w.append_data(frame)
            else:
                cols[key] = pa.array([{"bytes": iio.imwrite("<bytes>", f, extension=".png"), "path": None} for f in turned],
                                     pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
        if v3:
            tables.append(pa.table(cols))
        else:
            pq.write_table(pa.table(cols), root / "data" / "chunk-000" / f"episode_{e:06d}.parquet")
    for w in writers.values():
        w.close()
    if v3:
        pq.write_table(pa.concat_tables(tables), root / "data" / "chunk-000" / "file-000.parquet")
        (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(episodes_meta), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return root


def main(argv=None) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from harness.protocol.registry import make_suite

    p = argparse.ArgumentParser(prog="python -m suites.libero_fixtures", description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--suite", default="libero-goal")
    p.add_argument("--tasks", default="2", help="a count (the suite's first N) or task ids joined by '+'")
    p.add_argument("--demos", type=int, default=2)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--video", action="store_true", help="also a LeRobot folder with mp4 videos")
    a = p.parse_args(argv)
    suite = make_suite(a.suite)
    tasks = suite.task_ids[:int(a.tasks)] if a.tasks.isdigit() else tuple(a.tasks.split("+"))
    demos = record_live_demos(suite, tasks, a.demos, a.steps, size=a.size)
    write_libero_hdf5(a.out / "hdf5", suite, demos)
    write_lerobot(a.out / "lerobot", suite, demos)
    if a.video:
        write_lerobot(a.out / "lerobot_video", suite, demos, video=True)
    print(f"{len(demos)} demos of {len(tasks)} tasks ({sum(len(d.actions) for d in demos)} steps) -> {a.out}")


if __name__ == "__main__":
    main()
