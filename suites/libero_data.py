"""Recorded LIBERO demonstrations -> harness ``Episode``s and frames (docs/suites-libero.md, "Recorded
demonstrations"). ``LiberoSuite.load_recorded_demos`` / ``recorded_frames`` call into this module: the
pipeline never imports it.

Two layouts, both streamed one episode at a time (a suite's files are never loaded whole):

* **LIBERO HDF5** (upstream ``{task}_demo.hdf5``): ``data`` with attrs ``problem_info`` (JSON, the
  BDDL ``language_instruction``), ``bddl_file_name``; ``data/demo_N`` with ``actions`` (T, 7),
  ``states`` (T, 1 + nq + nv: the flattened MuJoCo state), ``obs/{agentview_rgb, eye_in_hand_rgb}``
  (T, H, W, 3) uint8, ``obs/{ee_pos, ee_ori, gripper_states}`` (the 8-d proprioception) and the attr
  ``model_file`` (the MJCF the demo ran in). ``iter_libero_hdf5_records``.
* **LeRobot** (a local folder: ``meta/info.json``, ``meta/tasks.jsonl`` or ``meta/tasks.parquet``,
  ``data/chunk-*/*.parquet``; v2 one file per episode, v3 several) with columns ``action`` (7),
  ``episode_index``, ``frame_index``, ``task_index``, the 8-d ``observation.state``, the cameras as image
  columns (encoded PNG / JPEG, decoded with imageio) or video features (mp4, decoded with imageio-ffmpeg),
  and optionally a flattened MuJoCo state column (``observation.environment_state``, or ``states``).
  ``iter_lerobot_records``. Read with pyarrow.

Observation vectors (``vector``): "proprio" is the file's own 8-d proprioception (rebuilt from the MuJoCo
states where a file lacks it); "state", the harness's LIBERO state (``LiberoEnv.state``), is
**reconstructed in the simulator**: each recorded MuJoCo state is loaded into a kept env of the task
(``Reconstructor``). Fixture poses are not part of a MuJoCo state (LIBERO places fixtures by moving their
bodies): they come from the demo's ``model_file`` where there is one, else the env's own.

Frames (``RecordedFrames``): the files' frames at the configured size, turned upright (``upright``: HDF5
files hold the raw OpenGL buffer, upside down, ``img[::-1]`` makes it upright; LeRobot copies hold it turned
180 degrees, ``img[:, ::-1]`` makes it upright), or, where a file holds none at that size, the suite's
cameras rendered from its MuJoCo states (``Reconstructor.frames``).

Every problem with a file is a ``DemoFileError`` whose one-line message names the file and the problem
(unreadable file, missing key, wrong action, state, proprioception or frame shape, undecodable images, a
missing video, a task that is not the suite's or not the one asked for, non-finite values).
"""
from __future__ import annotations

import glob
import json
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .base import DemoFileError, Episode  # noqa: F401 - DemoFileError is re-exported

STATE_COLUMNS = ("observation.environment_state", "states", "observation.states.sim_state")
LEROBOT_REQUIRED = ("action", "episode_index", "frame_index", "task_index")


def upright(img: np.ndarray, layout: str) -> np.ndarray:
    """An image from a recorded demo in the harness's upright convention (``layout``: "hdf5", "lerobot")."""
    if layout == "hdf5":
        return np.ascontiguousarray(img[..., ::-1, :, :])
    if layout == "lerobot":
        return np.ascontiguousarray(img[..., :, ::-1, :])
    raise ValueError(f"unknown image layout {layout!r} (hdf5, lerobot)")


def _norm(text: str) -> str:
    return " ".join(re.sub(r"[^a-z0-9 ]", " ", str(text).lower()).split())


def match_task(suite, *, name: str | None = None, language: str | None = None) -> str | None:
    """The suite's task id for a task name (``KITCHEN_SCENE3_turn_on_the_stove``, a BDDL file name, an
    HDF5 file name ``{task}_demo.hdf5``) or an instruction (LIBERO's ``task.language``); None if none."""
    if name:
        stem = Path(str(name)).name
        for suffix in (".hdf5", ".bddl"):
            stem = stem.removesuffix(suffix)
        stem = stem.removesuffix("_demo")
        if stem in suite.task_ids:
            return stem
    if language:
        want = _norm(language)
        hits = [t.id for t in suite.tasks if _norm(t.instruction) == want]
        if len(hits) == 1:
            return hits[0]
        hits = [t for t, lang in _bddl_languages(suite).items() if _norm(lang) == want]
        if len(hits) == 1:
            return hits[0]
    return None


def _bddl_languages(suite) -> dict[str, str]:
    """Each task's BDDL ``:language`` where the suite can read its BDDL files (``LiberoSuite.bddl_languages``),
    else nothing."""
    read = getattr(suite, "bddl_languages", None)
    return read() if read is not None else {}


# ---- raw records (no simulator) ----------------------------------------------------------------------
# Where each harness camera's frames are in a file. HDF5: LIBERO's obs/ keys. LeRobot: the image or video
# columns of the published copies (``observation.images.image`` / ``wrist_image``), or named after the camera.
HDF5_CAMERAS = {"agentview": ("agentview_rgb", "agentview_image"), "wrist": ("eye_in_hand_rgb", "robot0_eye_in_hand_image")}
LEROBOT_CAMERAS = {"agentview": ("observation.images.image", "observation.images.agentview_image",
                                 "observation.images.agentview", "image"),
                   "wrist": ("observation.images.wrist_image", "observation.images.eye_in_hand_image",
                             "observation.images.wrist", "wrist_image")}
PROPRIO_KEYS = ("ee_pos", "ee_ori", "gripper_states")  # HDF5 obs/...: LIBERO's 8-d proprioception, in this order
LEROBOT_PROPRIO = ("observation.state", "state")
READER_VERSION = "2"  # bump when what a file's bytes turn into changes (orientation, fields): it names the caches


@dataclass
class DemoRecord:
    """One recorded demonstration as read from a file, checked for shape but not yet turned into the
    suite's observation: actions (T, 7), MuJoCo states (T, D) or None, the file's 8-d proprioception or
    None, fixture poses from the model file, and the frames the file holds (read on demand)."""

    task_id: str
    actions: np.ndarray
    states: np.ndarray | None
    source: str  # "file::demo_N" or "folder::episode N"
    model_xml: str | None = None  # the demo's MJCF (HDF5 ``model_file``): where its fixtures stood
    proprio: np.ndarray | None = None  # (T, 8) float32: ee_pos, ee_ori (axis-angle), gripper_states
    frame_shapes: dict = field(default_factory=dict)  # {camera: (T, H, W, 3)} of the frames the file holds
    load_frames: object = None  # callable(cameras) -> {camera: (T, H, W, 3) uint8, upright}; valid while iterated

    @property
    def native_obs(self):  # the name of the first reader's field
        return self.proprio


def _check_actions(path, where: str, actions, suite) -> np.ndarray:
    a = np.asarray(actions)
    if a.ndim != 2 or a.shape[1] != suite.action_dim:
        raise DemoFileError(path, f"{where}: actions have shape {a.shape}, {suite.name} needs (T, {suite.action_dim})")
    if len(a) == 0:
        raise DemoFileError(path, f"{where}: no steps")
    a = a.astype(np.float32)
    if not np.all(np.isfinite(a)):
        raise DemoFileError(path, f"{where}: non-finite actions")
    return a


def _check_proprio(path, where: str, p, T: int) -> np.ndarray:
    p = np.asarray(p, dtype=np.float32)
    if p.shape != (T, 8):
        raise DemoFileError(path, f"{where}: proprioception has shape {p.shape}, expected ({T}, 8) (ee_pos 3, "
                                  f"ee_ori 3, gripper_states 2)")
    if not np.all(np.isfinite(p)):
        raise DemoFileError(path, f"{where}: non-finite proprioception")
    return p


def _check_frames(path, where: str, cam: str, shape, T: int) -> tuple:
    shape = tuple(int(x) for x in shape)
    if len(shape) != 4 or shape[0] != T or shape[3] != 3:
        raise DemoFileError(path, f"{where}: {cam} frames have shape {shape}, expected ({T}, H, W, 3) uint8")
    return shape


def fixture_poses_from_xml(xml: str, bodies: Iterable[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{body: (pos, quat)}`` of the named bodies in an MJCF string (missing bodies are left out)."""
    want = set(bodies)
    out = {}
    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return out
    for b in root.iter("body"):
        n = b.get("name")
        if n in want:
            pos = np.array([float(x) for x in (b.get("pos") or "0 0 0").split()])
            quat = np.array([float(x) for x in (b.get("quat") or "1 0 0 0").split()])
            out[n] = (pos, quat)
    return out


def iter_libero_hdf5_records(paths, suite, task_id: str | None = None, need_states: bool = True
                             ) -> Iterator[DemoRecord]:
    """Stream ``DemoRecord``s from LIBERO HDF5 files (one path, a folder of ``*.hdf5`` or a list), one demo
    in memory at a time. The task comes from the file (``bddl_file_name``, the file name, or
    ``problem_info``'s language); ``task_id`` (optional) must agree with it. ``need_states``: a demo
    without ``states`` is an error (the suite's state is rebuilt from them); otherwise they are optional.
    A record's ``load_frames`` reads its frames (upright) while the iteration stands at it."""
    try:
        import h5py
    except ImportError as e:  # pragma: no cover - h5py ships with the libero extra
        raise ImportError("reading LIBERO HDF5 demos needs h5py: pip install h5py") from e
    for path in _expand(paths, "*.hdf5"):
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise DemoFileError(path, f"not a readable HDF5 file ({e})") from None
        with f:
            if "data" not in f:
                raise DemoFileError(path, "missing group 'data' (not a LIBERO demo file)")
            data = f["data"]
            lang = None
            if "problem_info" in data.attrs:
                try:
                    lang = json.loads(_str(data.attrs["problem_info"])).get("language_instruction")
                except (ValueError, AttributeError):
                    raise DemoFileError(path, "data attr 'problem_info' is not JSON") from None
            bddl = _str(data.attrs.get("bddl_file_name", "")) or None
            found = (match_task(suite, name=bddl) or match_task(suite, name=path.name)
                     or match_task(suite, language=lang))
            if found is None:
                raise DemoFileError(path, f"task not found in {suite.name} (bddl_file_name={bddl!r}, "
                                          f"language={lang!r})")
            if task_id is not None and found != task_id:
                raise DemoFileError(path, f"holds demos of {found!r}, not of the requested {task_id!r}")
            demos = sorted((k for k in data if k.startswith("demo_")), key=lambda k: int(k.split("_")[1]))
            if not demos:
                raise DemoFileError(path, "no 'data/demo_N' groups")
            for k in demos:
                g = data[k]
                where = f"data/{k}"
                if "actions" not in g:
                    raise DemoFileError(path, f"missing '{where}/actions'")
                actions = _check_actions(path, where, g["actions"][()], suite)
                T = len(actions)
                states = None
                if "states" in g:
                    states = np.asarray(g["states"][()], dtype=np.float64)
                    if states.ndim != 2 or len(states) != T:
                        raise DemoFileError(path, f"{where}: states {states.shape} do not match actions {actions.shape}")
                    if not np.all(np.isfinite(states)):
                        raise DemoFileError(path, f"{where}: non-finite states")
                elif need_states:
                    raise DemoFileError(path, f"missing '{where}/states' (the MuJoCo states the suite's "
                                              f"observation is rebuilt from; obs.mode=proprio or image+proprio "
                                              f"read obs/ee_pos, ee_ori, gripper_states instead)")
                obs = g["obs"] if "obs" in g and isinstance(g["obs"], h5py.Group) else None
                proprio = None
                if obs is not None and all(p in obs for p in PROPRIO_KEYS):
                    parts = [np.asarray(obs[p][()], dtype=np.float64) for p in PROPRIO_KEYS]
                    if any(x.ndim != 2 or len(x) != T for x in parts):
                        raise DemoFileError(path, f"{where}: obs/{', '.join(PROPRIO_KEYS)} have shapes "
                                                  f"{[x.shape for x in parts]}, not ({T}, n)")
                    proprio = _check_proprio(path, where, np.concatenate(parts, axis=1), T)
                shapes, keys = {}, {}
                for cam, names in HDF5_CAMERAS.items():
                    key = next((n for n in names if obs is not None and n in obs), None)
                    if key is not None:
                        shapes[cam] = _check_frames(path, where, f"obs/{key}", obs[key].shape, T)
                        keys[cam] = key

                def load(cameras, obs=obs, keys=keys, path=path, where=where):
                    out = {}
                    for c in cameras:
                        img = np.asarray(obs[keys[c]][()])
                        if img.dtype != np.uint8:
                            raise DemoFileError(path, f"{where}: obs/{keys[c]} is {img.dtype}, expected uint8 frames")
                        out[c] = upright(img, "hdf5")
                    return out

                xml = _str(g.attrs["model_file"]) if "model_file" in g.attrs else None
                yield DemoRecord(found, actions, states, f"{path}::{k}", model_xml=xml, proprio=proprio,
                                 frame_shapes=shapes, load_frames=load)


def _str(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def _expand(paths, pattern: str) -> list[Path]:
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(p.glob(pattern)))
        elif p.exists():
            out.append(p)
        else:
            raise DemoFileError(p, "no such file or folder")
    return out


# ---- LeRobot folders ------------------------------------------------------------------------------------
def _lerobot_meta(root: Path) -> tuple[dict, dict[int, str]]:
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DemoFileError(info_path, "missing (not a LeRobot dataset folder)")
    try:
        info = json.loads(info_path.read_text())
    except ValueError as e:
        raise DemoFileError(info_path, f"not JSON ({e})") from None
    if not isinstance(info, dict):
        raise DemoFileError(info_path, "not a JSON object")
    tasks: dict[int, str] = {}
    jl, pq = root / "meta" / "tasks.jsonl", root / "meta" / "tasks.parquet"
    if jl.is_file():
        for n, line in enumerate(jl.read_text().splitlines()):
            if line.strip():
                try:
                    row = json.loads(line)
                    tasks[int(row["task_index"])] = str(row["task"])
                except (ValueError, KeyError, TypeError):
                    raise DemoFileError(jl, f"line {n + 1} is not {{task_index, task}} JSON") from None
    elif pq.is_file():
        import pyarrow.parquet as papq

        t = papq.read_table(pq).to_pydict()
        text = t.get("task") or t.get("__index_level_0__")
        if "task_index" not in t or text is None:
            raise DemoFileError(pq, "needs columns task_index and task")
        tasks = {int(i): str(s) for i, s in zip(t["task_index"], text)}
    else:
        raise DemoFileError(root / "meta", "missing tasks.jsonl / tasks.parquet")
    return info, tasks


def _col_width(path, col, name: str) -> int:
    import pyarrow as pa

    t = col.type
    if pa.types.is_fixed_size_list(t):
        return t.list_size
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return -1  # variable: checked per row
    raise DemoFileError(path, f"column {name!r} is {t}, expected a list of floats")


def _lerobot_cameras(root: Path, info: dict, names) -> dict[str, tuple[str, str]]:
    """{camera: (column or video key, "image" | "video")} of the harness cameras the folder holds:
    ``image`` columns (a struct of encoded bytes, HF datasets' Image) in the parquet files, ``video``
    features (info.json dtype "video", mp4 files under videos/)."""
    feats = info.get("features", {}) if isinstance(info.get("features"), dict) else {}
    out = {}
    for cam, keys in LEROBOT_CAMERAS.items():
        for k in keys:
            if isinstance(feats.get(k), dict) and feats[k].get("dtype") == "video":
                out[cam] = (k, "video")
                break
            if k in names:
                out[cam] = (k, "image")
                break
    return out


def _decode_image(path, where: str, cell) -> np.ndarray:
    """One frame of an image column: HF datasets' {"bytes", "path"} struct (PNG / JPEG) or raw bytes."""
    import imageio.v3 as iio

    data = cell.get("bytes") if isinstance(cell, dict) else cell
    if data is None and isinstance(cell, dict) and cell.get("path"):
        data = (Path(path).parents[2] / cell["path"]).read_bytes() if not Path(cell["path"]).is_absolute() \
            else Path(cell["path"]).read_bytes()
    if not isinstance(data, (bytes, bytearray)):
        raise DemoFileError(path, f"{where}: an image cell holds {type(cell).__name__}, not encoded image bytes")
    try:
        img = np.asarray(iio.imread(bytes(data)))
    except Exception as e:  # imageio/pillow raise many types for undecodable bytes
        raise DemoFileError(path, f"{where}: an image cannot be decoded ({type(e).__name__}: {e})") from None
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise DemoFileError(path, f"{where}: an image is {img.dtype} {img.shape}, expected (H, W, 3) uint8 RGB")
    return img


def _video_file(root: Path, info: dict, key: str, ep: int) -> tuple[Path, int]:
    """(mp4 file, first frame) of episode ``ep``'s ``key`` video: LeRobot v2 (one file per episode,
    ``video_path`` with ``{episode_index}``) or v3 (several per file: meta/episodes/**.parquet gives its
    file and ``from_timestamp``)."""
    tmpl = info.get("video_path") or "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    chunk = ep // int(info.get("chunks_size", 1000))
    if "{episode_index" in tmpl:
        return root / tmpl.format(episode_chunk=chunk, video_key=key, episode_index=ep), 0
    import pyarrow.parquet as papq

    cols = [f"videos/{key}/chunk_index", f"videos/{key}/file_index", f"videos/{key}/from_timestamp"]
    for f in sorted((root / "meta" / "episodes").glob("**/*.parquet")):
        t = papq.read_table(f).to_pydict()
        if "episode_index" not in t or any(c not in t for c in cols):
            raise DemoFileError(f, f"needs columns episode_index and {', '.join(cols)} (LeRobot v3 videos)")
        if ep in t["episode_index"]:
            i = t["episode_index"].index(ep)
            c, fi, ts = (t[c][i] for c in cols)
            fps = float(info.get("fps", 20))
            return root / tmpl.format(video_key=key, chunk_index=int(c), file_index=int(fi)), int(round(float(ts) * fps))
    raise DemoFileError(root / "meta" / "episodes", f"episode {ep} has no row (LeRobot v3 videos)")


def _decode_video(path: Path, first: int, T: int, where: str) -> np.ndarray:
    """Frames ``first .. first + T`` of an mp4 file, decoded with imageio's ffmpeg plugin (imageio-ffmpeg)."""
    try:
        import imageio.v2 as iio2
    except ImportError as e:  # pragma: no cover - the libero extra declares imageio and imageio-ffmpeg
        raise ImportError("decoding LeRobot videos needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg") from e
    if not path.is_file():
        raise DemoFileError(path, f"{where}: missing video file")
    out = []
    try:
        with iio2.get_reader(str(path), format="ffmpeg") as r:
            for i, frame in enumerate(r):
                if i >= first + T:
                    break
                if i >= first:
                    out.append(np.asarray(frame))
    except DemoFileError:
        raise
    except Exception as e:  # ffmpeg's errors for a truncated or foreign file
        raise DemoFileError(path, f"{where}: cannot decode the video ({type(e).__name__}: {e})") from None
    if len(out) != T:
        raise DemoFileError(path, f"{where}: the video has {len(out) + first} frames from frame {first}, "
                                  f"the episode needs {T}")
    return np.stack(out)


def iter_lerobot_records(folder, suite, task_id: str | None = None, state_key: str | None = None,
                         obs: str = "suite", batch_rows: int = 4096, frames: bool = False) -> Iterator[DemoRecord]:
    """Stream ``DemoRecord``s from a LeRobot-format folder, one episode in memory at a time (parquet
    files read in row batches; an episode's rows must be contiguous, as LeRobot writes them). ``obs="suite"``
    needs a MuJoCo-state column (``state_key`` or the first of ``STATE_COLUMNS``); ``obs="native"`` reads
    without one (the 8-d ``observation.state`` is the record's ``proprio``). ``frames``: read the image
    columns too (their encoded bytes, decoded by ``load_frames``); video frames are decoded from their mp4
    files by ``load_frames``."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as papq
    except ImportError as e:
        raise ImportError("reading LeRobot folders needs pyarrow: pip install pyarrow") from e
    bad = (pa.ArrowException, OSError, ValueError)  # what pyarrow raises for a corrupt or truncated file
    root = Path(folder)
    if not root.is_dir():
        raise DemoFileError(root, "no such folder")
    info, tasks = _lerobot_meta(root)
    files = sorted((root / "data").glob("**/*.parquet"))
    if not files:
        raise DemoFileError(root / "data", "no parquet files")
    if obs not in ("suite", "native"):
        raise ValueError(f"obs must be 'suite' or 'native', not {obs!r}")
    for path in files:
        try:
            pf = papq.ParquetFile(path)
        except bad as e:
            raise DemoFileError(path, f"not a readable parquet file ({type(e).__name__}: {e})") from None
        names = pf.schema_arrow.names
        missing = [c for c in LEROBOT_REQUIRED if c not in names]
        if missing:
            raise DemoFileError(path, f"missing columns {missing}")
        key = state_key or next((c for c in STATE_COLUMNS if c in names), None)
        if key is not None and key not in names:
            key = None
        if key is None and obs == "suite":
            raise DemoFileError(path, f"no MuJoCo-state column ({state_key or ' / '.join(STATE_COLUMNS)}): the "
                                      f"harness state cannot be rebuilt from observation.state and images "
                                      f"alone (use obs.mode=proprio, image or image+proprio, or record the sim state)")
        pkey = next((c for c in LEROBOT_PROPRIO if c in names), None)
        if key is None and pkey is None:
            raise DemoFileError(path, "missing column 'observation.state'")
        width = _col_width(path, pf.schema_arrow.field("action"), "action")
        if width not in (-1, suite.action_dim):
            raise DemoFileError(path, f"column 'action' has {width} values, {suite.name} needs {suite.action_dim}")
        cams = _lerobot_cameras(root, info, names)
        img_cols = [c for c, kind in cams.values() if kind == "image"] if frames else []
        cols = ["episode_index", "frame_index", "task_index", "action"] + [c for c in (key, pkey) if c] + img_cols
        cur: dict | None = None
        try:
            for batch in pf.iter_batches(batch_size=batch_rows, columns=cols):
                d = batch.to_pydict()
                for row in zip(*(d[c] for c in cols)):
                    r = dict(zip(cols, row))
                    ep = r["episode_index"]
                    if cur is None or ep != cur["ep"]:
                        if cur is not None:
                            yield _lerobot_record(root, path, info, cur, suite, tasks, task_id, key, pkey, cams)
                        cur = {"ep": ep, "task": r["task_index"], "rows": []}
                    if r["task_index"] != cur["task"]:
                        raise DemoFileError(path, f"episode {ep} changes task_index ({cur['task']} -> {r['task_index']})")
                    cur["rows"].append(r)
        except DemoFileError:
            raise
        except bad as e:  # a truncated or corrupt row group
            raise DemoFileError(path, f"cannot read rows ({type(e).__name__}: {e})") from None
        if cur is not None:
            yield _lerobot_record(root, path, info, cur, suite, tasks, task_id, key, pkey, cams)


def _lerobot_record(root: Path, path, info: dict, cur: dict, suite, tasks: dict[int, str], task_id, key, pkey,
                    cams: dict) -> DemoRecord:
    ep = cur["ep"]
    rows = cur["rows"]
    where = f"episode {ep}"
    if [r["frame_index"] for r in rows] != list(range(len(rows))):
        raise DemoFileError(path, f"{where}: frame_index is not 0..{len(rows) - 1} in order")
    text = tasks.get(int(cur["task"]))
    if text is None:
        raise DemoFileError(path, f"{where}: task_index {cur['task']} is not in meta/tasks")
    found = match_task(suite, language=text)
    if found is None:
        raise DemoFileError(path, f"{where}: task {text!r} is not a task of {suite.name}")
    if task_id is not None and found != task_id:
        raise DemoFileError(path, f"{where}: holds {found!r}, not the requested {task_id!r}")
    try:
        actions = np.asarray([r["action"] for r in rows], dtype=np.float64)
    except ValueError:
        raise DemoFileError(path, f"{where}: ragged action rows") from None
    actions = _check_actions(path, where, actions, suite)
    T = len(actions)
    st = None
    if key is not None:
        try:
            st = np.asarray([r[key] for r in rows], dtype=np.float64)
        except (ValueError, TypeError):
            raise DemoFileError(path, f"{where}: ragged or missing state rows") from None
        if st.ndim != 2 or not np.all(np.isfinite(st)):
            raise DemoFileError(path, f"{where}: state column is not a finite (T, D) array")
    proprio = None
    if pkey is not None:
        try:
            p = np.asarray([r[pkey] for r in rows], dtype=np.float64)
        except (ValueError, TypeError):
            raise DemoFileError(path, f"{where}: ragged or missing {pkey} rows") from None
        if p.ndim == 2 and p.shape[1] == 8:
            proprio = _check_proprio(path, f"{where}: column {pkey!r}", p, T)
    feats = info.get("features", {}) if isinstance(info.get("features"), dict) else {}
    shapes = {}
    for cam, (col, kind) in cams.items():
        shp = feats.get(col, {}).get("shape") if isinstance(feats.get(col), dict) else None
        if shp and len(shp) == 3:  # (H, W, 3), or (3, H, W) in some writers
            h, w = (shp[0], shp[1]) if int(shp[2]) == 3 else (shp[1], shp[2])
            shapes[cam] = (T, int(h), int(w), 3)
        elif kind == "image" and col in rows[0]:
            img = _decode_image(path, where, rows[0][col])
            shapes[cam] = (T, *img.shape)

    def load(cameras):
        out = {}
        for c in cameras:
            col, kind = cams[c]
            if kind == "image":
                if col not in rows[0]:
                    raise DemoFileError(path, f"{where}: image column {col!r} was not read")
                img = np.stack([_decode_image(path, where, r[col]) for r in rows])
            else:
                f, first = _video_file(root, info, col, int(ep))
                img = _decode_video(f, first, T, where)
            if img.shape[1:3] != shapes[c][1:3]:
                raise DemoFileError(path, f"{where}: {col} frames are {img.shape[1:3]}, info.json says {shapes[c][1:3]}")
            out[c] = upright(img, "lerobot")
        return out

    return DemoRecord(found, actions, st, f"{path}::episode {ep}", proprio=proprio, frame_shapes=shapes,
                      load_frames=load)


# ---- the suite's observation --------------------------------------------------------------------------
class Reconstructor:
    """Rebuilds a live env's observations (``LiberoEnv.state()``, ``proprio()``, camera frames) from
    recorded MuJoCo states; keeps one env per (task, cameras, size) (never rebuilt).

    ``lag`` (default): robosuite does not recompute positions after its physics steps, so a live env's
    body and site poses (eef, objects, fixtures, and what its cameras see) are those of one 2 ms physics
    step before the joint positions it reports. The reconstruction does the same: poses from the state's
    joint positions stepped back by one physics step (``mj_integratePos`` with -dt, exact for MuJoCo's
    Euler and implicit integrators), joint entries from the state itself. With ``lag=False`` the poses are
    the state's own forward kinematics (they differ from a live observation by up to ~2 mm where things
    move; LIBERO's own regeneration script renders those)."""

    def __init__(self, suite, lag: bool = True):
        self.suite, self.lag = suite, lag
        self.envs: dict = {}

    def env(self, task_id: str, cameras: tuple[str, ...] = (), size: int | None = None):
        key = task_id if not cameras else (task_id, tuple(cameras), size)
        if key not in self.envs:
            e = (self.suite.make_env(task_id) if not cameras else
                 self.suite.make_env(task_id, cameras=tuple(cameras), image_size=size))
            e.reset(seed=0, options={"init_index": 0})
            self.envs[key] = e
        return self.envs[key]

    def fixture_bodies(self, e) -> list[str]:
        m = e.raw.sim.model
        return [m.body_id2name(b) for b in e._fix_bodies]

    def _replay(self, rec: DemoRecord, e, read) -> list:
        """``read(env)`` at each recorded state of ``rec`` loaded into ``e`` (fixtures from its model file)."""
        sim = e.raw.sim
        m = sim.model
        size = len(e.libero.get_sim_state())
        if rec.states is None:
            raise DemoFileError(rec.source.split("::")[0], f"{rec.source.split('::')[-1]}: holds no MuJoCo states "
                                                           f"to rebuild observations or frames from")
        if rec.states.shape[1] != size:
            raise DemoFileError(rec.source.split("::")[0], f"{rec.source.split('::')[-1]}: states have "
                                f"{rec.states.shape[1]} values, {rec.task_id}'s MuJoCo state has {size} "
                                f"(another LIBERO version or task?)")
        saved = {}
        fixtures = fixture_poses_from_xml(rec.model_xml, self.fixture_bodies(e)) if rec.model_xml else {}
        for name, (pos, quat) in fixtures.items():
            b = m.body_name2id(name)
            saved[b] = (m.body_pos[b].copy(), m.body_quat[b].copy())
            m.body_pos[b], m.body_quat[b] = pos, quat
        try:
            import mujoco

            mm, dd = m._model, sim.data._data
            dt = float(mm.opt.timestep)
            out = []
            for s in rec.states:
                sim.set_state_from_flattened(s)
                q = dd.qpos.copy()
                if self.lag:  # the positions of one physics step earlier, as a live env reports them
                    mujoco.mj_integratePos(mm, dd.qpos, dd.qvel, -dt)
                mujoco.mj_kinematics(mm, dd)
                mujoco.mj_comPos(mm, dd)
                mujoco.mj_camlight(mm, dd)  # the cameras (the wrist camera moves with the hand)
                dd.qpos[:] = q
                out.append(read(e))
        finally:
            for b, (pos, quat) in saved.items():
                m.body_pos[b], m.body_quat[b] = pos, quat
            sim.forward()
        return out

    def observations(self, rec: DemoRecord, vector: str = "state") -> np.ndarray:
        """(T, dim) float32: the env's ``state()`` (or ``proprio()``) at each recorded state."""
        e = self.env(rec.task_id)
        read = (lambda env: env.proprio()) if vector == "proprio" else (lambda env: env.state())
        return np.stack(self._replay(rec, e, read)).astype(np.float32)

    def frames(self, rec: DemoRecord, cameras: tuple[str, ...], size: int) -> dict[str, np.ndarray]:
        """{camera: (T, size, size, 3) uint8 upright}: the suite's cameras rendered at each recorded state."""
        e = self.env(rec.task_id, cameras, size)
        got = self._replay(rec, e, lambda env: [env.render(c) for c in cameras])
        return {c: np.stack([g[i] for g in got]) for i, c in enumerate(cameras)}


def _episodes(records: Iterator[DemoRecord], suite, reconstructor: Reconstructor | None, per_task: int | None,
              vector: str = "state") -> Iterator[Episode]:
    counts: dict[str, int] = {}
    for rec in records:
        if per_task is not None and counts.get(rec.task_id, 0) >= per_task:
            continue
        counts[rec.task_id] = counts.get(rec.task_id, 0) + 1
        if vector == "proprio" and rec.proprio is not None:
            obs = rec.proprio  # the file's own proprioception
        elif vector == "proprio" and rec.states is None:
            raise DemoFileError(rec.source.split("::")[0], f"{rec.source.split('::')[-1]}: neither proprioception "
                                f"(obs/ee_pos, ee_ori, gripper_states; observation.state) nor MuJoCo states")
        else:
            obs = reconstructor.observations(rec, vector)
        yield Episode(rec.task_id, obs, rec.actions, True, source=rec.source)


def iter_libero_hdf5(paths, suite, task_id: str | None = None, per_task: int | None = None,
                     reconstructor: Reconstructor | None = None, vector: str = "state") -> Iterator[Episode]:
    """Episodes with the observation vector ``vector`` from LIBERO HDF5 files (streamed; the suite state,
    or proprioception a file lacks, is rebuilt in the simulator: needs LIBERO)."""
    rc = reconstructor or Reconstructor(suite)
    recs = iter_libero_hdf5_records(paths, suite, task_id, need_states=vector == "state")
    yield from _episodes(recs, suite, rc, per_task, vector)


def iter_lerobot(folder, suite, task_id: str | None = None, per_task: int | None = None, state_key: str | None = None,
                 obs: str = "suite", reconstructor: Reconstructor | None = None, vector: str | None = None
                 ) -> Iterator[Episode]:
    """Episodes from a LeRobot-format folder (streamed). ``vector`` "state" rebuilds the suite's state
    from a MuJoCo-state column (needs LIBERO); "proprio" takes the 8-d ``observation.state``.
    ``obs="native"`` is ``vector="proprio"``."""
    vector = vector or ("proprio" if obs == "native" else "state")
    recs = iter_lerobot_records(folder, suite, task_id, state_key, "suite" if vector == "state" else "native")
    rc = reconstructor or Reconstructor(suite)
    yield from _episodes(recs, suite, rc, per_task, vector)


class RecordedFrames:
    """``frames(episode) -> {camera: (T, size, size, 3) uint8 upright}`` for the episodes ``load_demos``
    read from ``source``, called in their order (one pass over the files, one demo's frames in memory).
    A camera the file holds at ``size`` x ``size`` is read from it (``upright``: HDF5 flipped back, LeRobot
    turned back); otherwise it is rendered from the demo's MuJoCo states at ``size`` (``Reconstructor``,
    what LIBERO's dataset regeneration script does), and a demo with neither is a ``DemoFileError``
    naming the file, the frames' size and the fixes. ``rendered`` counts the demos rendered from states."""

    def __init__(self, source, layout: str, suite, cameras: tuple[str, ...], size: int,
                 reconstructor: Reconstructor | None = None):
        layout, files = demo_files(source, layout)
        self.suite, self.cameras, self.size = suite, tuple(cameras), int(size)
        self.rc = reconstructor or Reconstructor(suite)
        self.rendered = 0
        self._it = (iter_lerobot_records(Path(source), suite, obs="native", frames=True) if layout == "lerobot"
                    else iter_libero_hdf5_records(files, suite, need_states=False))

    @staticmethod
    def _where(source: str) -> tuple[str, str]:
        """(file name, demo) of a source: the demo cache is content-addressed, so its episodes may have been
        read from the same files under another folder; records and episodes come in the same order."""
        path, _, where = str(source).rpartition("::")
        return Path(path).name, where

    def __call__(self, episode: Episode) -> dict[str, np.ndarray]:
        want = self._where(episode.source)
        for rec in self._it:
            if self._where(rec.source) == want:
                break
        else:
            raise DemoFileError(str(episode.source).split("::")[0], f"{episode.source}: not found again in the files "
                                                                    f"(they changed while being read?)")
        want = (len(rec.actions), self.size, self.size, 3)
        have = [c for c in self.cameras if rec.frame_shapes.get(c) == want]
        out = rec.load_frames(have) if have else {}
        rest = [c for c in self.cameras if c not in out]
        if rest:
            if rec.states is None:
                path, where = rec.source.split("::")[0], rec.source.split("::")[-1]
                shp = {c: rec.frame_shapes[c][1:3] for c in rest if c in rec.frame_shapes}
                what = (f"holds {', '.join(f'{c} at {h}x{w}' for c, (h, w) in shp.items())}" if shp
                        else f"holds no {'/'.join(rest)} frames")
                sizes = sorted({h for h, w in shp.values() if h == w})
                fix = f"set obs.image_size={sizes[0]}" if sizes else "name the cameras it holds in obs.cameras"
                raise DemoFileError(path, f"{where}: {what} and no MuJoCo states to render {self.size}x{self.size} "
                                          f"frames from: {fix}")
            out.update(self.rc.frames(rec, tuple(rest), self.size))
            self.rendered += 1
        return {c: out[c] for c in self.cameras}

    def close(self) -> None:
        self._it.close()


def is_pattern(source) -> bool:
    """Whether ``source`` is a glob pattern (``*``, ``?`` or ``[``) rather than one path (a path that
    exists is a path, whatever its characters)."""
    return isinstance(source, str) and bool(re.search(r"[*?\[]", source)) and not Path(source).exists()


def demo_files(source, layout: str | None = None) -> tuple[str, list[Path]]:
    """(layout, files): what ``load_demos(source)`` reads, in reading order. ``source`` is an HDF5 file, a
    folder of ``*.hdf5`` files, a glob pattern of either (``/data/libero_goal/*_demo.hdf5``) or a LeRobot
    folder (``meta/info.json``, ``meta/tasks.*``, ``data/**/*.parquet``); ``layout`` "hdf5" or "lerobot" is
    guessed from ``meta/info.json``. A source with nothing to read is a ``DemoFileError``."""
    if is_pattern(source):
        matches = sorted(Path(m) for m in glob.glob(source, recursive=True))
        if not matches:
            raise DemoFileError(source, "no file or folder matches this pattern")
        if (layout or "hdf5") != "hdf5":
            raise DemoFileError(source, "a pattern selects HDF5 files; give a LeRobot folder as one path")
        layout, files = "hdf5", _expand(matches, "*.hdf5")
    else:
        p = Path(source)
        layout = layout or ("lerobot" if (p / "meta" / "info.json").is_file() else "hdf5")
        if layout == "lerobot":
            meta = [p / "meta" / n for n in ("info.json", "tasks.jsonl", "tasks.parquet") if (p / "meta" / n).is_file()]
            files = meta + sorted((p / "data").glob("**/*.parquet"))
        else:
            files = _expand(p, "*.hdf5")
    if layout not in ("hdf5", "lerobot"):
        raise ValueError(f"unknown layout {layout!r} (hdf5, lerobot)")
    if not files:
        raise DemoFileError(source, "no *.hdf5 files and no meta/info.json: neither LIBERO HDF5 demos nor a "
                                    "LeRobot folder")
    return layout, files


def load_demos(source, suite, per_task: int | None = None, layout: str | None = None, vector: str = "state"
               ) -> list[Episode]:
    """All episodes of ``source`` (an HDF5 file, a folder or glob pattern of them, or a LeRobot folder;
    ``layout`` "hdf5" or "lerobot", guessed from ``meta/info.json``; ``demo_files``), at most ``per_task``
    of each task, with the observation vector ``vector`` ("state": the suite's, rebuilt in the simulator;
    "proprio": LIBERO's 8-d proprioception from the files)."""
    layout, files = demo_files(source, layout)
    if layout == "lerobot":
        return list(iter_lerobot(Path(source), suite, per_task=per_task, vector=vector))
    return list(iter_libero_hdf5(files, suite, per_task=per_task, vector=vector))
