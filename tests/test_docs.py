"""docs/paper-to-code.md quotes the code it points at ("cells.py: L51 `z = ...`"): every
quoted line must be the line of that file, so the map from an equation to its code stays
true when the code moves."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "paper-to-code.md"
TOKEN = re.compile(r"((?:\w+/)*\w+\.(?:py|c|h))(?=[:`\s)])|L(\d+)(?:-(\d+))? `([^`]+)`")


def _file(name: str) -> Path | None:
    for folder in ("", "scrnn_lite/", "scrnn_lite/fast/", "data_tools/"):
        if (ROOT / folder / name).is_file():
            return ROOT / folder / name
    return None


def _units(text: str) -> list[str]:
    """Table rows one by one, other paragraphs whole: a quote refers to the last file
    named before it in its unit."""
    out = []
    for para in text.split("\n\n"):
        out += para.split("\n") if para.lstrip().startswith("|") else [para]
    return out


def _quotes() -> list[tuple[str, int, str]]:
    quotes = []
    for unit in _units(DOC.read_text()):
        current = None
        for m in TOKEN.finditer(unit):
            if m.group(1):
                current = m.group(1)
            elif not m.group(3):
                quotes.append((current, int(m.group(2)), m.group(4)))
    return quotes


def _norm(s: str) -> str:
    return " ".join(s.replace("\\|", "|").split())


def test_every_quoted_line_of_paper_to_code_is_the_line_it_names():
    quotes = _quotes()
    assert len(quotes) > 100  # the equation table quotes its lines
    wrong = []
    for name, line, code in quotes:
        path = _file(name) if name else None
        lines = path.read_text().splitlines() if path else []
        if path is None or line > len(lines) or _norm(code) not in _norm(lines[line - 1]):
            got = lines[line - 1].strip() if path and line <= len(lines) else "(no such line)"
            wrong.append(f"{name} L{line}: quoted {code!r}, the line is {got!r}")
    assert not wrong, "docs/paper-to-code.md is out of date:\n" + "\n".join(wrong)
