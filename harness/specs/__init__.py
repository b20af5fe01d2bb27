"""Shipped TOML specs: sweeps/, tables/, figures/, reproduce/ (plans). ``read`` loads one by name or path."""
from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path


def names(group: str) -> list[str]:
    """The names of the specs shipped in ``harness/specs/<group>/``."""
    folder = resources.files("harness.specs") / group
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def read(group: str, name_or_path: str, what: str, flag: str, is_file: bool = False) -> dict:
    """The parsed spec ``name_or_path`` of ``group``: a shipped name, or a ``.toml`` file (``is_file``:
    always a file, e.g. from ``--spec``). A missing file, an unknown name (listing the shipped ones) and
    invalid TOML are one-line ``ConfigError``s naming ``flag``."""
    from harness.protocol.config import ConfigError

    path = Path(name_or_path)
    if is_file or path.suffix == ".toml":
        if not path.is_file():
            raise ConfigError(f"{flag} {name_or_path}: no such file")
        text = path.read_text()
    else:
        res = resources.files("harness.specs") / group / f"{name_or_path}.toml"
        if not res.is_file():
            raise ConfigError(f"unknown {what} {name_or_path!r}; shipped: {', '.join(names(group))} "
                              f"(or pass {flag} path/to/{what.split()[-1]}.toml)")
        text = res.read_text()
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {name_or_path}: not valid TOML ({exc})") from exc
