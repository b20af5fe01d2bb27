"""Run configuration: frozen dataclasses read from TOML (stdlib ``tomllib``).

Every field carries a one-line help string. An unknown key or a wrongly typed value is a one-line
``ConfigError`` naming the key and the valid choices. ``--set a.b=v`` overrides any field. The
resolved config is saved as JSON beside every result and is the preimage of the run's key.

Choices the paper leaves open (H, d_e, Euler steps, p_drop, training steps, ...) are defaults here
and in ``harness/presets/*.toml``; ``docs/protocol.md`` explains each.
"""
from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

PROTOCOL_VERSION = "2"  # bump when the meaning of a config field or the training/eval protocol changes
# 2: thread counts in the keys (default 1), Discrete Policy predicts the endpoint, wrong_task needs an
#    unengaged target, NaN actions stop the run, fingerprints hash the data and its statistics. Image
#    observations ([obs], mode != "state") join the keys and the fingerprint only when used.


SEED_KEYS = ("train.seed", "tokenizer.seed", "critic.seed")  # one training seed sets all three (`--seeds`)


class ConfigError(ValueError):
    """A bad config key or value; the message is one line naming the key and the fix."""


def _f(default, help: str, choices: tuple | None = None, *, ge=None, gt=None, le=None, lt=None):
    """A config field: its default, one line of help, and its valid choices or range.

    Ranges are checked when a config is resolved, before any work (``ge``: >=, ``gt``: >, ``le``: <=,
    ``lt``: <); every float must also be finite."""
    return field(default=default, metadata={"help": help, "choices": choices, "ge": ge, "gt": gt, "le": le, "lt": lt})


setting = _f  # the public name, for the option dataclasses of methods (methods/<name>/options.py)


def describe_range(meta: dict) -> str:
    """The valid range of a field as text, e.g. ">= 1", "in (0, 1]" ('' when any value goes)."""
    if meta.get("choices"):
        return "one of " + ", ".join(map(str, meta["choices"]))
    lo = f"[{meta['ge']:g}" if meta.get("ge") is not None else (f"({meta['gt']:g}" if meta.get("gt") is not None else None)
    hi = f"{meta['le']:g}]" if meta.get("le") is not None else (f"{meta['lt']:g})" if meta.get("lt") is not None else None)
    if lo and hi:
        return f"in {lo}, {hi}"
    if lo:
        return (">= " if lo[0] == "[" else "> ") + lo[1:]
    if hi:
        return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
    return ""


def _check_range(key: str, value, meta: dict) -> None:
    import math

    if isinstance(value, float) and not math.isfinite(value):
        rng = describe_range(meta)
        raise ConfigError(f"{key}={value}: must be a finite number{' ' + rng if rng else ''}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    bad = ((meta.get("ge") is not None and value < meta["ge"]) or (meta.get("gt") is not None and value <= meta["gt"])
           or (meta.get("le") is not None and value > meta["le"]) or (meta.get("lt") is not None and value >= meta["lt"]))
    if bad:
        raise ConfigError(f"{key}={value}: must be {describe_range(meta)}")


@dataclass(frozen=True)
class DataConfig:
    suite: str = _f("pointmass-goal", "suite name (see `harness suites`); <suite>@covered or <suite>@id+id restricts it "
                                      "to the tasks with a scripted demonstrator or to the tasks named")
    n_demos: int = _f(25, "scripted-expert demonstrations per task (with data.demos: the most read per task)", ge=1)
    demo_seed: int = _f(0, "seed of the demonstration starts (disjoint from evaluation starts)", ge=0)
    horizon: int = _f(0, "action chunk length H in env steps (divisible by 2^S); 0 = the suite's (Suite.chunk: set "
                         "per suite in seconds of control, docs/protocol.md); the resolved value is in the keys", ge=0)
    val_every: int = _f(10, "every k-th demo of each task is held out for validation (0 = none)", ge=0)
    demo_noise: float = _f(0.0, "DART (Laskey et al. 2017): the scripted demonstrator's executed action gets Gaussian "
                                "noise of this std on its arm dimensions (action units, clipped to the action "
                                "range; grippers untouched) while the demo records the demonstrator's own action "
                                "at every visited state, so the demos show recoveries; 0 = off (docs/protocol.md). "
                                "Suites whose demonstrators are closed-loop only (Suite.demo_noise_dims); in the "
                                "data key and the demo cache name when set", ge=0.0)
    demo_noise_until: str = _f("end", "when data.demo_noise stops perturbing a demo: \"end\" = every step; "
                                      "\"engaged\" = until the task's target is first engaged (the evaluator's "
                                      "test: an object moved 2 cm, a fixture's joint a tenth of its range), so the "
                                      "approach is perturbed and the contact that follows (lifts, pushes, pulls) is "
                                      "not (LIBERO suites); in the data key and the demo cache name when not \"end\"",
                               ("end", "engaged"))
    demos: str = _f("", "recorded demonstrations instead of the suite's scripted experts (LIBERO suites only; "
                        "\"\" = scripted): a LIBERO HDF5 file, a folder of *.hdf5 files, a glob pattern of them "
                        "(quote it) or a LeRobot-format folder (meta/info.json, data/**/*.parquet; obs.mode=state needs "
                        "a MuJoCo-state column, image / proprio / image+proprio read its cameras and 8-d "
                        "observation.state); data.n_demos caps the demos read per task; only the tasks the files "
                        "cover are trained and evaluated; the path and a hash of the files' content join the data "
                        "key when set")


@dataclass(frozen=True)
class TextConfig:
    encoder: str = _f("minilm", "frozen text encoder", ("minilm", "clip-b32"))
    path: str = _f("", "local checkpoint folder for clip-b32 (HF CLIP format); minilm ships in its wheel")
    scale: str = _f("", "the instruction embeddings as the policy gets them: as encoded ('none'), or 'standard': "
                        "minus their mean over the suite's instructions, divided by the rms of what is left (what "
                        "tells the tasks apart, at unit scale); '' = the suite's choice (Suite.text_scale: "
                        "'standard' on robosuite-pick4, 'none' elsewhere); in the training key when not 'none'",
                    ("", "none", "standard"))


@dataclass(frozen=True)
class ObsConfig:
    mode: str = _f("state", "what the policy observes: the suite's state vector, camera images, or both "
                            "(images use one visual encoder shared by every method: methods/common/vision.py); "
                            "proprio and image+proprio: the suite's standard proprioception instead of its state "
                            "(LIBERO's 8-d eef position, axis-angle, gripper joints, as its recorded demos hold it)",
                   ("state", "image", "image+state", "proprio", "image+proprio"))
    features: str = _f("none", "features appended to the observation vector before normalisation: none, or "
                               "relative (each object's, fixture's or goal's position minus the hand's, on suites "
                               "that declare their positions: LIBERO, Metaworld; docs/protocol.md)",
                       ("none", "relative"))
    drop: str = _f("", "comma-separated blocks of the state vector the policy does not observe, by the names "
                       "the suite declares (Suite.state_blocks; LIBERO: arm_joints, the arm's seven joint angles, "
                       "which LIBERO's own proprioception leaves out); \"\" = the whole vector (docs/protocol.md)")
    cameras: str = _f("", "comma-separated camera names (\"\": the suite's default cameras)")
    image_size: int = _f(64, "square image side in pixels (rendered once per demo step, cached in HDF5)", ge=16)
    encoder: str = _f("conv", "image trunk: conv (small CNN, the cpu preset) or resnet18 (the paper's)",
                      ("conv", "resnet18"))
    tokens: int = _f(4, "image tokens per camera: the trunk's feature map average-pooled to a sqrt x sqrt grid "
                        "(a square number)", ge=1)
    aug_shift: int = _f(4, "random-shift augmentation (DrQ): pad by this many pixels and crop back, per sample, "
                           "training only, the same shifts for every method of a seed (0 = off); pixels at obs.image_size, so scale it "
                           "with the frame (4 at 64 px; 4 at 32 px broke the tiny pointmass image policy: tests/test_vision.py)", ge=0)


@dataclass(frozen=True)
class TokenizerConfig:
    codebook_size: int = _f(128, "codebook size K", ge=2)
    stages: int = _f(2, "stride-2 temporal downsampling stages S (L = H / 2^S)", ge=0)
    embed_dim: int = _f(32, "codebook embedding dimension d_e", ge=1)
    channels: int = _f(64, "hidden channels of the temporal CNN (a multiple of 8: GroupNorm(8, C))", ge=8)
    steps: int = _f(3000, "VQ-VAE training steps", ge=1)
    batch_size: int = _f(256, "VQ-VAE batch size", ge=1)
    lr: float = _f(1e-3, "VQ-VAE learning rate (AdamW, cosine)", gt=0.0)
    commitment: float = _f(0.25, "commitment loss weight beta", ge=0.0)
    ema_decay: float = _f(0.95, "EMA decay of the codebook", gt=0.0, lt=1.0)
    dead_code_ratio: float = _f(0.1, "a code whose EMA cluster size is below this fraction of the mean is replaced by a batch vector", ge=0.0)
    kmeans_init: bool = _f(True, "initialise the codebook by k-means on the first batch")
    seed: int = _f(0, "tokenizer training seed", ge=0)
    loss_scale: str = _f("none", "per-dimension weights of the reconstruction loss: none = every normalised "
                                 "action dimension alike; std = each divided by its standard deviation over the "
                                 "training chunks, so a binary gripper dimension does not outweigh the motion "
                                 "(docs/protocol.md, \"Tokenizer\"); part of the keys unless none", ("none", "std"))


@dataclass(frozen=True)
class ModelConfig:
    layers: int = _f(4, "DiT blocks", ge=1)
    d_model: int = _f(256, "DiT width", ge=1)
    heads: int = _f(4, "attention heads (must divide d_model)", ge=1)
    mlp_ratio: float = _f(4.0, "MLP hidden width / d_model", gt=0.0)
    dropout: float = _f(0.0, "dropout in attention and MLP", ge=0.0, lt=1.0)
    obs_tokens: int = _f(2, "context tokens the observation encoder emits", ge=1)


@dataclass(frozen=True)
class TrainConfig:
    steps: int = _f(3000, "optimiser steps", ge=1)
    batch_size: int = _f(128, "batch size", ge=1)
    lr: float = _f(3e-4, "peak learning rate (AdamW)", gt=0.0)
    weight_decay: float = _f(1e-4, "AdamW weight decay", ge=0.0)
    warmup: int = _f(200, "linear warm-up steps before the cosine decay", ge=0)
    grad_clip: float = _f(1.0, "gradient-norm clip (0 = off)", ge=0.0)
    seed: int = _f(0, "initialisation and batch-order seed", ge=0)
    cond_drop: float = _f(0.1, "probability that the language condition is replaced by the null embedding (CFG)", ge=0.0, le=1.0)
    threads: int = _f(1, "torch intra-op threads for training; part of the training key, because float "
                         "reductions (hence the weights) depend on it", ge=1)
    log_every: int = _f(50, "steps between rows of train.csv", ge=1)
    ckpt_every: int = _f(1000, "steps between resumable checkpoints", ge=1)
    keep_ckpt: bool = _f(False, "keep ckpt/last.pt (optimizer state, for resuming) after training finished; "
                                "off: the final weights suffice")
    device: str = _f("cpu", "torch device for training (cpu, cuda, cuda:1, ...); part of the training key unless cpu")
    autocast: str = _f("none", "mixed precision for training: none (fp32) or bf16 (torch.autocast); part of the key "
                               "unless none", ("none", "bf16"))
    fused_adamw: bool = _f(False, "AdamW as one fused kernel per parameter group (torch.optim.AdamW(fused=True)): "
                                  "1.1-1.3x faster training steps on CPU (bench/train_throughput.py), weights not "
                                  "bit-identical to the default; for the tokenizer, policy and critic; part of the "
                                  "keys when on")


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = _f(10, "evaluation episodes per task (and per training seed); with until_ci, the cap", ge=1)
    until_ci: float = _f(0.0, "sequential evaluation: add one episode per task at a time (fixed initial-state order) "
                              "until the anytime-valid 95 % interval of the success rate is at most this many "
                              "points either side, or eval.episodes is reached (0 = off: exactly eval.episodes)",
                         ge=0.0, lt=100.0)
    n_exec: int = _f(0, "actions executed from each predicted chunk before replanning; 0 = the suite's (Suite.chunk, "
                        "at most data.horizon); the resolved value is in the keys", ge=0)
    cfg_weight: float = _f(1.0, "classifier-free guidance weight w (1 = plain conditional, 0 = unconditional)", ge=0.0)
    critic_lambda: float = _f(0.0, "critic guidance lambda_max (0 = off)", ge=0.0)
    critic_step: str = _f("eq11", "critic update: eq11 = Eq. 11 as written (lambda times the raw tangent gradient); "
                                  "unit = the tangent gradient normalised to unit L2 norm per position, so lambda is "
                                  "the step length on the simplex (scale-free)", ("eq11", "unit"))
    euler_steps: int = _f(10, "Euler steps of the flow integration", ge=1)
    temperature: float = _f(1.0, "sampling temperature tau of the code logits (methods guided on logits: VQActFlow): "
                                 "p = softmax(h~ / tau) at every Euler step, after CFG and before the critic; 1 = the "
                                 "paper's sampler, below 1 sharpens p towards its mode; part of the evaluation key "
                                 "unless 1", gt=0.0)
    temporal_ensemble: float = _f(0.0, "temporal ensembling coefficient k (0 = off; needs n_exec = 1)", ge=0.0)
    workers: int = _f(1, "env worker processes (results do not depend on it)", ge=1)
    batch_envs: int = _f(1, "envs a worker steps in lockstep, one batched policy forward per plan (for GPUs); "
                            "episodes, initial states and noise do not depend on it, the float sums of a batched "
                            "forward can, so it is part of the evaluation key unless 1", ge=1)
    threads: int = _f(1, "torch threads per worker; part of the evaluation key", ge=1)
    seed: int = _f(0, "seed of the policy's sampling noise", ge=0)
    starts: str = _f("eval", "where episode e of a task starts: eval = the suite's evaluation starts; train = the "
                             "start of the task's e-th training demo (the training-start check: can the policy "
                             "reproduce what it was shown?); val = the start of its e-th held-out validation demo "
                             "(new starts from the demos' own distribution: does it generalise to them?); part of "
                             "the evaluation key unless eval",
                     ("eval", "train", "val"))
    device: str = _f("cpu", "torch device for the policy at evaluation; part of the evaluation key unless cpu "
                            "(the sampling noise is drawn on the CPU either way)")
    autocast: str = _f("none", "mixed precision at evaluation: none or bf16; part of the key unless none",
                       ("none", "bf16"))


@dataclass(frozen=True)
class CriticConfig:
    layers: int = _f(2, "critic transformer encoder layers", ge=1)
    d_model: int = _f(128, "critic width", ge=1)
    heads: int = _f(4, "critic attention heads (must divide critic.d_model)", ge=1)
    steps: int = _f(1500, "critic training steps (InfoNCE)", ge=1)
    batch_size: int = _f(64, "positives per batch (each with one negative of every kind)", ge=2)
    lr: float = _f(3e-4, "critic learning rate (AdamW, cosine)", gt=0.0)
    t_min: float = _f(0.2, "lowest flow time the critic inputs are noised to", ge=0.0, le=1.0)
    t_max: float = _f(1.0, "highest flow time the critic inputs are noised to", ge=0.0, le=1.0)
    replace_frac: float = _f(0.5, "fraction of positions changed by the random-code-replacement negative", gt=0.0, le=1.0)
    temperature: float = _f(1.0, "InfoNCE temperature", gt=0.0)
    seed: int = _f(0, "critic training seed", ge=0)


@dataclass(frozen=True)
class RunConfig:
    method: str = _f("vqactflow", "method name (see `harness methods`)")
    data: DataConfig = field(default_factory=DataConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    text: TextConfig = field(default_factory=TextConfig)
    tokenizer: TokenizerConfig = field(default_factory=TokenizerConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    methods: dict = field(default_factory=dict, metadata={"help": "per-method option tables [methods.<name>]"})

    # ---- derived views -----------------------------------------------------------------------------
    def method_options(self, options_cls=None):
        """The selected method's ``[methods.<name>]`` table, validated against its Options class."""
        raw = self.methods.get(self.method, {})
        if options_cls is None:
            if raw:
                raise ConfigError(f"methods.{self.method}: this method takes no options (got {', '.join(raw)})")
            return None
        return from_dict(options_cls, raw, f"methods.{self.method}")


# ---- (de)serialisation ------------------------------------------------------------------------------
def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp, key: str, meta: dict):
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    ok = (tp is bool and isinstance(value, bool)) or (
        tp is not bool and isinstance(value, tp) and not (tp is int and isinstance(value, bool))
    )
    if not ok:
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
    choices = meta.get("choices")
    if choices and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(str, choices))}")
    _check_range(key, value, meta)
    return value


def from_dict(cls, data: dict, prefix: str = ""):
    """Build dataclass ``cls`` from a nested dict, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        key = sorted(unknown)[0]
        import difflib

        close = difflib.get_close_matches(key, fields, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            f"{prefix + '.' if prefix else ''}{key}: unknown key{hint}; valid keys: {', '.join(fields)}"
        )
    kwargs = {}
    for name, value in data.items():
        tp = hints[name]
        key = f"{prefix}.{name}" if prefix else name
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, value, key)
        elif tp is dict or typing.get_origin(tp) is dict:
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a table, got {value!r}")
            kwargs[name] = value
        else:
            kwargs[name] = _coerce(value, tp, key, fields[name].metadata)
    return cls(**kwargs)


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b=v`` → (["a", "b"], v) with v read as a TOML value when it is one, else as a string."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value, e.g. --set train.steps=500")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().split("."), value


def preset_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("harness.presets").iterdir() if p.name.endswith(".toml"))


def load_preset(name: str) -> dict:
    path = resources.files("harness.presets") / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(f"--preset {name!r}: unknown preset; presets: {', '.join(preset_names())}")
    return tomllib.loads(path.read_text())


def resolve(preset: str | None = "cpu", config_file: str | Path | None = None, overrides=(), **top) -> RunConfig:
    """Defaults ← preset ← config file ← ``top`` (e.g. method=, suite=) ← ``--set`` overrides.

    An override is ``"a.b=v"`` (v read as TOML) or a typed pair ``(("a", "b"), v)``. Every field is
    validated (type, choices, range) and the cross-field checks run, so a bad value is a one-line
    ``ConfigError`` before any work starts."""
    data: dict = {}
    if preset:
        data = _deep_merge(data, load_preset(preset))
    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"--config {path}: no such file")
        try:
            data = _deep_merge(data, tomllib.loads(path.read_text()))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--config {path}: not valid TOML ({exc})") from exc
    for key, value in top.items():
        if value is None:
            continue
        if key == "suite":
            data = _deep_merge(data, {"data": {"suite": value}})
        else:
            data = _deep_merge(data, {key: value})
    for item in overrides:
        keys, value = parse_override(item) if isinstance(item, str) else (list(item[0]), item[1])
        nested: dict = {}
        cur = nested
        for k in keys[:-1]:
            cur = cur.setdefault(k, {})
        cur[keys[-1]] = value
        data = _deep_merge(data, nested)
    cfg = suite_text_scale(suite_timing(from_dict(RunConfig, data)))
    check(cfg)
    return cfg


def suite_text_scale(cfg: RunConfig) -> RunConfig:
    """``text.scale`` unset ('') takes the suite's choice (``Suite.text_scale``: docs/protocol.md). The
    resolved config holds it, so a run that names it explicitly gets the same key, and 'none' keeps every
    earlier key (``store.LATER_DEFAULTS``)."""
    if cfg.text.scale:
        return cfg
    from harness.protocol.registry import SUITES, UnknownName

    name = cfg.data.suite.partition("@")[0]
    try:
        scale = SUITES.load(name).text_scale
    except UnknownName as e:
        raise ConfigError(f"data.suite={name!r}: {e}") from None
    return dataclasses.replace(cfg, text=dataclasses.replace(cfg.text, scale=scale))


def suite_timing(cfg: RunConfig) -> RunConfig:
    """``data.horizon`` and ``eval.n_exec`` at 0 take the suite's chunk timing (``Suite.chunk``, chosen per
    suite in seconds of control: docs/protocol.md), n_exec at most the horizon. The resolved config holds
    the numbers, so they are in every key, and a run that names them explicitly gets the same key."""
    if cfg.data.horizon and cfg.eval.n_exec:
        return cfg
    from harness.protocol.registry import SUITES, UnknownName

    name = cfg.data.suite.partition("@")[0]
    try:
        horizon, n_exec = SUITES.load(name).chunk
    except UnknownName as e:
        raise ConfigError(f"data.suite={name!r}: {e}") from None
    horizon = cfg.data.horizon or horizon
    n_exec = cfg.eval.n_exec or min(n_exec, horizon)
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, horizon=horizon),
                               eval=dataclasses.replace(cfg.eval, n_exec=n_exec))


def check_obs_features(cfg: RunConfig, suite) -> None:
    """``obs.features`` other than none: the suite declares where its positions sit in its state vector
    (``Suite.positions``) and the policy observes that vector (one-line ``ConfigError``s otherwise)."""
    if cfg.obs.mode not in ("state", "image+state"):
        raise ConfigError(f"obs.features={cfg.obs.features} adds to the state vector, which obs.mode={cfg.obs.mode} "
                          f"does not give the policy: use obs.mode=state or image+state, or obs.features=none")
    if suite.positions is None:
        raise ConfigError(f"obs.features={cfg.obs.features}: {suite.name} declares no positions in its state vector "
                          f"(Suite.positions); use obs.features=none")


def check_obs_drop(cfg: RunConfig, suite) -> None:
    """``obs.drop`` names blocks ``suite`` declares (``Suite.state_blocks``), each once, of a state vector the
    policy observes (one-line ``ConfigError``s otherwise)."""
    if cfg.obs.mode not in ("state", "image+state"):
        raise ConfigError(f"obs.drop={cfg.obs.drop} removes part of the state vector, which obs.mode={cfg.obs.mode} "
                          f"does not give the policy: use obs.mode=state or image+state, or obs.drop=\"\"")
    names = [n.strip() for n in cfg.obs.drop.split(",")]
    known = [b[0] for b in suite.state_blocks]
    for n in names:
        if n not in known:
            have = f"it declares {', '.join(known)}" if known else "it declares none (Suite.state_blocks)"
            raise ConfigError(f"obs.drop: {suite.name} has no state block {n!r}; {have}")
    if len(set(names)) != len(names):
        raise ConfigError(f"obs.drop={cfg.obs.drop} names a block twice: name each once")


def check(cfg: RunConfig) -> None:
    """Cross-field checks, each a one-line error naming the fix (per-field ranges are checked in from_dict)."""
    if cfg.data.demo_noise and cfg.data.demos:
        raise ConfigError(f"data.demo_noise={cfg.data.demo_noise:g} perturbs the scripted demonstrator, and data.demos "
                          f"reads recorded demos: set one of them")
    if cfg.data.demo_noise_until != "end" and not cfg.data.demo_noise:
        raise ConfigError(f"data.demo_noise_until={cfg.data.demo_noise_until} bounds the DART noise, and "
                          f"data.demo_noise is 0: set data.demo_noise too, or leave data.demo_noise_until=end")
    if cfg.data.demo_noise and cfg.obs.mode != "state":
        raise ConfigError(f"data.demo_noise={cfg.data.demo_noise:g} needs obs.mode=state: the image cache replays a "
                          f"demo's recorded actions, and noisy demos record the demonstrator's action, not the one executed")
    down = 2 ** cfg.tokenizer.stages
    if cfg.data.horizon % down:
        raise ConfigError(
            f"data.horizon={cfg.data.horizon} is not divisible by 2^tokenizer.stages={down}; "
            f"pick a multiple of {down}"
        )
    if not 1 <= cfg.eval.n_exec <= cfg.data.horizon:
        raise ConfigError(f"eval.n_exec={cfg.eval.n_exec} must be in 1..data.horizon={cfg.data.horizon}")
    if cfg.eval.temporal_ensemble > 0 and cfg.eval.n_exec != 1:
        raise ConfigError("eval.temporal_ensemble > 0 queries the policy every step: set eval.n_exec=1")
    if cfg.model.d_model % cfg.model.heads:
        raise ConfigError(f"model.d_model={cfg.model.d_model} is not divisible by model.heads={cfg.model.heads}")
    if cfg.critic.d_model % cfg.critic.heads:
        raise ConfigError(f"critic.d_model={cfg.critic.d_model} is not divisible by critic.heads={cfg.critic.heads}")
    if cfg.tokenizer.channels % 8:
        raise ConfigError(f"tokenizer.channels={cfg.tokenizer.channels} must be a multiple of 8 (GroupNorm(8, C))")
    for key, dev in (("train.device", cfg.train.device), ("eval.device", cfg.eval.device)):
        if not (dev == "cpu" or dev == "mps" or dev == "cuda" or (dev.startswith("cuda:") and dev[5:].isdigit())):
            raise ConfigError(f"{key}={dev!r}: expected cpu, cuda, cuda:N or mps")
    side = int(round(cfg.obs.tokens ** 0.5))
    if side * side != cfg.obs.tokens:
        raise ConfigError(f"obs.tokens={cfg.obs.tokens} must be a square number (the pooled grid is sqrt x sqrt)")
    if cfg.critic.t_min > cfg.critic.t_max:
        raise ConfigError(f"critic.t_min={cfg.critic.t_min} is above critic.t_max={cfg.critic.t_max}")
    from harness.protocol.registry import METHODS, SUITES

    METHODS.entry(cfg.method)  # an unknown name fails here, with the closest names
    SUITES.entry(cfg.data.suite.partition("@")[0])
    if cfg.obs.features != "none":
        check_obs_features(cfg, SUITES.load(cfg.data.suite.partition("@")[0]))
    if cfg.obs.drop:
        check_obs_drop(cfg, SUITES.load(cfg.data.suite.partition("@")[0]))
    if "@" in cfg.data.suite:  # a task subset: its selector names real tasks
        from harness.protocol.registry import make_suite

        try:
            make_suite(cfg.data.suite)
        except ValueError as e:
            raise ConfigError(f"data.suite={cfg.data.suite!r}: {e}") from None
    check_method_tables(cfg)


def check_method_tables(cfg: RunConfig) -> None:
    """Every ``[methods.<name>]`` table names a registered method and only its options, in range; the
    selected method's options (defaults included) pass their own cross-field ``check(cfg)``."""
    from harness.protocol.registry import METHODS, UnknownName

    for name in dict.fromkeys([*cfg.methods, cfg.method]):
        table = cfg.methods.get(name, {})
        try:
            METHODS.entry(name)
        except UnknownName as exc:
            raise ConfigError(f"methods.{name}: {exc}") from None
        options_cls = METHODS.options(name)
        if options_cls is None:
            if table:
                raise ConfigError(f"methods.{name}: this method takes no options (got {', '.join(table)})")
            continue
        options = from_dict(options_cls, table, f"methods.{name}")
        if name == cfg.method and hasattr(options, "check"):
            options.check(cfg)


def describe_fields(cls=RunConfig, prefix: str = "") -> list[tuple[str, str, str]]:
    """(key, default, help) for every leaf field: the `harness config --help-keys` listing."""
    rows = []
    for f in dataclasses.fields(cls):
        tp = typing.get_type_hints(cls)[f.name]
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            rows += describe_fields(tp, key + ".")
        else:
            default = f.default if f.default is not dataclasses.MISSING else "{}"
            rng = describe_range(f.metadata)
            rows.append((key, json.dumps(default), f.metadata.get("help", "") + (f" [{rng}]" if rng else "")))
    return rows
