"""The harness commands that docs/results.md points to still run: every `harness` call the experiments/*.sh
scripts make, and every complete `harness` command in the docs' indented code blocks, parses with today's
CLI, and its --suite, --method, --set keys and values resolve into a config. A renamed flag, config key,
method or suite, or a value a check now refuses, fails here with the file, the line and the harness error,
instead of on the reader who reruns a number.

The scripts are run by bash itself (their variables, functions and loops expanded as a user's run would
expand them) with `.venv/bin/harness` and `.venv/bin/python` replaced by a recorder in a scratch copy of
the tree's layout, so nothing is computed; commented-out lines (commands kept for another checkout) are not
checked. Docs commands with a placeholder (`<...>`, `...`, `a|b`, a shell variable) are not checked either;
usage's optional `[--flag value]` is checked with the option given."""
from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import stat
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "experiments").glob("*.sh"))

RECORDER = """#!/bin/sh
# records one call: the program's name, then its arguments, NUL-separated, one call per record. The record is
# built in a file of its own and appended by one write, so calls a script runs side by side (`&`) do not
# interleave their arguments (printf writes argument by argument)
t=$(mktemp)
{ printf '%s\\0' "$(basename "$0")" "$@"; printf '\\036\\0'; } > "$t"
cat "$t" >> "$RECORD"
rm -f "$t"
"""


def _recorded_calls(script: Path, tmp: Path) -> list[list[str]]:
    """Run ``script`` from a scratch tree whose .venv/bin/harness and python only record their arguments."""
    tree = tmp / "tree"
    (tree / "experiments").mkdir(parents=True)
    (tree / ".venv" / "bin").mkdir(parents=True)
    for name in ("harness", "python"):
        exe = tree / ".venv" / "bin" / name
        exe.write_text(RECORDER)
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    for rel in ("harness/cli.py", "harness/stages/data.py"):  # what pick4_versions.sh copies into its worktree
        (tree / rel).parent.mkdir(parents=True, exist_ok=True)
        (tree / rel).write_text("")
    out = tmp / "results"
    (out / "worktree-v1" / "harness").mkdir(parents=True)  # pick4_versions.sh: its worktree exists, no git call
    copy = tree / "experiments" / script.name
    copy.write_text(script.read_text())
    record = tmp / "calls"
    env = dict(os.environ, RECORD=str(record))
    r = subprocess.run(["bash", str(copy), str(out)], cwd=tree, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"{script.name} did not run through with a recording harness:\n{r.stderr[-2000:]}"
    raw = record.read_text() if record.exists() else ""
    return [c.split("\0")[:-1] for c in raw.split("\036\0") if c]


def test_the_recorder_keeps_calls_made_side_by_side_apart(tmp_path):
    """pick4_versions.sh runs two harness calls at once. The recorder appended each call in two writes (its
    arguments, then the record's end), and now and then another call's write fell between them: the two
    merged into one record that no longer parsed (a flaky failure of the test below). Here 20 rounds of 32
    calls side by side: with the two-write recorder a round of 32 merged two records about once in six
    tries, and this test failed in 2 of 3 runs; with a record appended by one write it has not failed."""
    exe = tmp_path / "harness"
    exe.write_text(RECORDER)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    args = [f"--arg{i}" for i in range(40)]
    for round_ in range(20):
        record = tmp_path / f"calls{round_}"
        procs = [subprocess.Popen([str(exe), f"call{k}", *args], env=dict(os.environ, RECORD=str(record)))
                 for k in range(32)]
        assert all(p.wait(timeout=60) == 0 for p in procs)
        calls = [c.split("\0")[:-1] for c in record.read_text().split("\036\0") if c]
        assert sorted(c[1] for c in calls) == sorted(f"call{k}" for k in range(32)), f"round {round_}: merged records"
        assert all(c == ["harness", c[1], *args] for c in calls)


def _harness_args(call: list[str]) -> list[str] | None:
    """The harness argv of a recorded call: `harness ...` or `python -m harness ...`; None for other scripts."""
    prog, *args = call
    if prog == "harness":
        return args
    if prog == "python" and args[:2] == ["-m", "harness"]:
        return args[2:]
    return None


def _check(argv: list[str]) -> str | None:
    """None if ``argv`` parses and resolves; otherwise the CLI's or the config's one-line error."""
    from harness import cli
    from harness.cliargs import _cfg, _eval_cfg

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            args = cli.build_parser().parse_args(argv)
        if args.fn is cli.cmd_demos:
            _cfg(args, **{"data.n_demos": args.n, "eval.workers": args.workers})
        elif hasattr(args, "cfg_weight") and hasattr(args, "until_ci"):
            _eval_cfg(args)
        elif hasattr(args, "overrides"):
            _cfg(args)
    except SystemExit as exc:
        return (err.getvalue().strip().splitlines() or [str(exc)])[-1]
    except Exception as exc:  # noqa: BLE001 - the config's own errors (ConfigError, ValueError, KeyError)
        return f"{type(exc).__name__}: {exc}"
    return None


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_every_harness_call_of_an_experiments_script_resolves(script, tmp_path):
    calls = [a for a in map(_harness_args, _recorded_calls(script, tmp_path)) if a is not None]
    assert calls, f"{script.name} made no harness call: the recorder or the script's layout changed"
    bad = [f"harness {shlex.join(a)}\n    -> {e}" for a in calls if (e := _check(a))]
    assert not bad, f"{script.name}: {len(bad)} of {len(calls)} harness calls no longer resolve:\n" + "\n".join(bad)


# <your run>, elisions, shell variables, usage's a|b, one-letter names (--suite S, --episodes N), your plugin
PLACEHOLDER = re.compile(r"<[^>]*>|\.\.\.|…|\$|\||(?<!\S)[A-Za-z](?!\S)|(?<!\S)my[-_]")


def _complete(cmd: str) -> str | None:
    """The command without its trailing comment and with usage's optional ``[--flag value]`` given; None when it
    holds a placeholder."""
    cmd = " ".join(cmd.split("  #")[0].split())
    if PLACEHOLDER.search(cmd):
        return None
    return re.sub(r"\[(--[^\]]*)\]", r"\1", cmd)


def _doc_commands(text: str) -> list[tuple[int, str]]:
    """(line, command) of each complete ``harness ...`` command of markdown text: in code blocks (indented or
    fenced, ``\\`` continuations joined) and in inline code spans (which may wrap across lines)."""
    out, lines, i, fenced = [], text.splitlines(), 0, False
    while i < len(lines):
        if lines[i].lstrip().startswith("```"):
            fenced = not fenced
            i += 1
            continue
        m = re.match(r"^(?: {4}|\s*(?=\S))(?:\.venv/bin/)?harness (.*)$" if fenced else
                     r"^ {4}(?:\.venv/bin/)?harness (.*)$", lines[i])
        if not m:
            i += 1
            continue
        start, cmd = i + 1, m.group(1)
        while cmd.rstrip().endswith("\\") and i + 1 < len(lines):
            i += 1
            cmd = cmd.rstrip()[:-1] + " " + lines[i].strip()
        i += 1
        if (c := _complete(cmd)) is not None:
            out.append((start, c))
    for m in re.finditer(r"`(?:\.venv/bin/)?harness ([^`\\]+)`", text):  # a span naming a run, not a subcommand
        if re.search(r"--(suite|method|preset|plan)\b", m.group(1)) and (c := _complete(m.group(1))) is not None:
            out.append((text.count("\n", 0, m.start()) + 1, c))
    return sorted(out)


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=[d.name for d in DOCS])
def test_every_complete_harness_command_in_the_docs_resolves(doc):
    bad = []
    for line, cmd in _doc_commands(doc.read_text()):
        if (e := _check(shlex.split(cmd))):
            bad.append(f"{doc.name}:{line}: harness {cmd}\n    -> {e}")
    assert not bad, f"{len(bad)} documented commands no longer resolve:\n" + "\n".join(bad)


def test_the_checks_catch_what_they_name():
    # how each of the tests above fails: an unknown key, a bad value, an unknown flag, an unknown suite
    assert "train.stepz" in (_check(["eval", "--method", "mtact", "--suite", "libero-goal", "--set", "train.stepz=5"])
                              or "")
    assert _check(["eval", "--method", "mtact", "--suite", "libero-goal", "--set", "train.steps=-5"])
    assert _check(["eval", "--method", "mtact", "--suite", "libero-goal", "--episodez", "5"])
    assert _check(["demos", "--suite", "no-such-suite"])
    assert _check(["eval", "--method", "mtact", "--suite", "libero-goal", "--set", "train.steps=20000"]) is None
    found = _doc_commands("text\n\n    harness eval --method mtact \\\n        --set eval.episodes=5 [--workers 2]\n\n"
                          "    harness eval --method <yours>\n```bash\nharness demos --n 5  # a comment\n```\n"
                          "a span `harness table\n  libero90 --suite libero-goal`, `harness eval ... --workers 2`, "
                          "`harness claims` and `harness ceiling --suite S`\n")
    assert found == [(3, "eval --method mtact --set eval.episodes=5 --workers 2"), (8, "demos --n 5"),
                     (10, "table libero90 --suite libero-goal")]
