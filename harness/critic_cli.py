"""``harness train-critic``: train (or find) the codebook critic of a VQActFlow policy (paper Sec. IV-D).

Wired into harness/cli.py's ``build_parser`` with ``critic_cli.add_parser(sub, _common)``. The critic
lands in ``<run_dir>/critics/<critic_key>/`` (critic.pt, config.json, train.csv, critic_accuracy.md/csv), which is
where ``harness eval --critic-lambda L`` looks for it.
"""
from __future__ import annotations

import argparse
import time


def add_parser(subparsers, common) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train-critic",
        help="train the contrastive codebook critic of a policy (trains the policy first if needed)",
        description="Train the InfoNCE codebook critic (settings: the [critic] table, e.g. "
                    "--set critic.steps=1500) on the demonstrations of the policy selected by the "
                    "same --preset/--config/--set/--suite/--method options as `harness train`.",
    )
    common(p)
    p.add_argument("--force", action="store_true", help="retrain the critic even if one is stored")
    p.set_defaults(fn=cmd_train_critic)
    return p


def cmd_train_critic(args) -> None:
    from harness.cli import _cfg, _root
    from methods.vqactflow.critic import train_critic

    cfg = _cfg(args)
    t0 = time.perf_counter()
    folder = train_critic(cfg, _root(args), progress=not args.quiet, force=getattr(args, "force", False))
    print((folder / "critic_accuracy.md").read_text(), end="")
    print(f"critic: {folder / 'critic.pt'}  ({time.perf_counter() - t0:.1f} s)")
