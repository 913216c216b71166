"""Literal text in markdown: values from a run's files as markdown text and tables that never
become markup (the stages' tables and the report's page)."""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from typing import Any

__all__ = ["markdown_table", "md_text"]

_SPECIAL = re.compile(r"([\\`*_\[\]|])")


def md_text(value: Any) -> str:
    """``value`` as literal markdown text: HTML characters as entities, markdown punctuation
    backslash-escaped, line breaks as spaces (a value from a run's files never becomes markup)."""
    text = html.escape(str(value), quote=False)
    return _SPECIAL.sub(r"\\\1", " ".join(text.splitlines()))


def markdown_table(header: Sequence[Any], rows: list[Sequence[Any]]) -> str:
    """A markdown table of literal cells (:func:`md_text`)."""
    lines = ["| " + " | ".join(md_text(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(md_text(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
