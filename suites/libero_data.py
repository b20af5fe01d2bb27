"""Recorded LIBERO demonstrations -> harness ``Episode``s (docs/suites-libero.md, "Recorded demonstrations").

Two layouts, both streamed one episode at a time (a suite's files are never loaded whole):

* **LIBERO HDF5** (upstream ``{task}_demo.hdf5``): ``data`` with attrs ``problem_info`` (JSON, the
  BDDL ``language_instruction``), ``bddl_file_name``; ``data/demo_N`` with ``actions`` (T, 7),
  ``states`` (T, 1 + nq + nv: the flattened MuJoCo state, LIBERO's init-state layout), ``obs/...``
  and the attr ``model_file`` (the MJCF the demo ran in). ``iter_libero_hdf5``.
* **LeRobot** (a local folder: ``meta/info.json``, ``meta/tasks.jsonl`` or ``meta/tasks.parquet``,
  ``data/chunk-*/*.parquet``; v2 one file per episode, v3 several) with columns ``action`` (7),
  ``episode_index``, ``frame_index``, ``task_index`` and a flattened MuJoCo state column
  (``observation.environment_state``, or ``states``). ``iter_lerobot``. Read with pyarrow only.

The harness's LIBERO observation (``LiberoEnv.state``: proprio + object, fixture and fixture-joint
poses) is **reconstructed in the simulator**: for each step the recorded MuJoCo state is loaded into a
kept env of the task (``set_state_from_flattened`` + forward, what LIBERO's ``set_init_state`` does) and
``env.state()`` is read. Fixture poses are not part of a MuJoCo state (LIBERO places fixtures by moving
their bodies): they are taken from the demo's ``model_file`` where there is one, else the env's own
(seed 0, init state 0) are used (``Reconstructor``). The published LeRobot LIBERO sets carry only an 8-d
eef/gripper ``observation.state`` and images, no MuJoCo state: the harness state cannot be rebuilt
from them, and ``iter_lerobot`` says so (``obs="native"`` yields that 8-d state instead, for policies
with their own observation).

Every problem with a file is a ``DemoFileError`` whose one-line message names the file and the problem
(unreadable file, missing key, wrong action or state size, a task that is not the suite's or not the
one asked for, non-finite values).

Images (not part of ``Episode``): HDF5 files hold the raw OpenGL buffer (upside down: ``img[::-1]``
makes it upright, the harness's convention), LeRobot sets hold it turned 180 degrees
(``img[:, ::-1]``); ``upright``.
"""
from __future__ import annotations

import glob
import json
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .base import Episode

STATE_COLUMNS = ("observation.environment_state", "states", "observation.states.sim_state")
LEROBOT_REQUIRED = ("action", "episode_index", "frame_index", "task_index")


class DemoFileError(ValueError):
    """A demonstration file that cannot be used: the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), " ".join(str(problem).split())
        super().__init__(f"{self.path}: {self.problem}")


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
    """Each task's BDDL ``:language`` (what upstream HDF5 ``problem_info`` holds; it differs from the
    benchmark instruction for some tasks, e.g. "open the middle layer of the drawer"). Empty without LIBERO."""
    cache = getattr(suite, "_bddl_language_cache", None)
    if cache is not None:
        return cache
    out: dict[str, str] = {}
    try:
        from .libero import setup_libero

        setup_libero()
        from libero.libero import get_libero_path

        folder = Path(get_libero_path("bddl_files")) / suite.benchmark
        for tid in suite.task_ids:
            f = folder / f"{tid}.bddl"
            if f.is_file():
                m = re.search(r"\(:language\s+([^)]*)\)", f.read_text())
                if m:
                    out[tid] = m.group(1)
    except ImportError:
        pass
    suite._bddl_language_cache = out
    return out


# ---- raw records (no simulator) ----------------------------------------------------------------------
@dataclass
class DemoRecord:
    """One recorded demonstration as read from a file, checked for shape but not yet turned into the
    suite's observation: actions (T, 7), MuJoCo states (T, D) or None, fixture poses from the model file."""

    task_id: str
    actions: np.ndarray
    states: np.ndarray | None
    source: str  # "file::demo_N" or "folder::episode N"
    model_xml: str | None = None  # the demo's MJCF (HDF5 ``model_file``): where its fixtures stood
    native_obs: np.ndarray | None = None  # the file's own low-dim state (LeRobot observation.state)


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


def iter_libero_hdf5_records(paths, suite, task_id: str | None = None) -> Iterator[DemoRecord]:
    """Stream ``DemoRecord``s from LIBERO HDF5 files (one path, a folder of ``*.hdf5`` or a list), one demo
    in memory at a time. The task comes from the file (``bddl_file_name``, the file name, or
    ``problem_info``'s language); ``task_id`` (optional) must agree with it."""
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
                if "states" not in g:
                    raise DemoFileError(path, f"missing '{where}/states' (the MuJoCo states the suite's "
                                              f"observation is rebuilt from)")
                actions = _check_actions(path, where, g["actions"][()], suite)
                states = np.asarray(g["states"][()], dtype=np.float64)
                if states.ndim != 2 or len(states) != len(actions):
                    raise DemoFileError(path, f"{where}: states {states.shape} do not match actions {actions.shape}")
                if not np.all(np.isfinite(states)):
                    raise DemoFileError(path, f"{where}: non-finite states")
                xml = _str(g.attrs["model_file"]) if "model_file" in g.attrs else None
                yield DemoRecord(found, actions, states, f"{path}::{k}", model_xml=xml)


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


def iter_lerobot_records(folder, suite, task_id: str | None = None, state_key: str | None = None,
                         obs: str = "suite", batch_rows: int = 4096) -> Iterator[DemoRecord]:
    """Stream ``DemoRecord``s from a LeRobot-format folder, one episode in memory at a time (parquet
    files read in row batches; an episode's rows must be contiguous, as LeRobot writes them). ``obs="suite"``
    needs a MuJoCo-state column (``state_key`` or the first of ``STATE_COLUMNS``); ``obs="native"`` keeps
    the dataset's ``observation.state`` instead."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as papq
    except ImportError as e:
        raise ImportError("reading LeRobot folders needs pyarrow: pip install pyarrow") from e
    bad = (pa.ArrowException, OSError, ValueError)  # what pyarrow raises for a corrupt or truncated file
    root = Path(folder)
    if not root.is_dir():
        raise DemoFileError(root, "no such folder")
    _info, tasks = _lerobot_meta(root)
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
        if obs == "suite":
            key = state_key or next((c for c in STATE_COLUMNS if c in names), None)
            if key is None or key not in names:
                raise DemoFileError(path, f"no MuJoCo-state column ({state_key or ' / '.join(STATE_COLUMNS)}): the "
                                          f"harness state cannot be rebuilt from observation.state and images "
                                          f"alone (record the sim state, or pass obs='native')")
        else:
            key = "observation.state"
            if key not in names:
                raise DemoFileError(path, "missing column 'observation.state'")
        width = _col_width(path, pf.schema_arrow.field("action"), "action")
        if width not in (-1, suite.action_dim):
            raise DemoFileError(path, f"column 'action' has {width} values, {suite.name} needs {suite.action_dim}")
        cols = ["episode_index", "frame_index", "task_index", "action", key]
        cur: dict | None = None
        try:
            batches = pf.iter_batches(batch_size=batch_rows, columns=cols)
            for batch in batches:
                d = batch.to_pydict()
                for ep, fr, ti, act, st in zip(*(d[c] for c in cols)):
                    if cur is None or ep != cur["ep"]:
                        if cur is not None:
                            yield _lerobot_record(path, cur, suite, tasks, task_id, obs)
                        cur = {"ep": ep, "task": ti, "frames": [], "a": [], "s": []}
                    if ti != cur["task"]:
                        raise DemoFileError(path, f"episode {ep} changes task_index ({cur['task']} -> {ti})")
                    cur["frames"].append(fr)
                    cur["a"].append(act)
                    cur["s"].append(st)
        except DemoFileError:
            raise
        except bad as e:  # a truncated or corrupt row group
            raise DemoFileError(path, f"cannot read rows ({type(e).__name__}: {e})") from None
        if cur is not None:
            yield _lerobot_record(path, cur, suite, tasks, task_id, obs)


def _lerobot_record(path, cur: dict, suite, tasks: dict[int, str], task_id, obs: str) -> DemoRecord:
    ep = cur["ep"]
    where = f"episode {ep}"
    if cur["frames"] != list(range(len(cur["frames"]))):
        raise DemoFileError(path, f"{where}: frame_index is not 0..{len(cur['frames']) - 1} in order")
    text = tasks.get(int(cur["task"]))
    if text is None:
        raise DemoFileError(path, f"{where}: task_index {cur['task']} is not in meta/tasks")
    found = match_task(suite, language=text)
    if found is None:
        raise DemoFileError(path, f"{where}: task {text!r} is not a task of {suite.name}")
    if task_id is not None and found != task_id:
        raise DemoFileError(path, f"{where}: holds {found!r}, not the requested {task_id!r}")
    try:
        actions = np.asarray(cur["a"], dtype=np.float64)
    except ValueError:
        raise DemoFileError(path, f"{where}: ragged action rows") from None
    actions = _check_actions(path, where, actions, suite)
    try:
        st = np.asarray(cur["s"], dtype=np.float64)
    except (ValueError, TypeError):
        raise DemoFileError(path, f"{where}: ragged or missing state rows") from None
    if st.ndim != 2 or not np.all(np.isfinite(st)):
        raise DemoFileError(path, f"{where}: state column is not a finite (T, D) array")
    src = f"{path}::episode {ep}"
    if obs == "native":
        return DemoRecord(found, actions, None, src, native_obs=st.astype(np.float32))
    return DemoRecord(found, actions, st, src)


# ---- the suite's observation --------------------------------------------------------------------------
class Reconstructor:
    """Rebuilds ``LiberoEnv.state()`` from recorded MuJoCo states; keeps one env per task (never rebuilt).

    ``lag`` (default): robosuite does not recompute positions after its physics steps, so a live env's
    body and site poses (eef, objects, fixtures) are those of one 2 ms physics step before the joint
    positions it reports. The reconstruction does the same: poses from the state's joint positions
    stepped back by one physics step (``mj_integratePos`` with -dt, exact for MuJoCo's Euler and implicit
    integrators), joint entries from the state itself. With ``lag=False`` the poses are the state's own
    forward kinematics (they differ from a live observation by up to ~2 mm where things move)."""

    def __init__(self, suite, lag: bool = True):
        self.suite, self.lag = suite, lag
        self.envs: dict[str, object] = {}

    def env(self, task_id: str):
        if task_id not in self.envs:
            e = self.suite.make_env(task_id)
            e.reset(seed=0, options={"init_index": 0})
            self.envs[task_id] = e
        return self.envs[task_id]

    def fixture_bodies(self, task_id: str) -> list[str]:
        e = self.env(task_id)
        m = e.raw.sim.model
        return [m.body_id2name(b) for b in e._fix_bodies]

    def observations(self, rec: DemoRecord) -> np.ndarray:
        e = self.env(rec.task_id)
        sim = e.raw.sim
        m = sim.model
        size = len(e.libero.get_sim_state())
        if rec.states.shape[1] != size:
            raise DemoFileError(rec.source.split("::")[0], f"{rec.source.split('::')[-1]}: states have "
                                f"{rec.states.shape[1]} values, {rec.task_id}'s MuJoCo state has {size} "
                                f"(another LIBERO version or task?)")
        saved = {}
        fixtures = fixture_poses_from_xml(rec.model_xml, self.fixture_bodies(rec.task_id)) if rec.model_xml else {}
        for name, (pos, quat) in fixtures.items():
            b = m.body_name2id(name)
            saved[b] = (m.body_pos[b].copy(), m.body_quat[b].copy())
            m.body_pos[b], m.body_quat[b] = pos, quat
        try:
            import mujoco

            mm, dd = m._model, sim.data._data
            dt = float(mm.opt.timestep)
            out = np.empty((len(rec.states), self.suite.obs_dim), np.float32)
            for t, s in enumerate(rec.states):
                sim.set_state_from_flattened(s)
                q = dd.qpos.copy()
                if self.lag:  # the positions of one physics step earlier, as a live env reports them
                    mujoco.mj_integratePos(mm, dd.qpos, dd.qvel, -dt)
                mujoco.mj_kinematics(mm, dd)
                dd.qpos[:] = q
                out[t] = e.state()
        finally:
            for b, (pos, quat) in saved.items():
                m.body_pos[b], m.body_quat[b] = pos, quat
            sim.forward()
        return out


def _episodes(records: Iterator[DemoRecord], suite, reconstructor: Reconstructor | None, per_task: int | None
              ) -> Iterator[Episode]:
    counts: dict[str, int] = {}
    for rec in records:
        if per_task is not None and counts.get(rec.task_id, 0) >= per_task:
            continue
        counts[rec.task_id] = counts.get(rec.task_id, 0) + 1
        if rec.native_obs is not None:
            yield Episode(rec.task_id, rec.native_obs, rec.actions, True)
            continue
        obs = reconstructor.observations(rec)
        yield Episode(rec.task_id, obs, rec.actions, True)


def iter_libero_hdf5(paths, suite, task_id: str | None = None, per_task: int | None = None,
                     reconstructor: Reconstructor | None = None) -> Iterator[Episode]:
    """Episodes with the suite's state observation from LIBERO HDF5 files (streamed; needs LIBERO)."""
    rc = reconstructor or Reconstructor(suite)
    yield from _episodes(iter_libero_hdf5_records(paths, suite, task_id), suite, rc, per_task)


def iter_lerobot(folder, suite, task_id: str | None = None, per_task: int | None = None, state_key: str | None = None,
                 obs: str = "suite", reconstructor: Reconstructor | None = None) -> Iterator[Episode]:
    """Episodes from a LeRobot-format folder (streamed). ``obs="suite"`` rebuilds the suite's state from a
    MuJoCo-state column (needs LIBERO); ``obs="native"`` yields the dataset's ``observation.state``."""
    recs = iter_lerobot_records(folder, suite, task_id, state_key, obs)
    rc = reconstructor or (Reconstructor(suite) if obs == "suite" else None)
    yield from _episodes(recs, suite, rc, per_task)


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


def load_demos(source, suite, per_task: int | None = None, layout: str | None = None) -> list[Episode]:
    """All episodes of ``source`` (an HDF5 file, a folder or glob pattern of them, or a LeRobot folder;
    ``layout`` "hdf5" or "lerobot", guessed from ``meta/info.json``; ``demo_files``), at most ``per_task``
    of each task."""
    layout, files = demo_files(source, layout)
    if layout == "lerobot":
        return list(iter_lerobot(Path(source), suite, per_task=per_task))
    return list(iter_libero_hdf5(files, suite, per_task=per_task))
