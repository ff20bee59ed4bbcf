"""Text from results files made safe for each format: Markdown, LaTeX and spreadsheet cells.

A results file is input (its method name, its split id are free text), and input is not markup.
"""

from __future__ import annotations

from typing import Any

__all__ = ["md_escape", "latex_escape", "csv_text"]

_MD_SPECIAL = set("\\`*_[]|<>")
_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}


def md_escape(s: str) -> str:
    """Text as Markdown shows it literally, on one line."""
    return "".join("\\" + ch if ch in _MD_SPECIAL else ch for ch in s).replace("\n", " ")


def latex_escape(s: str) -> str:
    """Text as LaTeX typesets it literally, on one line."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in s).replace("\n", " ")


def csv_text(v: Any) -> Any:
    """A text cell a spreadsheet will not run: one that starts with = + - @ (or a tab or carriage
    return) gets a leading apostrophe. Numbers are written as they are."""
    if isinstance(v, str) and v[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + v
    return v
