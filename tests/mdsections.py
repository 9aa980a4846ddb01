"""Readers of the Markdown pages the tests run as written (README.md, docs/*.md)."""

from __future__ import annotations

import re
from pathlib import Path


def page_section(path: Path, heading: str) -> str:
    """The text of ``path`` under ``heading`` (a whole line), up to the next heading of the
    same or a higher level outside a code block."""
    lines = path.read_text().split("\n")
    start = lines.index(heading) + 1
    level, fenced = heading.split(" ", 1)[0], False
    for end in range(start, len(lines)):
        fenced ^= lines[end].startswith("```")
        mark = lines[end].split(" ", 1)[0]
        if not fenced and mark and set(mark) == {"#"} and len(mark) <= len(level):
            return "\n".join(lines[start:end])
    return "\n".join(lines[start:])


def code_blocks(text: str, lang: str = "") -> list[str]:
    """The fenced code blocks of ``text`` in ``lang`` ("" for unlabelled ones), in order."""
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)
