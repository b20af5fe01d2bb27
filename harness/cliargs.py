"""Arguments and config resolution shared by the ``harness`` subcommands (harness/cli.py)."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from harness.protocol.config import SEED_KEYS


def _common(p: argparse.ArgumentParser, suite=True, method=True) -> None:
    p.add_argument("--preset", default="cpu", help="config preset (cpu, paper); default cpu")
    p.add_argument("--config", help="a TOML file applied over the preset")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. --set train.steps=500 (repeatable)")
    if suite:
        p.add_argument("--suite", help="suite name (overrides data.suite)")
    if method:
        p.add_argument("--method", help="method name (see `harness methods`)")
    p.add_argument("--results", help="results root (default ./results or $HARNESS_RESULTS)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--no-rebuild", action="store_true",
                   help="an unreadable cached artefact is an error instead of being moved aside and rebuilt")


def _seeds_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", help="training seeds, e.g. 0,1,2: one policy (and tokenizer, critic) per seed, "
                                   "evaluated on the same episodes; tables pool them")


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="where trainings and evaluations run: local processes (--jobs) or Ray (docs/scale.md)")
    p.add_argument("--ray-address", help="a running Ray cluster (ray://host:10001 or host:6379); default: start a "
                                         "local Ray with this machine's cores")
    p.add_argument("--shard-episodes", type=int, default=20,
                   help="Ray: episodes per evaluation shard (many workers share one cell); default 20")


def backend_of(args, root: Path, jobs: int):
    """The backend the arguments ask for (``harness/scale/backends.py``)."""
    from harness.scale.backends import make_backend

    return make_backend(args.backend, jobs, args.ray_address, root, args.shard_episodes)


def _eval_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cfg-weight", type=float, help="classifier-free guidance weight w (1 = conditional)")
    p.add_argument("--critic-lambda", type=float, help="critic guidance lambda_max (0 = off)")
    p.add_argument("--episodes", type=int, help="evaluation episodes per task")
    p.add_argument("--workers", type=int, help="env worker processes")
    _seeds_arg(p)
    p.add_argument("--train-critic", action="store_true", help="with --critic-lambda: train the critic if missing")
    p.add_argument("--record", type=int, default=0, metavar="N",
                   help="rerun recordings (.rrd) of the first N episodes of each task (the 'record' extra)")
    p.add_argument("--video", type=int, default=0, metavar="N",
                   help="mp4 videos of the first N episodes of each task, and a contact sheet (the 'record' extra)")
    p.add_argument("--until-ci", type=float, metavar="W",
                   help="sequential: add one episode per task at a time until the anytime-valid 95 %% interval is "
                        "within W points either side (or --episodes, the cap, is reached)")
    p.add_argument("--force", action="store_true", help="recompute even if the evaluation is cached")


def _cfg(args, extra=(), **extra_sets):
    """The resolved config of a command: preset ← --config ← --suite/--method ← --set ← ``extra``
    (typed overrides) ← the named flags in ``extra_sets`` (e.g. eval.cfg_weight from --cfg-weight)."""
    from harness.protocol.config import resolve

    overrides = list(args.overrides) + list(extra)
    for key, value in extra_sets.items():
        if value is not None:  # typed: a float flag (even nan) reaches the range check as a float
            overrides.append((tuple(key.split(".")), value))
    return resolve(args.preset, args.config, overrides, method=getattr(args, "method", None),
                   suite=getattr(args, "suite", None))


def _eval_cfg(args, extra=()):
    return _cfg(args, extra, **{"eval.cfg_weight": args.cfg_weight, "eval.critic_lambda": args.critic_lambda,
                                "eval.episodes": args.episodes, "eval.workers": args.workers,
                                "eval.until_ci": args.until_ci})


def _root(args) -> Path:
    from harness.protocol.store import results_root

    return results_root(args.results)




def seed_overrides(seed: int) -> list[tuple[tuple[str, ...], int]]:
    """The typed overrides of one training seed: the policy's, the tokenizer's and the critic's."""
    return [(tuple(k.split(".")), seed) for k in SEED_KEYS]


def parse_seeds(text: str | None) -> list[int] | None:
    """``--seeds 0,1,2`` → [0, 1, 2] (a one-line ConfigError otherwise)."""
    from harness.protocol.config import ConfigError

    if not text:
        return None
    try:
        seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected comma-separated integers like 0,1,2") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r}: expected distinct non-negative integers like 0,1,2")
    return seeds


def apply_no_rebuild(args) -> str | None:
    """``--no-rebuild`` reaches every stage and worker process through the environment; returns the
    previous value, which ``restore_no_rebuild`` puts back when the command ends."""
    before = os.environ.get("HARNESS_NO_REBUILD")
    if getattr(args, "no_rebuild", False):
        os.environ["HARNESS_NO_REBUILD"] = "1"
    return before


def restore_no_rebuild(before: str | None) -> None:
    if before is None:
        os.environ.pop("HARNESS_NO_REBUILD", None)
    else:
        os.environ["HARNESS_NO_REBUILD"] = before
