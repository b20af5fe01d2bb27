"""Recordings and videos of evaluation episodes (``harness eval --record N --video N``).

For the first N episodes of each task, the episode is run again in this process, in its evaluation
group when ``eval.batch_envs`` > 1, with an observer (``evaluator.run_group(observers=...)``) that
changes nothing of it: its row must equal the row
already in ``episodes.csv`` (timing aside), which is checked, so a recording can never alter or
misreport a result. Written under the evaluation's folder:

* ``recordings/<task>-ep<e>-<outcome>.rrd``: a rerun recording opening laid out (a blueprint): the
  camera frames when the suite renders, the state, every executed action against the predicted
  chunks, and, for methods that expose it through ``Method.trace_chunk`` (VQActFlow), the code
  probabilities (L x K) at every Euler step of every plan, their entropy, lambda(t) when the critic
  is on, what CFG changed (guided minus conditional probabilities), the critic's score, the chosen
  codes; the outcome and the episode row;
* ``videos/<task>-ep<e>-<outcome>.mp4`` (imageio with ffmpeg from its wheel) and one
  ``videos/contact-sheet.png``: first and last frame of every recorded episode, tagged success or
  failure.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.stages.evaluator import COLUMNS, TIMING_COLUMNS

EPISODE_COLUMNS = [c for c in COLUMNS if c not in TIMING_COLUMNS]
EXTRA = "record"


def _need(module: str, what: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs the '{EXTRA}' extra: pip install -c constraints-cpu.txt -e '.[{EXTRA}]' "
                          f"({exc})") from exc


class Recorder:
    """The observer of one episode: collects frames, logs a rerun recording as the episode runs."""

    def __init__(self, path_rrd: Path | None, frames: bool, task: str, episode: int, method: str, blueprint: bool = True):
        self.frames: list[np.ndarray] = []
        self.want_frames = frames
        self.rec = None
        self.n_plans = 0
        if path_rrd is not None:
            rr = _need("rerun", "--record")
            import rerun.blueprint as rrb

            self.rr = rr
            self.rec = rr.RecordingStream("vqactflow-harness", recording_id=f"{method}-{task}-ep{episode}")
            path_rrd.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(path_rrd))
            if blueprint:
                self.rec.send_blueprint(rrb.Blueprint(
                    rrb.Horizontal(
                        rrb.Vertical(rrb.Spatial2DView(origin="env/camera", name="camera"),
                                     rrb.TimeSeriesView(origin="action", name="actions: executed vs predicted")),
                        rrb.Vertical(rrb.TensorView(origin="policy/code_probs", name="code preference (Euler step x code)"),
                                     rrb.TimeSeriesView(origin="policy/scalars", name="entropy, lambda(t), critic score")),
                        rrb.TextDocumentView(origin="episode", name="episode row"),
                    ), collapse_panels=True))

    # ---- the observer interface (evaluator.run_group) ----------------------------------------------
    def reset(self, env, obs, info) -> None:
        self._frame(env, 0)
        self._state(0, obs)

    def plan(self, step: int, chunk: np.ndarray, trace: dict) -> None:
        k = self.n_plans
        self.n_plans += 1
        if self.rec is None:
            return
        rr, rec = self.rr, self.rec
        rec.set_time("step", sequence=step)
        rec.set_time("plan", sequence=k)
        rec.log("policy/predicted_chunk", rr.Tensor(chunk, dim_names=["horizon", "action"]))
        for h in range(len(chunk)):  # the predicted chunk on the step timeline, beside the executed actions
            rec.set_time("step", sequence=step + h)
            for j, v in enumerate(chunk[h]):
                rec.log(f"action/predicted/plan{k}/a{j}", rr.Scalars(float(v)))
        rec.set_time("step", sequence=step)
        if "probs" in trace:
            probs = trace["probs"]  # (N, L, K)
            rec.log("policy/code_probs", rr.Tensor(probs, dim_names=["euler_step", "position", "code"]))
            if "cond" in trace and not np.array_equal(trace["cond"], trace.get("cfg", trace["cond"])):
                rec.log("policy/cfg_change", rr.Tensor(trace["cfg"] - trace["cond"],
                                                       dim_names=["euler_step", "position", "code"]))
            rec.log("policy/codes", rr.Tensor(trace["codes"], dim_names=["position"]))
            for n in range(probs.shape[0]):
                rec.set_time("euler_step", sequence=k * probs.shape[0] + n)
                for l in range(probs.shape[1]):
                    rec.log(f"policy/scalars/entropy/pos{l}", rr.Scalars(float(trace["entropy"][n, l])))
                    if "lambda" in trace:
                        rec.log(f"policy/scalars/lambda/pos{l}", rr.Scalars(float(trace["lambda"][n, l])))
                if "critic_score" in trace:
                    rec.log("policy/scalars/critic_score", rr.Scalars(float(trace["critic_score"][n])))
            rec.reset_time()

    def step(self, step: int, env, obs, action, info) -> None:
        self._frame(env, step)
        self._state(step, obs)
        if self.rec is not None:
            for j, v in enumerate(np.asarray(action)):
                self.rec.log(f"action/executed/a{j}", self.rr.Scalars(float(v)))
            self.rec.log("env/success", self.rr.Scalars(float(bool(info.get("success")))))

    # ---- helpers -------------------------------------------------------------------------------------
    def _frame(self, env, step: int) -> None:
        render = getattr(env, "render", None)
        if not (self.want_frames or self.rec is not None) or render is None:
            return
        try:
            img = render()
        except (NotImplementedError, TypeError):
            return
        if img is None:
            return
        img = np.asarray(img)
        if self.want_frames:
            self.frames.append(img)
        if self.rec is not None:
            self.rec.set_time("step", sequence=step)
            self.rec.log("env/camera", self.rr.Image(img))

    def _state(self, step: int, obs) -> None:
        if self.rec is not None:
            state = obs["state"] if isinstance(obs, dict) else obs
            self.rec.set_time("step", sequence=step)
            self.rec.log("env/state", self.rr.Tensor(np.asarray(state, dtype=np.float32), dim_names=["feature"]))

    def finish(self, row: dict) -> None:
        if self.rec is None:
            return
        text = "\n".join(f"| {k} | {row.get(k, '')} |" for k in EPISODE_COLUMNS)
        self.rec.reset_time()
        self.rec.log("episode/row", self.rr.TextDocument(f"| column | value |\n|---|---|\n{text}\n",
                                                         media_type="text/markdown"))
        self.rec.log("episode/outcome", self.rr.TextDocument(row["outcome"]))
        self.rec.flush()
        self.rec.disconnect()


def _write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    _need("imageio_ffmpeg", "--video")
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    with imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1,
                            ffmpeg_log_level="error") as w:
        for f in frames:
            w.append_data(f)
    tmp.replace(path)
    return path


def _contact_sheet(path: Path, items: list[tuple[str, np.ndarray, np.ndarray, bool]]) -> Path:
    """First / last frames of every recorded episode in a grid, framed green (success) or red."""
    from matplotlib.figure import Figure

    from harness.protocol import store

    n = len(items)
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.2 * cols, 1.9 * rows), layout="constrained")
    for i, (name, first, last, ok) in enumerate(items):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.imshow(np.concatenate([first, np.full((first.shape[0], 2, 3), 255, np.uint8), last], axis=1))
        ax.set_xticks([]), ax.set_yticks([])
        for s in ax.spines.values():
            s.set_edgecolor("#2ca02c" if ok else "#d62728")
            s.set_linewidth(3)
        ax.set_title(f"{name}: {'success' if ok else 'failure'}", fontsize=7)
    return store.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))


def record(run_dir: Path, cfg, eval_dir: Path, n_record: int, n_video: int, critic_dir: Path | None = None,
           progress: bool = True) -> list[Path]:
    """Recordings of the first ``n_record`` and videos of the first ``n_video`` episodes of each task
    of the finished evaluation in ``eval_dir``; returns the files written (existing ones are kept)."""
    from tqdm import tqdm

    from harness.stages import evaluator
    from harness.stages.evaluator import _init_worker, guidance_arguments, read_rows

    rows = {(r["task"], int(r["episode"])): r for r in read_rows(eval_dir / "episodes.csv")}
    if not rows:
        raise FileNotFoundError(f"no episodes in {eval_dir / 'episodes.csv'}: evaluate first")
    ev = cfg.eval
    guidance_args = guidance_arguments(ev)
    starts = None
    if ev.starts in ("train", "val"):  # replayed from the starts it ran from (else its rows would differ)
        from harness.stages.pipeline import load_policy, training_starts

        starts = training_starts(load_policy(Path(run_dir)).cfg, Path(run_dir).parents[3], ev.starts)
    _init_worker(str(run_dir), guidance_args, ev.threads, str(critic_dir) if critic_dir and ev.critic_lambda > 0 else None,
                 ev.device, ev.autocast, starts, ev.starts)
    suite, method = evaluator._W["suite"], evaluator._W["policy"].cfg.method
    n = max(n_record, n_video)
    wanted = {(t, e) for t in suite.task_ids for e in range(n) if (t, e) in rows}
    # With eval.batch_envs > 1 an episode is replayed in its evaluation group, so its row is reproduced.
    groups = [g for rnd in evaluator.eval_rounds(suite.task_ids, ev) for g in rnd if wanted & set(g)]
    written, sheet = [], []
    try:
        for group in tqdm(groups, desc="recording", disable=not progress, leave=False):
            todo = {}
            for task, e in group:
                stem = f"{task}-ep{e}-{rows[(task, e)]['outcome']}" if (task, e) in rows else ""
                rrd, mp4 = eval_dir / "recordings" / f"{stem}.rrd", eval_dir / "videos" / f"{stem}.mp4"
                want_rrd, want_video = e < n_record, e < n_video
                if (task, e) in wanted and ((want_rrd and not rrd.exists()) or (want_video and not mp4.exists())):
                    todo[(task, e)] = (Recorder(rrd if want_rrd else None, want_video, task, e, method), rrd, mp4,
                                       want_rrd, want_video)
            if not todo:
                continue
            first = rows[next(iter(todo))]
            base = {k: first[k] for k in ("suite", "suite_version", "method", "cfg_weight", "critic_lambda",
                                          "K", "train_seed", "train_key", "eval_key", "fingerprint")}
            observers = [todo[j][0] if j in todo else None for j in group]
            got_rows = evaluator.run_group(group, ev.n_exec, ev.temporal_ensemble, ev.seed, base, observers)
            for job, row in zip(group, got_rows):
                if job not in todo:
                    continue
                obs, rrd, mp4, want_rrd, want_video = todo[job]
                task, e = job
                obs.finish(row)
                want = {k: str(v) for k, v in rows[job].items() if k in EPISODE_COLUMNS}
                got = {k: str(row.get(k, "")) for k in want}
                if want != got:
                    diff = {k: (want[k], got[k]) for k in want if want[k] != got[k]}
                    raise RuntimeError(f"recording {task} episode {e} gave another row than "
                                       f"{eval_dir / 'episodes.csv'}: {diff}")
                if want_rrd:
                    written.append(rrd)
                if want_video and obs.frames:
                    written.append(_write_video(mp4, obs.frames, fps=min(30.0, 1.0 / suite.control_dt)))
                    sheet.append((f"{task} ep{e}", obs.frames[0], obs.frames[-1], row["outcome"] == "success"))
    finally:
        for env in evaluator._W.get("envs", {}).values():
            env.close()
        evaluator._W.clear()
    if sheet:
        written.append(_contact_sheet(eval_dir / "videos" / "contact-sheet.png", sheet))
    return written


def read_rrd(path: Path) -> dict[str, int]:
    """{entity path: rows} of a recording, read with rerun's own reader (tests, docs)."""
    _need("rerun", "reading a recording")
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        out[str(chunk.entity_path)] = out.get(str(chunk.entity_path), 0) + chunk.num_rows
    return out
