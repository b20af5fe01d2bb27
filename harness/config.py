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

PROTOCOL_VERSION = "1"  # bump when the meaning of a config field or the training/eval protocol changes


class ConfigError(ValueError):
    """A bad config key or value; the message is one line naming the key and the fix."""


def _f(default, help: str, choices: tuple | None = None):
    return field(default=default, metadata={"help": help, "choices": choices})


@dataclass(frozen=True)
class DataConfig:
    suite: str = _f("pointmass-goal", "suite name (see `harness suites`)")
    n_demos: int = _f(25, "scripted-expert demonstrations per task")
    demo_seed: int = _f(0, "seed of the demonstration starts (disjoint from evaluation starts)")
    horizon: int = _f(16, "action chunk length H (must be divisible by 2^S)")
    val_every: int = _f(10, "every k-th demo of each task is held out for validation (0 = none)")


@dataclass(frozen=True)
class TextConfig:
    encoder: str = _f("minilm", "frozen text encoder", ("minilm", "clip-b32"))
    path: str = _f("", "local checkpoint folder for clip-b32 (HF CLIP format); minilm ships in its wheel")


@dataclass(frozen=True)
class TokenizerConfig:
    codebook_size: int = _f(128, "codebook size K")
    stages: int = _f(2, "stride-2 temporal downsampling stages S (L = H / 2^S)")
    embed_dim: int = _f(32, "codebook embedding dimension d_e")
    channels: int = _f(64, "hidden channels of the temporal CNN")
    steps: int = _f(3000, "VQ-VAE training steps")
    batch_size: int = _f(256, "VQ-VAE batch size")
    lr: float = _f(1e-3, "VQ-VAE learning rate (AdamW, cosine)")
    commitment: float = _f(0.25, "commitment loss weight beta")
    ema_decay: float = _f(0.95, "EMA decay of the codebook")
    dead_code_ratio: float = _f(0.1, "a code whose EMA cluster size is below this fraction of the mean is replaced by a batch vector")
    kmeans_init: bool = _f(True, "initialise the codebook by k-means on the first batch")
    seed: int = _f(0, "tokenizer training seed")


@dataclass(frozen=True)
class ModelConfig:
    layers: int = _f(4, "DiT blocks")
    d_model: int = _f(256, "DiT width")
    heads: int = _f(4, "attention heads")
    mlp_ratio: float = _f(4.0, "MLP hidden width / d_model")
    dropout: float = _f(0.0, "dropout in attention and MLP")
    obs_tokens: int = _f(2, "context tokens the observation encoder emits")


@dataclass(frozen=True)
class TrainConfig:
    steps: int = _f(3000, "optimiser steps")
    batch_size: int = _f(128, "batch size")
    lr: float = _f(3e-4, "peak learning rate (AdamW)")
    weight_decay: float = _f(1e-4, "AdamW weight decay")
    warmup: int = _f(200, "linear warm-up steps before the cosine decay")
    grad_clip: float = _f(1.0, "gradient-norm clip")
    seed: int = _f(0, "initialisation and batch-order seed")
    cond_drop: float = _f(0.1, "probability that the language condition is replaced by the null embedding (CFG)")
    threads: int = _f(0, "torch threads for training (0 = all cores)")
    log_every: int = _f(50, "steps between rows of train.csv")
    ckpt_every: int = _f(1000, "steps between resumable checkpoints")


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = _f(10, "evaluation episodes per task")
    n_exec: int = _f(8, "actions executed from each predicted chunk before replanning")
    cfg_weight: float = _f(1.0, "classifier-free guidance weight w (1 = plain conditional)")
    critic_lambda: float = _f(0.0, "critic guidance lambda_max (0 = off)")
    euler_steps: int = _f(10, "Euler steps of the flow integration")
    temporal_ensemble: float = _f(0.0, "temporal ensembling coefficient k (0 = off; needs n_exec = 1)")
    workers: int = _f(1, "env worker processes (results do not depend on it)")
    threads: int = _f(1, "torch threads per worker")
    seed: int = _f(0, "seed of the policy's sampling noise")


@dataclass(frozen=True)
class CriticConfig:
    layers: int = _f(2, "critic transformer encoder layers")
    d_model: int = _f(128, "critic width")
    heads: int = _f(4, "critic attention heads")
    steps: int = _f(1500, "critic training steps (InfoNCE)")
    batch_size: int = _f(64, "positives per batch (each with one negative of every kind)")
    lr: float = _f(3e-4, "critic learning rate (AdamW, cosine)")
    t_min: float = _f(0.2, "lowest flow time the critic inputs are noised to")
    t_max: float = _f(1.0, "highest flow time the critic inputs are noised to")
    replace_frac: float = _f(0.5, "fraction of positions changed by the random-code-replacement negative")
    temperature: float = _f(1.0, "InfoNCE temperature")
    seed: int = _f(0, "critic training seed")


@dataclass(frozen=True)
class RunConfig:
    method: str = _f("vqactflow", "method name (see `harness methods`)")
    data: DataConfig = field(default_factory=DataConfig)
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


def _coerce(value: Any, tp, key: str, choices):
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    ok = (tp is bool and isinstance(value, bool)) or (
        tp is not bool and isinstance(value, tp) and not (tp is int and isinstance(value, bool))
    )
    if not ok:
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
    if choices and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(str, choices))}")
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
            kwargs[name] = _coerce(value, tp, key, fields[name].metadata.get("choices"))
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
    """Defaults ← preset ← config file ← ``top`` (e.g. method=, suite=) ← ``--set`` overrides."""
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
        keys, value = parse_override(item)
        nested: dict = {}
        cur = nested
        for k in keys[:-1]:
            cur = cur.setdefault(k, {})
        cur[keys[-1]] = value
        data = _deep_merge(data, nested)
    cfg = from_dict(RunConfig, data)
    check(cfg)
    return cfg


def check(cfg: RunConfig) -> None:
    """Cross-field checks, each a one-line error naming the fix."""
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
    for name, value in (("eval.episodes", cfg.eval.episodes), ("train.steps", cfg.train.steps),
                        ("data.n_demos", cfg.data.n_demos), ("eval.euler_steps", cfg.eval.euler_steps),
                        ("eval.workers", cfg.eval.workers)):
        if value < 1:
            raise ConfigError(f"{name}={value} must be at least 1")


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
            rows.append((key, json.dumps(default), f.metadata.get("help", "")))
    return rows
