#!/usr/bin/env python3
"""Print the commands README.md gives a new user, so CI runs exactly them (stdlib only).

    readme_commands.py install   the install part of the first command (README "Reproduce"), one line
    readme_commands.py test      the test command (README "Tests"), one line
    readme_commands.py extras    every other `pip install` line of README's bash blocks, one a line

The first command is `python3 -m venv .venv && .venv/bin/pip install ... && .venv/bin/harness reproduce ...`:
its install part is every `&&`-joined step before the first `.venv/bin/harness` step. A README whose
blocks are not found is a one-line error (exit 2): CI must never fall back to a command of its own.
"""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def blocks(text: str) -> list[tuple[str, list[str]]]:
    """(heading, lines) of every ```bash block, with the `## ` heading it stands under."""
    out, heading, inside, lines = [], "", False, []
    for line in text.splitlines():
        if not inside and line.startswith("## "):
            heading = line[3:].strip()
        elif not inside and line.strip() == "```bash":
            inside, lines = True, []
        elif inside and line.strip() == "```":
            inside = False
            out.append((heading, lines))
        elif inside:
            lines.append(line)
    return out


def strip_comment(line: str) -> str:
    """The command of a line without its trailing `# ...` comment (quotes respected)."""
    lex = shlex.shlex(line, posix=False, punctuation_chars=False)
    lex.commenters, lex.whitespace_split = "#", True
    return " ".join(lex).strip()


def commands(text: str) -> dict[str, object]:
    found = blocks(text)
    main = next((ls for h, ls in found if h.startswith("Reproduce")), None)
    test = next((ls for h, ls in found if h.startswith("Tests")), None)
    if not main or not test:
        raise SystemExit(f"{README}: no ```bash block under '## Reproduce' and '## Tests'; CI runs README's commands")
    first = strip_comment(main[0])
    steps = [s.strip() for s in first.split("&&")]
    n = next((i for i, s in enumerate(steps) if s.startswith(".venv/bin/harness")), len(steps))
    if n == 0 or not any("pip install" in s for s in steps[:n]):
        raise SystemExit(f"{README}: the first command has no install step before its harness step: {first!r}")
    extras = [strip_comment(ln) for _, ls in found for ln in ls
              if "pip install" in ln and strip_comment(ln) != first]
    return {"install": " && ".join(steps[:n]), "test": strip_comment(test[0]), "extras": extras}


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) == 2 else ""
    if what not in ("install", "test", "extras"):
        raise SystemExit("usage: readme_commands.py install|test|extras")
    got = commands(README.read_text())[what]
    print("\n".join(got) if isinstance(got, list) else got)
