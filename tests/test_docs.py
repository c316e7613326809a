"""Docs that cannot rot: every ``fgeqa ...`` command line in README.md and docs/ parses with the
real argument parser (an unknown flag, a missing required option or a misspelt subcommand fails),
and every relative link and image path in them exists, down to the heading an anchor names.

Commands are read from fenced code blocks marked ``bash``, ``sh``, ``shell``, ``console`` or
unmarked (blocks of output or layout are marked ``text``); a block with ``$ `` prompts is read
only on its prompt lines. ``\\`` continues a line, ``#`` starts a comment, and a command ends at
a pipe, a redirection, ``&&``, ``;`` or ``&``. ``python -m pipeline.cli`` counts as ``fgeqa``.
Placeholders (RUN, SPEC.yaml, $OUT) are positional values like any other.
"""
from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SHELL_BLOCKS = {"", "bash", "sh", "shell", "console"}
FENCE = re.compile(r"^(\s*)(```+|~~~+)\s*([\w+-]*)")
OPERATORS = {"|", "||", "&&", ";", "&", ">", ">>", "<", "2>", "2>&1", "&>", "(", ")"}
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def code_blocks(text: str):
    """(info string, first line number, lines) of every fenced block."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start, body = m.group(2), m.group(3).lower(), i + 1, []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence[:3]):
            body.append(lines[i])
            i += 1
        out.append((lang, start + 1, body))
        i += 1
    return out


def prose(text: str) -> str:
    """The text outside fenced blocks and inline code spans (where links live)."""
    keep, inside = [], False
    for line in text.split("\n"):
        if FENCE.match(line):
            inside = not inside
            keep.append("")
            continue
        keep.append("" if inside else re.sub(r"`[^`]*`", "", line))
    return "\n".join(keep)


def logical_lines(body: list[str], first: int):
    """Lines joined across trailing backslashes, each with the number of its first line."""
    out, buf, start = [], "", None
    for n, line in enumerate(body, first):
        if start is None:
            start = n
        if line.rstrip().endswith("\\"):
            buf += line.rstrip()[:-1] + " "
            continue
        out.append((start, buf + line))
        buf, start = "", None
    if buf:
        out.append((start, buf))
    return out


def tokens(line: str) -> list[str]:
    lex = shlex.shlex(line, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    lex.commenters = "#"
    return list(lex)


def command_argv(line: str) -> list[str] | None:
    """The arguments after ``fgeqa`` (or ``python -m pipeline.cli``) on a shell line, or None."""
    if not re.search(r"(^|[\s$/])fgeqa\s|-m\s+pipeline\.cli(\s|$)", line):
        return None
    toks = tokens(line)
    for i, t in enumerate(toks):
        if t == "fgeqa" or t.endswith("/fgeqa"):
            rest = toks[i + 1:]
            break
        if t == "-m" and i + 1 < len(toks) and toks[i + 1] == "pipeline.cli":
            rest = toks[i + 2:]
            break
    else:
        return None
    for j, t in enumerate(rest):
        if t in OPERATORS or re.fullmatch(r"\d?>>?(&\d)?", t):
            return rest[:j]
    return rest


def doc_commands():
    found = []
    for path in DOCS:
        for lang, first, body in code_blocks(path.read_text()):
            if lang not in SHELL_BLOCKS:
                continue
            prompts = any(line.lstrip().startswith("$ ") for line in body)
            for n, line in logical_lines(body, first):
                if prompts:
                    if not line.lstrip().startswith("$ "):
                        continue
                    line = line.lstrip()[2:]
                try:
                    argv = command_argv(line)
                except ValueError as e:          # an unclosed quote: not a line a shell runs
                    argv = f"unreadable: {e}"
                if argv is not None:
                    found.append((f"{rel(path)}:{n}", line.strip(), argv))
    return found


def no_abbreviations(parser) -> None:
    """Docs spell every flag in full: ``--seed`` must not pass for ``--seeds``."""
    import argparse
    parser.allow_abbrev = False
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                no_abbreviations(sub)


@pytest.fixture(scope="module")
def parser():
    from pipeline.cli import build_parser
    p = build_parser()
    no_abbreviations(p)
    return p


def parse_error(parser, argv: list[str]) -> str | None:
    """None when ``fgeqa ARGV`` parses to a command; else argparse's message."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            ns = parser.parse_args(argv)
    except SystemExit as e:
        if e.code == 0:          # --help
            return None
        return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {e.code}"
    if not getattr(ns, "func", None):
        return "no command"
    return None


def test_the_docs_hold_commands():
    """The reader is real: it finds the tour's commands (so an empty scan cannot pass)."""
    lines = [line for _, line, _ in doc_commands()]
    assert len(lines) > 50
    for expected in ("fgeqa stats runs/default --sheets", "fgeqa eval runs/default --policy hover=ws://"):
        assert any(line.startswith(expected) for line in lines), expected


def test_every_documented_command_parses(parser):
    bad = []
    for where, line, argv in doc_commands():
        msg = argv if isinstance(argv, str) else parse_error(parser, argv)
        if msg:
            bad.append(f"{where}: {line}\n    {msg}")
    assert not bad, "commands the parser refuses:\n" + "\n".join(bad)


@pytest.mark.parametrize("line", [
    "fgeqa run SPEC.yaml --out RUN --wrokers 2",                 # a misspelt flag
    "fgeqa eval RUN --policy expert --out DIR --seed 3",          # eval has --seeds, not --seed
    "fgeqa train runs/default/manifest.json --out runs/x",        # --stage is required
    "fgeqa review endpoint RUN --reviewer a",                     # no such subcommand
    "fgeqa",                                                      # no command at all
])
def test_a_broken_line_fails(parser, line):
    argv = command_argv(line + " ") if line != "fgeqa" else []
    assert argv is not None
    assert parse_error(parser, argv)


def test_line_reading():
    body = ["fgeqa eval RUN --policy expert \\", "    --seeds 3 --out DIR   # a comment", "ray start --head"]
    [(n, line)] = [x for x in logical_lines(body, 10) if command_argv(x[1])]
    assert n == 10 and command_argv(line) == ["eval", "RUN", "--policy", "expert", "--seeds", "3", "--out", "DIR"]
    assert command_argv("FGEQA_KEY=... fgeqa serve CKPT --port 8000 &") == ["serve", "CKPT", "--port", "8000"]
    assert command_argv("fgeqa import flights F.yaml --out R --quiet | tail -2") == ["import", "flights", "F.yaml", "--out", "R", "--quiet"]
    assert command_argv("-- python -m pipeline.cli run S.yaml --quiet") == ["run", "S.yaml", "--quiet"]
    assert command_argv("make dataset   # runs fgeqa run") is None


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"`|\*\*|\*|_(?=\W)|\[([^\]]*)\]\([^)]*\)", lambda m: m.group(1) or "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in prose_with_headings(path.read_text()):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        s = slug(m.group(1))
        k = seen.get(s, 0)
        out.add(s if k == 0 else f"{s}-{k}")
        seen[s] = k + 1
    return out


def prose_with_headings(text: str):
    inside = False
    for line in text.split("\n"):
        if FENCE.match(line):
            inside = not inside
            continue
        if not inside:
            yield line


def doc_links():
    for path in DOCS:
        for n, line in enumerate(prose(path.read_text()).split("\n"), 1):
            for m in LINK.finditer(line):
                yield path, n, m.group(1)


def test_every_relative_link_and_image_exists():
    bad, checked = [], 0
    for path, n, target in doc_links():
        if re.match(r"[a-z][a-z0-9+.-]*:", target):      # http:, https:, mailto:
            continue
        checked += 1
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            bad.append(f"{rel(path)}:{n}: {target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{rel(path)}:{n}: {target}: no heading #{anchor} in {dest.name}")
    assert checked > 50
    assert not bad, "broken links:\n" + "\n".join(bad)


def test_a_broken_link_is_caught(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n\n[gone](nothere.md) ![img](missing.png) [ok](#title) [bad](#nope)\n")
    targets = [m.group(1) for m in LINK.finditer(prose(page.read_text()))]
    assert targets == ["nothere.md", "missing.png", "#title", "#nope"]
    assert "title" in anchors(page) and "nope" not in anchors(page)
